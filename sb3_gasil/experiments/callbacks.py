"""Callbacks of a training run: success on a split's instances, the policy's action error on demos, and the
process's resident memory, each logged through SB3's logger."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_gasil.common.obs import index_obs, to_torch_obs


def _check_positive_ints(**values: Any) -> None:
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{key}: expected a positive integer, got {value!r}")


class SuccessEvalCallback(BaseCallback):
    """Success rate on a split's instances every ``eval_freq`` steps, logged as ``eval/<name>_success``.

    Per instance too, as ``eval/<name>_success/<instance>`` (csv and TensorBoard, not stdout).

    Steps are env steps for the RL algorithms and gradient updates for :class:`~sb3_gasil.algorithms.bc.BC`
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
        from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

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
        from sb3_gasil.common.atomic import atomic_write_text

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
    over the demo steps and the action dimensions, as :class:`~sb3_gasil.algorithms.bc.BC`'s ``bc/action_mse`` on its
    training batches) and, per action dimension, ``eval/<name>_action_mse/<d>`` (csv and TensorBoard, not
    stdout). Demos of held-out instances tell overfitting to the training instances from underfitting:
    a training loss that keeps falling while this one rises. Steps are env steps for the RL algorithms
    and gradient updates for BC; no random number is drawn, so training runs as it would without it.

    :param demos: the demonstrations to measure on (a :class:`~sb3_gasil.data.demos.DemoDataset` or ``.h5`` path)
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
        from sb3_gasil.data.demos import demos_for, scale_demo_actions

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
