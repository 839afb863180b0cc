"""Scripted-expert demonstrations of a SAPIEN task, written by ManiSkill's ``RecordEpisode``.

The files are ManiSkill's ``.h5`` + ``.json`` pair with the point-cloud
observations of :func:`~sb3_gasil.envs.maniskill.factory.make_env` under
``obs/``, the env states, and each episode's ``reset_kwargs`` (seed and
``options.instance_id``), so :func:`sb3_gasil.data.demos.load_demos` reads them back
and ManiSkill's replay tools can replay them. Only successful episodes are kept.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from sb3_gasil.common.rollout import expert_actor, run_episode
from sb3_gasil.envs.maniskill.factory import make_env


def _record_wrapper(env: Any) -> Any:
    from mani_skill.utils.wrappers.record import RecordEpisode

    cur = env
    while cur is not None:
        if isinstance(cur, RecordEpisode):
            return cur
        cur = getattr(cur, "env", None)
    raise TypeError("expected an env wrapped in RecordEpisode")


def record_demos(
    env_id: str,
    out: str | Path,
    episodes_per_instance: int,
    split: str = "train",
    seed: int = 0,
    instance_ids: Optional[Sequence[int]] = None,
    source: str = "mesh",
    n_points: int = 1200,
    max_attempts_per_episode: int = 3,
    progress: Optional[Callable[[int, int], None]] = None,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Run the task's expert on each instance and keep its successful episodes in ``out`` (.h5, .json beside it).

    Episode ``k`` of the run is reset with seed ``seed + k``. Returns counts per
    instance: ``{"episodes": n_kept, "attempts": n_run, "per_instance": {id: (kept, run)}}``.
    """
    out = Path(out)
    if out.suffix != ".h5":
        raise ValueError(f"out: expected a .h5 path, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    env = make_env(env_id, source=source, n_points=n_points, record_dir=str(out.parent), trajectory_name=out.stem, **env_kwargs)
    recorder = _record_wrapper(env)
    base: Any = env.unwrapped
    ids = list(instance_ids) if instance_ids is not None else list(base.instance_ids(split))
    expert = base.make_expert()
    wanted = len(ids) * episodes_per_instance
    per_instance: dict[int, tuple[int, int]] = {}
    kept = attempts = 0
    episode_seed = seed
    try:
        for iid in ids:
            got = tries = 0
            while got < episodes_per_instance and tries < episodes_per_instance * max_attempts_per_episode:
                tries += 1
                success = run_episode(env, expert_actor(expert), instance_id=int(iid), seed=episode_seed,
                                      on_reset=expert.reset).success
                episode_seed += 1
                recorder.flush_trajectory(save=success)
                got += int(success)
                if progress is not None:
                    progress(kept + got, wanted)
            per_instance[int(iid)] = (got, tries)
            kept += got
            attempts += tries
    finally:
        env.close()
    return {"episodes": kept, "attempts": attempts, "per_instance": per_instance, "path": str(out)}
