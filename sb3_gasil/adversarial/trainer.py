"""The adversarial part of GAIL, separable from the RL algorithm that uses it.

:class:`DiscriminatorTrainer` owns the discriminator, its optimizer, the expert
buffer B_E and the generated buffer B_G. An off-policy algorithm needs three
calls: :meth:`~DiscriminatorTrainer.observe` for each rollout step,
:meth:`~DiscriminatorTrainer.reward` when it samples a replay batch, and
:meth:`~DiscriminatorTrainer.train` once per iteration. Nothing in it knows
about SAC, so sb3-contrib's off-policy algorithms can be driven the same way.
"""

from __future__ import annotations

from typing import Any, Optional, Union

import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger

from sb3_gasil.adversarial.discriminator import REWARD_FORMS, Discriminator
from sb3_gasil.adversarial.schedules import ProgressiveSchedule
from sb3_gasil.buffers.expert import AnyExpertBuffer, GeneratedBuffer
from sb3_gasil.buffers.storage import SELF_SOURCE
from sb3_gasil.common.guards import NonFiniteError, check_nan_policy, first_nonfinite_parameter
from sb3_gasil.common.type_aliases import NpObs, TensorObs
from sb3_gasil.policies.torch_layers import twice_differentiable

#: how the relabelled reward is scaled: ``"none"``, or ``"rms"``: divided by a running root mean square of D's
#: reward over the replay batches relabelled so far (the env reward term is added after, unscaled)
REWARD_SCALES = ("none", "rms")
#: weight of each new replay batch in the running mean of D's squared reward (``reward_scale="rms"``)
RMS_MOMENTUM = 0.01


class DiscriminatorTrainer:
    """Trains D to tell expert from generated (s, a) and turns it into a reward.

    :param discriminator: the network; ``logits_generated_is_high``
    :param expert_buffer: B_E (a single FIFO or the per-instance CLIB buffer)
    :param generated_buffer: B_G, emptied after every :meth:`train`
    :param learning_rate: Adam learning rate (paper: 5e-4)
    :param weight_decay: Adam weight decay
    :param batch_size: samples per side per update (paper: 1024)
    :param n_updates: updates per iteration (paper: 5)
    :param env_reward_coef: weight of the env reward added to ``-log D`` (paper's dense variant: 0.5)
    :param schedule: sets the discriminator's alpha (progressive growing); ``None`` keeps alpha at 0
    :param reward_form: ``"neg_log_d"`` (the paper's ``-log D``), ``"logit"`` or ``"log_one_minus_d"``
        (see :mod:`sb3_gasil.adversarial.discriminator`)
    :param grad_penalty: weight ``gamma`` of the R1 penalty ``gamma / 2 * E[|grad D|^2]`` on the expert batch (the
        gradient of D's logit with respect to its floating-point inputs, observations and actions; 0: none). It
        keeps D from growing arbitrarily sharp about the demos, and so its reward from growing without bound
    :param reward_scale: one of :data:`REWARD_SCALES`. ``"rms"`` divides D's reward by a running root mean square of
        it (updated by :meth:`relabel`, an exponential average over replay batches with weight
        :data:`RMS_MOMENTUM`), so that the critic's targets keep one scale while D grows sharper; the sign and
        the order of the rewards are kept (nothing is subtracted), so an episode's end pays as before
    """

    def __init__(
        self,
        discriminator: Discriminator,
        expert_buffer: AnyExpertBuffer,
        generated_buffer: GeneratedBuffer,
        learning_rate: float = 5e-4,
        weight_decay: float = 0.0,
        batch_size: int = 1024,
        n_updates: int = 5,
        env_reward_coef: float = 0.0,
        schedule: Optional[ProgressiveSchedule] = None,
        reward_form: str = "neg_log_d",
        nan_policy: str = "raise",
        grad_penalty: float = 0.0,
        reward_scale: str = "none",
    ) -> None:
        self.nan_policy = check_nan_policy(nan_policy)
        if reward_scale not in REWARD_SCALES:
            raise ValueError(f"reward_scale: expected one of {REWARD_SCALES}, got {reward_scale!r}")
        self.reward_scale = reward_scale
        #: running mean of D's squared reward over the relabelled batches, bias-corrected by its total weight
        self._reward_sq_sum = 0.0
        self._reward_sq_weight = 0.0
        if isinstance(grad_penalty, bool) or not isinstance(grad_penalty, (int, float)) or not grad_penalty >= 0:
            raise ValueError(f"grad_penalty: expected a number >= 0, got {grad_penalty!r}")
        self.grad_penalty = float(grad_penalty)
        #: D updates not applied because their loss was not finite (nan_policy="skip")
        self.nonfinite_batches = 0
        if reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form: expected one of {REWARD_FORMS}, got {reward_form!r}")
        if batch_size < 1 or n_updates < 0:
            raise ValueError(f"expected batch_size >= 1 and n_updates >= 0, got {batch_size}, {n_updates}")
        self.discriminator = discriminator.eval()  # train mode only inside train()
        self.expert_buffer = expert_buffer
        self.generated_buffer = generated_buffer
        self.batch_size = batch_size
        self.n_updates = n_updates
        self.env_reward_coef = env_reward_coef
        self.schedule = schedule
        self.reward_form = reward_form
        self.optimizer = th.optim.Adam(discriminator.parameters(), lr=learning_rate, weight_decay=weight_decay)
        self.disc_updates_done = 0
        self.alpha = 0.0
        self._apply_schedule(0)

    @property
    def device(self) -> th.device:
        return next(self.discriminator.parameters()).device

    # --- rollout side -------------------------------------------------------------
    def observe(self, obs: NpObs, actions: np.ndarray) -> None:
        """Record the policy's (s_t, a_t) of one vector-env step in B_G."""
        self.generated_buffer.add(obs, actions)

    # --- reward -------------------------------------------------------------------
    @property
    def reward_rms(self) -> float:
        """The running root mean square of D's reward that ``reward_scale="rms"`` divides by (1.0 before any
        batch was relabelled)."""
        if self._reward_sq_weight == 0.0:
            return 1.0
        return max(float(np.sqrt(self._reward_sq_sum / self._reward_sq_weight)), 1e-8)

    @th.no_grad()
    def relabel(self, obs: TensorObs, actions: th.Tensor, env_rewards: Optional[th.Tensor] = None) -> th.Tensor:
        """:meth:`reward` for a replay batch the critic learns from: its D rewards first update the running scale
        (``reward_scale="rms"``)."""
        return self.reward(obs, actions, env_rewards, update_scale=True)

    @th.no_grad()
    def reward(self, obs: TensorObs, actions: th.Tensor, env_rewards: Optional[th.Tensor] = None,
               update_scale: bool = False) -> th.Tensor:
        """``-log D(s, a) (+ env_reward_coef * r_env)``, shape ``(B, 1)``, with the current D (and the current
        scale, see ``reward_scale``).

        :param update_scale: let this batch's D rewards update the running scale first (see :meth:`relabel`)
        """
        was_training = self.discriminator.training
        if was_training:  # D rests in eval mode between its updates: no walk over its modules per batch
            self.discriminator.eval()
        rewards = self.discriminator.reward(obs, actions, self.reward_form)
        if was_training:
            self.discriminator.train()
        if self.reward_scale == "rms":
            mean_sq = float(rewards.pow(2).mean()) if update_scale else float("nan")
            if np.isfinite(mean_sq):  # a non-finite batch leaves the scale as it was (and is refused below)
                self._reward_sq_sum = (1 - RMS_MOMENTUM) * self._reward_sq_sum + RMS_MOMENTUM * mean_sq
                self._reward_sq_weight = (1 - RMS_MOMENTUM) * self._reward_sq_weight + RMS_MOMENTUM
            rewards = rewards / self.reward_rms
        if self.env_reward_coef and env_rewards is not None:
            rewards = rewards + self.env_reward_coef * env_rewards.reshape(rewards.shape)
        if not th.isfinite(rewards).all():
            bad = first_nonfinite_parameter(self.discriminator)
            raise NonFiniteError(
                f"relabelled reward: {int((~th.isfinite(rewards)).sum())} of {len(rewards)} rewards of a replay batch "
                f"are not finite" + (f"; first non-finite discriminator parameter: {bad}" if bad else
                                     "; D's parameters are finite, so the batch's observations or actions are not")
            )
        return rewards

    # --- discriminator updates -------------------------------------------------------
    def _apply_schedule(self, num_timesteps: int) -> None:
        if self.schedule is None:
            return
        count = self.disc_updates_done if self.schedule.unit == "disc_updates" else num_timesteps
        self.alpha = self.schedule.alpha(count)
        self.discriminator.set_alpha(self.alpha)

    def train(self, num_timesteps: int = 0, logger: Optional[Logger] = None) -> dict[str, float]:
        """Run ``n_updates`` updates on B_E vs B_G, then empty B_G.

        :param num_timesteps: env steps so far (for an env-step schedule)
        :param logger: SB3 logger for ``disc/*``
        :return: the logged means
        """
        if len(self.expert_buffer) == 0:
            raise RuntimeError(
                "the expert buffer is empty: pass expert_demos= (a DemoDataset or a .h5 path) to GAILSAC, "
                "or call set_expert_demos()"
            )
        if len(self.generated_buffer) == 0:
            raise RuntimeError("the generated buffer is empty: observe() rollouts before train()")
        self.discriminator.train()
        losses, acc_e, acc_g, rew_g, penalties = [], [], [], [], []
        # Accuracy on the demonstrations and on the pushed successes, apart: does D still know the demos?
        correct_by_source = {"demo": [0, 0], "self": [0, 0]}
        for _ in range(self.n_updates):
            self._apply_schedule(num_timesteps)
            expert = self.expert_buffer.sample(self.batch_size)
            generated = self.generated_buffer.sample(self.batch_size)
            if self.discriminator.warm_attention and self.alpha < 1.0:
                logits_e, attention_e = self.discriminator.forward_with_attention_logits(expert.observations, expert.actions)
                logits_g, attention_g = self.discriminator.forward_with_attention_logits(
                    generated.observations, generated.actions)
                loss = Discriminator.loss(logits_e, logits_g) + Discriminator.loss(attention_e, attention_g)
            else:
                logits_e = self.discriminator(expert.observations, expert.actions)
                logits_g = self.discriminator(generated.observations, generated.actions)
                loss = Discriminator.loss(logits_e, logits_g)
            if self.grad_penalty:
                penalty = self._r1_penalty(expert.observations, expert.actions)
                loss = loss + 0.5 * self.grad_penalty * penalty
                penalties.append(float(penalty.detach()))
            if not th.isfinite(loss):
                if self.nan_policy == "skip":
                    self.nonfinite_batches += 1
                    continue
                bad = first_nonfinite_parameter(self.discriminator)
                raise NonFiniteError(
                    f"discriminator loss is {loss.item()} at update {self.disc_updates_done}: expert logits finite "
                    f"{bool(th.isfinite(logits_e).all())}, generated logits finite {bool(th.isfinite(logits_g).all())}"
                    + (f"; first non-finite discriminator parameter: {bad}" if bad else "")
                )
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            self.disc_updates_done += 1
            with th.no_grad():
                losses.append(loss.item())
                acc_e.append((logits_e < 0).float().mean().item())
                acc_g.append((logits_g > 0).float().mean().item())
                rew_g.append(th.nn.functional.softplus(-logits_g).mean().item())
                if expert.sources is not None:
                    correct = (logits_e.reshape(-1) < 0).cpu().numpy()
                    is_self = expert.sources == SELF_SOURCE
                    for name, sel in (("demo", ~is_self), ("self", is_self)):
                        correct_by_source[name][0] += int(correct[sel].sum())
                        correct_by_source[name][1] += int(sel.sum())
        self._apply_schedule(num_timesteps)
        self.discriminator.eval()  # as the relabelling uses it
        self.generated_buffer.clear()
        stats = {
            "disc/loss": float(np.mean(losses)) if losses else float("nan"),
            "disc/acc_expert": float(np.mean(acc_e)) if acc_e else float("nan"),
            "disc/acc_generated": float(np.mean(acc_g)) if acc_g else float("nan"),
            "disc/expert_reward": float(np.mean(rew_g)) if rew_g else float("nan"),
            "disc/alpha": self.alpha,
        }
        if penalties:
            stats["disc/grad_penalty"] = float(np.mean(penalties))
        if self.reward_scale != "none":
            stats["disc/reward_rms"] = self.reward_rms
        for name, (right, seen) in correct_by_source.items():
            if seen:
                stats[f"disc/acc_expert_{name}"] = right / seen
        if logger is not None:
            for key, value in stats.items():
                logger.record(key, value)
            logger.record("disc/updates", self.disc_updates_done, exclude="tensorboard")
        return stats

    def _r1_penalty(self, observations: TensorObs, actions: th.Tensor) -> th.Tensor:
        """``E[|grad D|^2]`` on a batch: the squared norm of the gradient of D's logit with respect to its
        floating-point inputs (integer and boolean parts, such as point masks, have none), summed per sample."""
        items = observations.items() if isinstance(observations, dict) else [("", observations)]
        leaves = {k: (v.detach().float().requires_grad_() if v.is_floating_point() else v) for k, v in items}
        obs = leaves if isinstance(observations, dict) else leaves[""]
        acts = actions.detach().float().requires_grad_()
        inputs = [v for v in leaves.values() if v.requires_grad] + [acts]
        with twice_differentiable():  # the point clouds' fast PointNet backward cannot be differentiated again
            logits = self.discriminator(obs, acts)
        grads = th.autograd.grad(logits.sum(), inputs, create_graph=True, allow_unused=True)
        per_sample = sum(g.pow(2).reshape(len(g), -1).sum(dim=1) for g in grads if g is not None)
        return per_sample.mean()  # type: ignore[union-attr]

    # --- checkpoints ----------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Network, optimizer and schedule position (the buffers are saved separately)."""
        return {
            "discriminator": self.discriminator.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "disc_updates_done": self.disc_updates_done,
            "alpha": self.alpha,
            "reward_sq": (self._reward_sq_sum, self._reward_sq_weight),
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        self.discriminator.load_state_dict(state["discriminator"], strict=strict)
        self.optimizer.load_state_dict(state["optimizer"])
        self.disc_updates_done = int(state["disc_updates_done"])
        self.alpha = float(state["alpha"])
        self.discriminator.set_alpha(self.alpha)
        # a model saved before the running scale existed has none: it starts afresh
        self._reward_sq_sum, self._reward_sq_weight = (float(v) for v in state.get("reward_sq", (0.0, 0.0)))

    def to(self, device: Union[str, th.device]) -> DiscriminatorTrainer:
        self.discriminator.to(device)
        return self
