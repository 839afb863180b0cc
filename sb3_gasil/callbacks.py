"""Callbacks: self-imitation (the policy's own successes join the expert buffer).

:class:`SelfImitationCallback` follows every env's running episode. When one
ends by success - terminated with ``info["success"]``, not cut by a time limit -
the whole episode goes into the expert buffer, in its instance's slot. It also
counts episodes and successes per instance (the paper's Fig. 6 data).

What is pushed with each state is a choice (``actions``): ``"sampled"``, the
actions the rollout took (the paper's and the authors' code), or ``"mean"``, the
policy's mean action at each of the episode's states, computed in one batch when
the episode is pushed. Early in training SAC's sampled actions are mostly
exploration noise (the entropy coefficient starts at 1), so pushing them teaches
the discriminator that noise is expert-like.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_gasil.expert_buffers import AnyExpertBuffer, InstanceBalancedExpertBuffer
from sb3_gasil.storage import DEMO_SOURCE, SELF_SOURCE, index_obs, stack_obs, to_torch_obs
from sb3_gasil.type_aliases import NpObs


def _env_copy(obs: NpObs, i: int) -> NpObs:
    """Env ``i``'s observation, copied: the vector env reuses its buffers on the next step."""
    view = index_obs(obs, i)
    return {k: v.copy() for k, v in view.items()} if isinstance(view, dict) else view.copy()


class SelfImitationCallback(BaseCallback):
    """Pushes the policy's successful episodes, whole, into the expert buffer.

    Works with any number of envs: each env's episode is tracked on its own, and
    the episode's ``instance_id`` is read from the info of its last step. Episodes
    running when training stops are dropped if the next ``learn`` resets the envs,
    and resumed if it does not, so none is pushed twice.

    :param expert_buffer: the buffer, or a function returning it (GAILSAC rebuilds it on load)
    :param success_key: the info key that flags success
    :param actions: ``"sampled"`` (the rollout's actions) or ``"mean"`` (the policy's mean action at each state)
    :param start_timesteps: env steps before which successes are counted but not pushed
    :param unreported_after: finished episodes after which expert-buffer slots that no env has
        reported are warned about (once)
    :raises KeyError: at the first episode end whose info has no ``instance_id``
    """

    def __init__(
        self,
        expert_buffer: Optional[AnyExpertBuffer] = None,
        buffer_getter: Optional[Callable[[], AnyExpertBuffer]] = None,
        success_key: str = "success",
        actions: str = "sampled",
        start_timesteps: int = 0,
        unreported_after: int = 1000,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if (expert_buffer is None) == (buffer_getter is None):
            raise ValueError("give exactly one of expert_buffer and buffer_getter")
        if actions not in ("sampled", "mean"):
            raise ValueError(f"actions: expected 'sampled' or 'mean', got {actions!r}")
        self.actions = actions
        self.start_timesteps = int(start_timesteps)
        self._buffer = expert_buffer
        self._buffer_getter = buffer_getter
        self.success_key = success_key
        self.episodes: dict[int, int] = {}
        self.successes: dict[int, int] = {}
        self.pushed_episodes = 0
        self.pushed_transitions = 0
        self.skipped_no_slot = 0
        self.skipped_early = 0
        self._running: list[list[tuple[NpObs, np.ndarray]]] = []
        self._last_seen_timesteps: Optional[int] = None
        #: episodes ended before the check for slots no env reports (warned once)
        self.unreported_after = unreported_after
        self._episodes_seen = 0
        self._warned_unreported = False

    @property
    def expert_buffer(self) -> AnyExpertBuffer:
        if self._buffer is not None:
            return self._buffer
        assert self._buffer_getter is not None
        return self._buffer_getter()

    def _on_training_start(self) -> None:
        n_envs = self.model.get_env().num_envs  # type: ignore[union-attr]
        # A learn() that reset the envs (or a new env after load) starts every episode afresh.
        if self._last_seen_timesteps != self.model.num_timesteps or len(self._running) != n_envs:
            self._running = [[] for _ in range(n_envs)]

    def _current_obs(self) -> NpObs:
        model = self.model
        if getattr(model, "_vec_normalize_env", None) is not None and model._last_original_obs is not None:
            return model._last_original_obs  # type: ignore[return-value]
        return model._last_obs  # type: ignore[return-value]

    def _on_step(self) -> bool:
        obs = self._current_obs()  # s_t: the model updates it after this call
        actions = np.asarray(self.locals["buffer_actions"])
        dones = self.locals["dones"]
        infos = self.locals["infos"]
        for i, done in enumerate(dones):
            self._running[i].append((_env_copy(obs, i), np.array(actions[i], dtype=np.float32)))
            if done:
                self._finish_episode(i, infos[i])
        self._last_seen_timesteps = self.model.num_timesteps
        return True

    def _finish_episode(self, env_idx: int, info: dict[str, Any]) -> None:
        steps = self._running[env_idx]
        self._running[env_idx] = []
        if "instance_id" not in info:
            # Without it no success could ever be pushed: Methods III-V would quietly be Method I.
            raise KeyError(
                f"self-imitation: env {env_idx}'s info at the end of an episode has no 'instance_id' key "
                f"(keys: {sorted(info)}); the category envs set it (sb3_gasil.envs), a custom env must too"
            )
        iid = int(info["instance_id"])
        self._check_reported(iid)
        success = bool(info.get(self.success_key, False)) and not info.get("TimeLimit.truncated", False)
        self.episodes[iid] = self.episodes.get(iid, 0) + 1
        if not success:
            return
        self.successes[iid] = self.successes.get(iid, 0) + 1
        buffer = self.expert_buffer
        if not buffer.has_slot(iid):
            self.skipped_no_slot += 1
            return
        if self.model.num_timesteps < self.start_timesteps:
            self.skipped_early += 1
            return
        obs = stack_obs([s[0] for s in steps])
        acts = self._mean_actions(obs) if self.actions == "mean" else np.stack([s[1] for s in steps])
        buffer.add(obs, acts, iid, source=SELF_SOURCE)
        self.pushed_episodes += 1
        self.pushed_transitions += len(steps)

    def _check_reported(self, iid: int) -> None:
        """Warn once, after every env has finished a few episodes, about slots no env ever reports."""
        self._episodes_seen += 1
        if self._warned_unreported or self._episodes_seen < self.unreported_after:
            return
        self._warned_unreported = True
        ids = getattr(self.expert_buffer, "instance_ids", None)
        if ids is None:
            return
        never = sorted(set(int(i) for i in ids) - set(self.episodes) - {iid})
        if never:
            warnings.warn(
                f"self-imitation: no env has reported instance_id {never} in {self._episodes_seen} episodes, but the "
                f"expert buffer has slots for them (expert_instance_ids or the demos): those slots can never take "
                f"a success; check that the envs' instances match the demos'",
                stacklevel=2,
            )

    def _mean_actions(self, obs: NpObs) -> np.ndarray:
        """The policy's deterministic actions at ``obs``, in the buffers' [-1, 1] scale."""
        policy = self.model.policy
        obs_tensor, _ = policy.obs_to_tensor(obs)
        with th.no_grad():
            actions = policy._predict(obs_tensor, deterministic=True)  # squashed: already in [-1, 1]
        return actions.cpu().numpy().astype(np.float32).reshape(len(actions), -1)

    def record_buffer_stats(self, logger: Any) -> None:
        """The ``clib/*`` values: what B_E holds, how batches draw from it, and the pushes so far.

        Called by the model when it dumps its logs. Per-instance values go to csv and
        TensorBoard only (42 rows would drown the stdout table).
        """
        buffer = self.expert_buffer
        logger.record("clib/pushed_episodes", self.pushed_episodes)
        logger.record("clib/demo_share", buffer.demo_share())
        if isinstance(buffer, InstanceBalancedExpertBuffer):
            for iid, fill in buffer.slot_fills().items():
                logger.record(f"clib/slot_fill/{iid}", fill, exclude="stdout")
            for iid, share in buffer.slot_demo_shares().items():
                logger.record(f"clib/demo_share/{iid}", share, exclude="stdout")
        for iid, share in buffer.instance_shares().items():
            logger.record(f"clib/slot_share/{iid}", share, exclude="stdout")
        for iid, share in buffer.sampling_shares().items():
            logger.record(f"clib/sample_share/{iid}", share, exclude="stdout")
        # How noisy the pushed actions are next to the demos' (the evidence for self_imitation_actions).
        for name, source in (("demo", DEMO_SOURCE), ("self", SELF_SOURCE)):
            held = buffer.actions_of(source)
            if len(held) > 1:
                logger.record(f"clib/action_std_{name}", float(held.std(axis=0).mean()))
                logger.record(f"clib/action_abs_{name}", float(np.abs(held).mean()))
        for iid, rate in self.success_rates().items():
            logger.record(f"clib/success_rate/{iid}", rate, exclude="stdout")

    def success_rates(self) -> dict[int, float]:
        """Per-instance success rate of the policy's training episodes so far."""
        return {i: self.successes.get(i, 0) / n for i, n in sorted(self.episodes.items()) if n > 0}

    def state_dict(self) -> dict[str, Any]:
        """Counters, for checkpoints (running episodes are not kept across a save)."""
        return {
            "episodes": {str(k): v for k, v in self.episodes.items()},
            "successes": {str(k): v for k, v in self.successes.items()},
            "pushed_episodes": self.pushed_episodes,
            "pushed_transitions": self.pushed_transitions,
            "skipped_no_slot": self.skipped_no_slot,
            "skipped_early": self.skipped_early,
        }

    def checkpoint_state(self) -> dict[str, Any]:
        """What a resume-equivalent checkpoint adds to :meth:`state_dict`: the episodes in flight."""
        return {
            "running": self._running,
            "last_seen_timesteps": self._last_seen_timesteps,
            "episodes_seen": self._episodes_seen,
            "warned_unreported": self._warned_unreported,
        }

    def load_checkpoint_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`checkpoint_state`; ``running=None`` (the envs were reset) drops the episodes in flight."""
        self._episodes_seen = int(state["episodes_seen"])
        self._warned_unreported = bool(state["warned_unreported"])
        if state["running"] is None:
            self._running, self._last_seen_timesteps = [], None
        else:
            self._running = state["running"]
            self._last_seen_timesteps = state["last_seen_timesteps"]

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        self.episodes = {int(k): int(v) for k, v in state["episodes"].items()}
        self.successes = {int(k): int(v) for k, v in state["successes"].items()}
        self.pushed_episodes = int(state["pushed_episodes"])
        self.pushed_transitions = int(state["pushed_transitions"])
        self.skipped_no_slot = int(state["skipped_no_slot"])
        self.skipped_early = int(state.get("skipped_early", 0))
        self._running = []
        self._last_seen_timesteps = None


def _check_positive_ints(**values: Any) -> None:
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{key}: expected a positive integer, got {value!r}")


class SuccessEvalCallback(BaseCallback):
    """Success rate on a split's instances every ``eval_freq`` steps, logged as ``eval/<name>_success``.

    Per instance too, as ``eval/<name>_success/<instance>`` (csv and TensorBoard, not stdout).

    Steps are env steps for the RL algorithms and gradient updates for :class:`~sb3_gasil.bc.BC`
    (whatever the model's ``num_timesteps`` counts). The deterministic policy is evaluated,
    which draws no random numbers, so training runs as it would without the callback.

    :param eval_env: a single env of the category (not vectorised), with a time limit
    :param instance_ids: the instances to run (e.g. ``env.unwrapped.instance_ids("heldout")``)
    :param eval_freq: steps between evaluations
    :param episodes_per_instance: episodes per instance and evaluation
    :param min_episodes: the fewest episodes of one evaluation: with few instances, each runs
        ``ceil(min_episodes / len(instance_ids))`` episodes instead (a one-task env such as PushCube-v1
        would otherwise keep its best model on a single episode's outcome)
    :param name: the split's name in the logged key
    :param seed: episode seeds start here, the same at every evaluation
    :param best_model_save_path: where to keep the model of the best evaluation so far (a ``.zip`` path, as
        SB3's ``EvalCallback`` keeps ``best_model.zip``), with a ``.json`` beside it naming its step and success;
        a run that falls back after its peak still leaves its best model. ``None``: keep none. A best model
        picked on held-out instances has an optimistic held-out success (it was chosen on them): report the
        final model's, or pick on the training instances, where that matters
    """

    def __init__(self, eval_env: Any, instance_ids: list[int], eval_freq: int, episodes_per_instance: int = 1,
                 name: str = "heldout", seed: int = 900_000, verbose: int = 0,
                 best_model_save_path: Optional[Union[str, Path]] = None, min_episodes: int = 1) -> None:
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq: expected >= 1, got {eval_freq}")
        _check_positive_ints(episodes_per_instance=episodes_per_instance, min_episodes=min_episodes)
        if len(instance_ids) == 0:
            raise ValueError(f"instance_ids: no instances to evaluate on the {name!r} split")
        self.best_model_save_path = None if best_model_save_path is None else Path(best_model_save_path)
        if self.best_model_save_path is not None and self.best_model_save_path.suffix != ".zip":
            raise ValueError(f"best_model_save_path: expected a .zip path, got {best_model_save_path}")
        #: the best evaluation so far, ``(step, success)``; read back from the ``.json`` on a resumed run
        self.best: Optional[tuple[int, float]] = self._read_best()
        self.eval_env = eval_env
        self.instance_ids = list(instance_ids)
        self.eval_freq = int(eval_freq)
        #: episodes per instance at each evaluation: ``episodes_per_instance``, raised to reach ``min_episodes``
        self.episodes_per_instance = max(int(episodes_per_instance), -(-int(min_episodes) // len(self.instance_ids)))
        self.name = name
        self.seed = seed
        self.curve: list[tuple[int, float]] = []
        self.seconds: list[float] = []  # wall time of each evaluation, to keep it out of training time
        #: training wall time (this callback's evaluations left out) at each point of ``curve``
        self.curve_seconds: list[float] = []
        self._seconds_before = 0.0  # training seconds before this process (a resumed run's)
        self._next = self.eval_freq
        self._started = time.perf_counter()

    def _on_training_start(self) -> None:
        self._started = time.perf_counter()
        # The first multiple of eval_freq ahead: a resumed run does not make up the evaluations before it.
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate()
        return True

    def checkpoint_state(self) -> dict[str, Any]:
        """The curve so far, for a checkpoint (JSON); :meth:`load_checkpoint_state` goes on from it."""
        return {"curve": [list(p) for p in self.curve], "curve_seconds": list(self.curve_seconds),
                "train_seconds": self._training_seconds(time.perf_counter())}

    def load_checkpoint_state(self, state: dict[str, Any]) -> None:
        """Go on from :meth:`checkpoint_state`: the curve keeps its points, the seconds their sums."""
        self.curve = [(int(s), float(v)) for s, v in state["curve"]]
        self.curve_seconds = [float(s) for s in state["curve_seconds"]]
        self._seconds_before = float(state["train_seconds"])

    def _training_seconds(self, now: float) -> float:
        return self._seconds_before + now - self._started - sum(self.seconds)

    def evaluate(self) -> float:
        from sb3_gasil.evaluation import evaluate_success, model_policy

        start = time.perf_counter()
        self.curve_seconds.append(self._training_seconds(start))
        rates = evaluate_success(model_policy(self.model, deterministic=True), self.eval_env, self.instance_ids,
                                 self.episodes_per_instance, seed=self.seed)
        success = float(np.mean(list(rates.values())))
        self.curve.append((int(self.num_timesteps), success))
        self.logger.record(f"eval/{self.name}_success", success)
        for iid, rate in rates.items():
            self.logger.record(f"eval/{self.name}_success/{iid}", rate, exclude="stdout")
        # As SB3's EvalCallback: written at once, at this step (a short run may never reach log_interval).
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        if self.best_model_save_path is not None and (self.best is None or success > self.best[1]):
            self._save_best(success)
        self.seconds.append(time.perf_counter() - start)
        return success

    def _best_json(self) -> Path:
        assert self.best_model_save_path is not None
        return self.best_model_save_path.with_suffix(".json")

    def _read_best(self) -> Optional[tuple[int, float]]:
        if self.best_model_save_path is None or not self._best_json().is_file():
            return None
        try:
            saved = json.loads(self._best_json().read_text())
            return int(saved["num_timesteps"]), float(saved["success"])
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{self._best_json()}: not a best-model record ({err})") from err

    def _save_best(self, success: float) -> None:
        from sb3_gasil.atomic import atomic_write_text

        assert self.best_model_save_path is not None
        self.best_model_save_path.parent.mkdir(parents=True, exist_ok=True)
        self.model.save(self.best_model_save_path)
        self.best = (int(self.num_timesteps), success)
        atomic_write_text(self._best_json(), json.dumps(
            {"num_timesteps": self.best[0], "success": success, "split": self.name,
             "episodes_per_instance": self.episodes_per_instance, "deterministic": True}, indent=1))
        if self.verbose:
            print(f"new best {self.name} success {success:.3f} at {self.num_timesteps} steps: {self.best_model_save_path}")


class DemoActionErrorCallback(BaseCallback):
    """How far the policy's deterministic action is from demonstrations it is not trained on, every
    ``eval_freq`` steps: a validation loss for behaviour cloning, and a measure of drift for GAILSAC.

    Logged as ``eval/<name>_action_mse`` (the mean squared error in the policy's [-1, 1] action scale,
    over the demo steps and the action dimensions, as :class:`~sb3_gasil.bc.BC`'s ``bc/action_mse`` on its
    training batches) and, per action dimension, ``eval/<name>_action_mse/<d>`` (csv and TensorBoard, not
    stdout). Demos of held-out instances tell overfitting to the training instances from underfitting:
    a training loss that keeps falling while this one rises. Steps are env steps for the RL algorithms
    and gradient updates for BC; no random number is drawn, so training runs as it would without it.

    :param demos: the demonstrations to measure on (a :class:`~sb3_gasil.demos.DemoDataset` or ``.h5`` path)
    :param eval_freq: steps between measurements
    :param name: the key's name
    :param max_transitions: measure on at most this many demo steps (a fixed, seeded subset)
    :param batch_size: demo steps per forward pass
    :param seed: picks the subset
    """

    def __init__(self, demos: Any, eval_freq: int, name: str = "val", max_transitions: int = 4096,
                 batch_size: int = 512, seed: int = 0, verbose: int = 0) -> None:
        super().__init__(verbose)
        _check_positive_ints(eval_freq=eval_freq, max_transitions=max_transitions, batch_size=batch_size)
        self.demos = demos
        self.eval_freq = int(eval_freq)
        self.name = name
        self.max_transitions = int(max_transitions)
        self.batch_size = int(batch_size)
        self.seed = seed
        #: ``(step, mse)`` of each measurement
        self.curve: list[tuple[int, float]] = []
        self._data: Optional[tuple[Any, np.ndarray]] = None
        self._next = self.eval_freq

    def _init_callback(self) -> None:
        from sb3_gasil.demos import demos_for, scale_demo_actions

        demos = demos_for(self.demos, self.model.observation_space, self.model.action_space)  # type: ignore[arg-type]
        if len(demos) == 0:
            raise ValueError(f"{self.name}: no demonstrations to measure the policy's action error on")
        data = scale_demo_actions(demos, self.model.action_space).transitions()  # type: ignore[arg-type]
        n = len(data["actions"])
        idx = np.sort(np.random.default_rng(self.seed).choice(n, size=min(n, self.max_transitions), replace=False))
        self._data = (index_obs(data["obs"], idx), data["actions"][idx].astype(np.float32))

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.measure()
        return True

    def action_errors(self) -> np.ndarray:
        """The squared error of each action dimension, averaged over the demo steps, ``(action_dim,)``."""
        assert self._data is not None, "the callback is not initialised (init_callback(model) first)"
        obs, actions = self._data
        actor: Any = self.model.policy.actor  # type: ignore[union-attr]
        was_training = actor.training
        actor.set_training_mode(False)
        total = np.zeros(actions.shape[1])
        try:
            with th.no_grad():
                for start in range(0, len(actions), self.batch_size):
                    sl = slice(start, start + self.batch_size)
                    pred = actor(to_torch_obs(index_obs(obs, sl), self.model.device), deterministic=True).cpu().numpy()
                    total += ((pred - actions[sl]) ** 2).sum(axis=0)
        finally:
            actor.set_training_mode(was_training)
        return total / len(actions)

    def measure(self) -> float:
        per_dim = self.action_errors()
        mse = float(per_dim.mean())
        self.curve.append((int(self.num_timesteps), mse))
        self.logger.record(f"eval/{self.name}_action_mse", mse)
        for d, value in enumerate(per_dim):
            self.logger.record(f"eval/{self.name}_action_mse/{d}", float(value), exclude="stdout")
        return mse


class ResidentMemoryCallback(BaseCallback):
    """The process's resident memory every ``freq`` env steps: logged as ``memory/rss_mb`` and kept in
    :attr:`trace` as ``(num_timesteps, bytes)``, so that a run that grows (a leak) shows it on its curve.

    :param freq: env steps between two readings (one more at the start and one at the end of training)
    :param children: add the resident memory of the process's children (a ``SubprocVecEnv``'s workers)
    """

    def __init__(self, freq: int = 1000, children: bool = False, verbose: int = 0) -> None:
        super().__init__(verbose)
        if freq < 1:
            raise ValueError(f"freq: expected >= 1 env steps, got {freq}")
        import psutil

        self.freq = int(freq)
        self.children = children
        self.trace: list[tuple[int, int]] = []
        self._process = psutil.Process()
        self._next = 0

    def rss(self) -> int:
        """Resident bytes now."""
        total = self._process.memory_info().rss
        if self.children:
            total += sum(c.memory_info().rss for c in self._process.children(recursive=True))
        return int(total)

    def _read(self) -> None:
        value = self.rss()
        self.trace.append((int(self.num_timesteps), value))
        self.logger.record("memory/rss_mb", value / 2**20)

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.freq + 1) * self.freq
        self._read()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.freq
            self._read()
        return True

    def _on_training_end(self) -> None:
        self._read()
