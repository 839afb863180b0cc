"""Self-imitation (the policy's own successes join the expert buffer).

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

import warnings
from typing import Any, Callable, Optional

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_gasil.buffers.expert import AnyExpertBuffer, InstanceBalancedExpertBuffer
from sb3_gasil.buffers.storage import DEMO_SOURCE, SELF_SOURCE
from sb3_gasil.common.obs import index_obs, stack_obs
from sb3_gasil.common.type_aliases import NpObs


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
