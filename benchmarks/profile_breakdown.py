"""Where a training run's time goes: wall time per part, for the zoo profiles, as a table and a stacked bar.

The parts are timed by wrapping the methods that do them on one model (no change to the library):

- env step: the vector env's ``step_wait`` (FastDrawer computes its point cloud inside);
- point-cloud wrapper: ``PointCloudObservationWrapper.observation`` (SAPIEN tasks only);
- policy inference: ``policy.predict`` in rollouts;
- replay add / B_G add: ``replay_buffer.add`` / ``adversary.observe``;
- replay sample: ``replay_buffer.sample`` without the relabelling inside it;
- reward relabelling: ``adversary.reward`` (D's forward pass on each SAC batch);
- SAC update: ``train`` without the sampling, the relabelling and the D phase;
- D update: ``adversary.train``;
- self-imitation pushes: ``SelfImitationCallback._finish_episode``;
- logging: ``logger.dump``;
- other: the rest of ``learn`` (SB3's loop, callbacks, conversions).

    python -m benchmarks.profile_breakdown [--steps 6400] [--method V] [--profiles pointcloud] [--cadences official]
        [--encoders separate shared]

The point-cloud profile runs once per encoder layout of its policy (``--encoders``: separate extractors,
or ``PointCloudPolicy(encoder_layout="shared")``).
"""

from __future__ import annotations

import argparse
import functools
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from benchmarks.summary import write_result

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
PROFILES = {"state": ZOO / "fastdrawer.yml", "pointcloud": ZOO / "fastdrawer_pointcloud.yml"}
PARTS = ("env step", "point-cloud wrapper", "policy inference", "replay add", "B_G add", "replay sample",
         "reward relabelling", "SAC update", "D update", "self-imitation pushes", "logging", "other")
#: the authors' ratios (8 envs x train_freq 8, 4 updates, a D phase per >= 8 episodes) or the earlier dense one
CADENCES = {
    "official": dict(n_envs=8, hyper=dict(train_freq=8, gradient_steps=4, disc_train_freq=(8, "episode"))),
    "dense": dict(n_envs=4, hyper=dict(train_freq=1, gradient_steps=2, disc_train_freq=8)),
}


class Clock:
    """Accumulates wall time per part; ``wrap`` replaces a bound method by a timed one."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, owner: Any, name: str, part: str) -> None:
        fn: Callable[..., Any] = getattr(owner, name)

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[part] += time.perf_counter() - t0

        setattr(owner, name, timed)


def build(config: Any, steps: int, method: str = "V", cadence: str = "official", learning_starts: int = 1000,
          demos_per_instance: int = 2, demos: Any = None) -> Any:
    """A model of ``config`` at ``cadence``, warmed up to ``learning_starts`` (untimed), logging to nowhere; its demos
    are ``demos`` if given (the same config's, recorded once for several models), else recorded here."""
    import torch as th
    from stable_baselines3.common.logger import configure

    import sb3_gasil  # noqa: F401

    th.set_num_threads(1)
    c = CADENCES[cadence]
    config = config.with_method(method).replace(n_envs=c["n_envs"])
    config = config.with_hyperparams(learning_starts=learning_starts, **c["hyper"])
    if "progressive_schedule" in config.hyperparams:  # keep alpha moving within the short run
        config = config.with_hyperparams(progressive_schedule=dict(unit="env_steps", stable_steps=steps // 5,
                                                                   growth_steps=steps // 2))
    if demos is None:
        demos = config.record_demos(seed=0, episodes_per_instance=demos_per_instance)
    model = config.build_model(0, demos, verbose=0)
    model.set_logger(configure(None, []))
    model.learn(learning_starts)
    return model


class LearnTimer:
    """``model.learn`` with its wall time split into :data:`PARTS` (no change to the library).

    The model's methods are wrapped once, at construction; each :meth:`learn` continues the run
    (``reset_num_timesteps=False``) and adds to the same clock, so that a timed run can be cut into
    parts with other work between them (:mod:`benchmarks.training_share` times random actions there).
    """

    def __init__(self, model: Any) -> None:
        self.model, self.clock = model, Clock()
        clock, venv = self.clock, model.get_env()
        clock.wrap(venv, "step_wait", "env step")
        for env in getattr(venv, "envs", []):
            cur = env
            while cur is not None:
                if type(cur).__name__ == "PointCloudObservationWrapper":
                    clock.wrap(cur, "observation", "point-cloud wrapper")
                cur = getattr(cur, "env", None)
        clock.wrap(model.policy, "predict", "policy inference")
        clock.wrap(model.replay_buffer, "add", "replay add")
        clock.wrap(model.replay_buffer, "sample", "replay sample")
        clock.wrap(model.adversary, "observe", "B_G add")
        clock.wrap(model.adversary, "reward", "reward relabelling")
        model._attach_reward()  # the replay buffer holds the bound method: hand it the timed one
        clock.wrap(model.adversary, "train", "D update")
        clock.wrap(model, "train", "train")
        if model.self_imitation_callback is not None:
            clock.wrap(model.self_imitation_callback, "_finish_episode", "self-imitation pushes")
        clock.wrap(model.logger, "dump", "logging")
        self._updates0, self._disc0 = int(model._n_updates), int(model.adversary.disc_updates_done)
        self.steps = 0
        #: wall seconds of each :meth:`learn` call
        self.part_seconds: list[float] = []

    @property
    def total_seconds(self) -> float:
        return sum(self.part_seconds)

    def learn(self, steps: int) -> float:
        """``steps`` more env steps of training; their wall seconds."""
        t0 = time.perf_counter()
        self.model.learn(steps, reset_num_timesteps=False)
        seconds = time.perf_counter() - t0
        self.steps += steps
        self.part_seconds.append(seconds)
        return seconds

    def result(self) -> dict[str, Any]:
        """The parts of every :meth:`learn` so far: seconds, shares, env steps/s, updates made."""
        model, total = self.model, self.total_seconds
        s = dict(self.clock.seconds)
        # Nested parts: sampling holds the relabelling; train holds sampling, relabelling and the D phase.
        sample_total = s.pop("replay sample", 0.0)
        train_total = s.pop("train", 0.0)
        s["replay sample"] = sample_total - s.get("reward relabelling", 0.0)
        s["SAC update"] = train_total - sample_total - s.get("D update", 0.0)
        s["env step"] = s.get("env step", 0.0) - s.get("point-cloud wrapper", 0.0)
        s["other"] = total - sum(v for k, v in s.items() if k != "other")
        parts = {p: s.get(p, 0.0) for p in PARTS}
        return {"n_envs": model.get_env().num_envs, "steps": self.steps, "total_seconds": total,
                "env_steps_per_s": self.steps / total, "seconds": parts, "share": {p: v / total for p, v in parts.items()},
                "sac_updates": int(model._n_updates) - self._updates0,
                "disc_updates": int(model.adversary.disc_updates_done) - self._disc0}


def timed_learn(model: Any, steps: int) -> dict[str, Any]:
    """``model.learn(steps)`` with its wall time split into :data:`PARTS` (see :class:`LearnTimer`)."""
    timer = LearnTimer(model)
    timer.learn(steps)
    return timer.result()


ENCODERS = ("separate", "shared")


def measure(profile: str, steps: int, method: str = "V", cadence: str = "official",
            encoder: str = "separate") -> dict[str, Any]:
    """One profile's run at one cadence: ``steps`` env steps after a 1000-step warm-up, split into parts;
    ``encoder``: the point-cloud policy's ``encoder_layout`` (``"separate"``, ``"shared"``, ...)."""
    from sb3_gasil.experiments.zoo import ExperimentConfig
    from sb3_gasil.policies.sac import with_encoder_layout

    config = ExperimentConfig.from_yaml(PROFILES[profile])
    label = profile
    if profile != "state":  # the layout named, whatever the zoo profile's default
        config = config.with_hyperparams(policy_kwargs=with_encoder_layout(config.hyperparams.get("policy_kwargs", {}),
                                                                           encoder))
        label = f"{profile}, {encoder} encoder{'s' if encoder == 'separate' else ''}"
    model = build(config, steps, method, cadence)
    return {"profile": label, "method": method, "cadence": cadence, "encoder": encoder, **timed_learn(model, steps)}


def plot(results: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['profile']}\n{r['cadence']}, {r['method']}" for r in results]
    fig, ax = plt.subplots(figsize=(2.2 * len(results) + 3, 4.2))
    bottom = [0.0] * len(results)
    colors = plt.get_cmap("tab20").colors  # 12 parts: no colour twice
    for part, color in zip(PARTS, colors):
        values = [r["share"][part] for r in results]
        ax.bar(labels, values, bottom=bottom, label=part, color=color)
        bottom = [b + v for b, v in zip(bottom, values)]
    ax.set_ylabel("share of training wall time")
    ax.legend(fontsize=7, bbox_to_anchor=(1.02, 1), loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def table(results: list[dict[str, Any]]) -> str:
    head = "| part | " + " | ".join(f"{r['profile']} ({r['cadence']}, {r['method']})" for r in results) + " |"
    lines = [head, "|" + " --- |" * (len(results) + 1)]
    for part in PARTS:
        cells = [f"{r['seconds'][part]:.1f} s ({100 * r['share'][part]:.0f}%)" for r in results]
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    lines.append("| total (env steps/s) | " + " | ".join(f"{r['total_seconds']:.1f} s ({r['env_steps_per_s']:.0f})"
                                                         for r in results) + " |")
    return "\n".join(lines)


def run(quick: bool = False, steps: int = 6400, method: str = "V", profiles: Sequence[str] = tuple(PROFILES),
        cadences: Sequence[str] = tuple(CADENCES), encoders: Sequence[str] = ENCODERS) -> dict[str, Any]:
    """Every profile at every cadence (the point-cloud one with each encoder layout); point clouds get
    half the env steps of the state profile."""
    steps = 640 if quick else steps
    results = [measure(p, steps if p == "state" else steps // 2, method, cadence, encoder)
               for p in profiles for cadence in cadences
               for encoder in (("separate",) if p == "state" else encoders)]
    return {"runs": results, "table": table(results)}


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=6400, help="env steps of the state profile (point clouds: half)")
    parser.add_argument("--method", default="V")
    parser.add_argument("--profiles", nargs="+", choices=tuple(PROFILES), default=list(PROFILES))
    parser.add_argument("--cadences", nargs="+", choices=tuple(CADENCES), default=list(CADENCES))
    parser.add_argument("--encoders", nargs="+", choices=ENCODERS, default=list(ENCODERS),
                        help="the point-cloud policy's encoder layouts")
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--name", default="profile_breakdown", help="file stem of the .json, .md and .png written")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = run(steps=args.steps, method=args.method, profiles=args.profiles, cadences=args.cadences,
              encoders=args.encoders)
    write(res, out, args.name)
    print(res["table"])


def write(res: dict[str, Any], out: Path, name: str = "profile_breakdown") -> None:
    """``<name>.json``, ``<name>.md`` (the table) and ``<name>.png`` (the stacked bars) in ``out``."""
    write_result(out, name, res, res["table"])
    plot(res["runs"], out / f"{name}.png")


if __name__ == "__main__":
    main()
