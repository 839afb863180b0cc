"""What an adversarial imitation run looks like from inside: the numbers that tell why it learns or falls back.

:class:`AdversarialDiagnosticsCallback` logs, every ``freq`` env steps, under ``diag/*``:

- ``diag/q_demo``, ``diag/q_demo_pi``, ``diag/q_policy``: the critics' min-Q on the demos' (s, a), on the demos'
  states with the policy's deterministic action, and on the policy's own recent (s, a);
- ``diag/reward_demo``, ``diag/reward_demo_pi``, ``diag/reward_policy``: D's reward on the same three sets;
- ``diag/reward_swap/<d>``: D's reward on the demos' (s, a) with only action dimension ``d`` replaced by the
  policy's: how much of D's verdict rests on that dimension;
- ``diag/policy_std/<d>``: the policy's standard deviation per action dimension on the demos' states (before
  ``tanh``), and ``diag/bc_mse``: the squared distance of its deterministic action from the demos';
- ``diag/entropy/<d>`` and ``diag/entropy_squash/<d>``: the policy's entropy per action dimension on its own
  recent states, as SAC's temperature tuning estimates it (``-log pi`` of a sampled action), and the share of it
  that the ``tanh`` squashing takes (``E[log(1 - tanh(u)^2)]``, very negative where the mean sits at the box's
  edge); ``diag/entropy`` their sum beside ``diag/target_entropy``, SAC's target (the temperature rises while the
  first is below the second);
- ``diag/demo_share_replay``: the share of SAC's replay that is demonstrations (``prefill_replay_with_demos``),
  which is the share of demos in its uniform batches;
- per finished episode since the last record: ``diag/ep_success``, ``diag/ep_reward_success`` and
  ``diag/ep_reward_failed`` (D's mean reward along successful and failed episodes), and the last value of each
  ``info_keys`` entry at the end of failed episodes (``diag/failed_final/<key>``, e.g. how far the drawer was open).

It draws nothing from the model's generators (its demo batch and the noise of its sampled actions come from its own
seeded generators, the policy is otherwise queried deterministically), so a run trains exactly as it would without
it.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Optional, Sequence

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_gasil.common.obs import concat_obs, index_obs, stack_obs, to_torch_obs
from sb3_gasil.common.type_aliases import NpObs

#: the epsilon of SB3's ``TanhBijector.log_prob_correction`` (``log(1 - tanh(u)^2 + eps)``)
SB3_SQUASH_EPSILON = 1e-6


class AdversarialDiagnosticsCallback(BaseCallback):
    """Logs ``diag/*`` (see the module's docstring) for a GAILSAC or GAILTQC model.

    :param freq: env steps between two records
    :param n_pairs: demo pairs and recent policy pairs in each measure
    :param info_keys: info entries whose value at the end of failed episodes is logged
    :param seed: seeds the choice of demo pairs
    """

    def __init__(self, freq: int = 2000, n_pairs: int = 1024, info_keys: Sequence[str] = (), seed: int = 0,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        if freq < 1 or n_pairs < 1:
            raise ValueError(f"freq and n_pairs: expected >= 1, got {freq} and {n_pairs}")
        self.freq = int(freq)
        self.n_pairs = int(n_pairs)
        self.info_keys = tuple(info_keys)
        self.seed = seed
        self._next = self.freq
        self._recent: deque[tuple[NpObs, np.ndarray]] = deque(maxlen=self.n_pairs)
        self._episodes: list[list[tuple[NpObs, np.ndarray]]] = []
        self._finished: list[dict[str, Any]] = []
        self._demo: Optional[tuple[Any, th.Tensor]] = None
        self._noise = th.Generator().manual_seed(seed)

    def _on_training_start(self) -> None:
        scaled = self.model._scaled_demos()  # type: ignore[attr-defined]
        if scaled is None or len(scaled) == 0:
            raise ValueError("AdversarialDiagnosticsCallback needs a model with expert_demos")
        obs = concat_obs([index_obs(t.obs, slice(0, len(t))) for t in scaled.trajectories])
        actions = np.concatenate([t.actions for t in scaled.trajectories])
        idx = np.random.default_rng(self.seed).choice(len(actions), size=min(self.n_pairs, len(actions)), replace=False)
        self._demo = (to_torch_obs(index_obs(obs, idx), self.model.device), th.as_tensor(actions[idx], device=self.model.device))
        self._episodes = [[] for _ in range(self.training_env.num_envs)]

    def _on_step(self) -> bool:
        obs, actions = self.model._last_obs, self.locals["buffer_actions"]  # s_t and a_t (a_t in [-1, 1])
        for env_idx in range(len(actions)):
            pair = (index_obs(obs, env_idx), np.asarray(actions[env_idx], np.float32))  # type: ignore[arg-type]
            self._recent.append(pair)
            self._episodes[env_idx].append(pair)
        for env_idx, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"])):
            if done:
                self._finish_episode(self._episodes[env_idx], info)
                self._episodes[env_idx] = []
        if self.num_timesteps >= self._next:
            self._next += self.freq
            self.record()
        return True

    def _reward(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        return self.model.adversary.reward(obs, actions).reshape(-1)  # type: ignore[attr-defined]

    def _finish_episode(self, pairs: list[tuple[NpObs, np.ndarray]], info: dict[str, Any]) -> None:
        if not pairs:
            return
        obs = to_torch_obs(stack_obs([p[0] for p in pairs]), self.model.device)
        actions = th.as_tensor(np.stack([p[1] for p in pairs]), device=self.model.device)
        success = bool(info.get("success", False))
        entry: dict[str, Any] = {"success": success, "reward": float(self._reward(obs, actions).mean())}
        if not success:
            entry.update({key: float(info[key]) for key in self.info_keys if key in info})
        self._finished.append(entry)

    @th.no_grad()
    def _min_q(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        q = self.model.critic(obs, actions)  # type: ignore[attr-defined]
        if isinstance(q, (tuple, list)):  # SAC: one (B, 1) value per critic
            return th.cat(q, dim=1).min(dim=1).values
        return q.mean(dim=2).min(dim=1).values  # TQC: (B, critics, quantiles)

    def _record_entropy(self, actor: Any, obs: Any) -> None:
        """``diag/entropy*`` on ``obs``: ``-log pi(a|s)`` of one sampled action per state, split by dimension."""
        mean_actions, log_std, _ = actor.get_action_dist_params(obs)
        if log_std.dim() != 2:  # gSDE: no per-dimension Gaussian to split
            return
        noise = th.randn(mean_actions.shape, generator=self._noise).to(mean_actions.device)
        pre_tanh = mean_actions + log_std.exp() * noise
        gaussian = -0.5 * noise ** 2 - log_std - 0.5 * float(np.log(2 * np.pi))  # log N(u; mu, sigma)
        squash = th.log(1 - th.tanh(pre_tanh) ** 2 + SB3_SQUASH_EPSILON)  # SB3's correction, its epsilon
        entropy = -(gaussian - squash)  # -log pi of the squashed action, per dimension
        for d in range(entropy.shape[1]):
            self.logger.record(f"diag/entropy/{d}", float(entropy[:, d].mean()))
            self.logger.record(f"diag/entropy_squash/{d}", float(squash[:, d].mean()))
        self.logger.record("diag/entropy", float(entropy.sum(dim=1).mean()))
        target = getattr(self.model, "target_entropy", None)
        if target is not None:
            self.logger.record("diag/target_entropy", float(target))

    @th.no_grad()
    def record(self) -> None:
        """Log the measures now (called every ``freq`` env steps)."""
        assert self._demo is not None
        log = self.logger.record
        demo_obs, demo_actions = self._demo
        actor = self.model.actor  # type: ignore[attr-defined]
        was_training = actor.training
        actor.set_training_mode(False)
        mean_actions, log_std, _ = actor.get_action_dist_params(demo_obs)
        pi_actions = th.tanh(mean_actions)
        log("diag/q_demo", float(self._min_q(demo_obs, demo_actions).mean()))
        log("diag/q_demo_pi", float(self._min_q(demo_obs, pi_actions).mean()))
        log("diag/reward_demo", float(self._reward(demo_obs, demo_actions).mean()))
        log("diag/reward_demo_pi", float(self._reward(demo_obs, pi_actions).mean()))
        log("diag/bc_mse", float(((pi_actions - demo_actions) ** 2).mean()))
        for d in range(demo_actions.shape[1]):
            swapped = demo_actions.clone()
            swapped[:, d] = pi_actions[:, d]
            log(f"diag/reward_swap/{d}", float(self._reward(demo_obs, swapped).mean()))
            log(f"diag/policy_std/{d}", float(log_std[:, d].exp().mean()) if log_std.dim() == 2 else float("nan"))
        if self._recent:
            obs = to_torch_obs(stack_obs([p[0] for p in self._recent]), self.model.device)
            actions = th.as_tensor(np.stack([p[1] for p in self._recent]), device=self.model.device)
            log("diag/q_policy", float(self._min_q(obs, actions).mean()))
            log("diag/reward_policy", float(self._reward(obs, actions).mean()))
            self._record_entropy(actor, obs)
        actor.set_training_mode(was_training)
        demos_in_replay = getattr(self.model, "prefilled_demo_transitions", 0)
        replay = self.model.replay_buffer  # type: ignore[attr-defined]
        if replay is not None and replay.size() > 0 and not replay.full:  # (a full ring may have dropped demos)
            log("diag/demo_share_replay", demos_in_replay / (replay.size() * replay.n_envs))
        if self._finished:
            log("diag/ep_success", float(np.mean([e["success"] for e in self._finished])))
            for name, success in (("success", True), ("failed", False)):
                rewards = [e["reward"] for e in self._finished if e["success"] == success]
                log(f"diag/ep_reward_{name}", float(np.mean(rewards)) if rewards else float("nan"))
            for key in self.info_keys:
                values = [e[key] for e in self._finished if not e["success"] and key in e]
                if values:
                    log(f"diag/failed_final/{key}", float(np.mean(values)))
        self._finished = []
