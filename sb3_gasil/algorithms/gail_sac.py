"""GAILSAC: generative adversarial (self-)imitation learning on top of SB3's SAC.

Each iteration (one ``train`` call of SB3's off-policy loop):

1. rollouts fill SAC's replay buffer and the generated buffer B_G;
2. ``gradient_steps`` SAC updates on replay batches whose reward is recomputed with
   the current discriminator, ``-log D(s, a) + env_reward_coef * r_env``
   (:class:`~sb3_gasil.buffers.replay.GAILReplayBuffer`);
3. ``n_disc_updates`` discriminator updates, expert vs generated, after which B_G is emptied
   (:class:`~sb3_gasil.adversarial.trainer.DiscriminatorTrainer`).

The hooks that do it live in :class:`~sb3_gasil.adversarial.gail.AdversarialImitationMixin`;
the method switches are listed in :data:`~sb3_gasil.adversarial.gail.METHODS`.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar, Optional, Union

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_gasil.adversarial.bc_term import fold_flat_bc_args
from sb3_gasil.adversarial.gail import (
    ADVERSARIAL_PARAMS_DOC,
    GAIL_ARGS,
    METHODS,
    AdversarialImitationMixin,
    DemoSource,
    adversarial_signature,
)
from sb3_gasil.common.arguments import check_arguments
from sb3_gasil.policies.sac import PointCloudPolicy

__all__ = ["GAILSAC", "METHODS"]


class GAILSAC(AdversarialImitationMixin, SAC):
    """GAIL with SAC as the generator, with the paper's progressive discriminator,
    self-imitation and instance-balanced expert buffer as switches.

    Arguments shared with :class:`stable_baselines3.SAC` mean the same; their
    defaults are the paper's (public code where the paper is silent). With 8
    parallel envs, ``train_freq=1`` and ``gradient_steps=4`` give the paper's
    4 SAC updates per 8 env steps. SAC's ``n_steps`` is not taken: an n-step return
    sums stored env rewards, while GAIL's reward is D's at each (s, a) when sampled.

    :param expert_demos: demonstrations: a :class:`~sb3_gasil.data.demos.DemoDataset` or the path
        of a ManiSkill-format ``.h5`` (``.json`` beside it). Never saved in the model zip;
        pass it again to :meth:`load` (``GAILSAC.load(path, env, expert_demos=...)``).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **SAC.policy_aliases,
        "PointCloudPolicy": PointCloudPolicy,
    }

    def __init__(
        self,
        policy: Union[str, type[BasePolicy]],
        env: Union[GymEnv, str],
        expert_demos: DemoSource = None,
        learning_rate: Union[float, Schedule] = 3e-4,
        buffer_size: int = 600_000,
        learning_starts: int = 4000,
        batch_size: int = 1024,
        tau: float = 0.005,
        gamma: float = 0.95,
        train_freq: Union[int, tuple[int, str]] = 1,
        gradient_steps: int = 4,
        action_noise: Optional[ActionNoise] = None,
        replay_buffer_class: Optional[type[ReplayBuffer]] = None,
        replay_buffer_kwargs: Optional[dict[str, Any]] = None,
        optimize_memory_usage: bool = False,
        ent_coef: Union[str, float] = "auto_1.0",
        target_update_interval: int = 1,
        target_entropy: Union[str, float] = "auto",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: Optional[str] = None,
        policy_kwargs: Optional[dict[str, Any]] = None,
        verbose: int = 0,
        seed: Optional[int] = None,
        device: Union[th.device, str] = "auto",
        _init_setup_model: bool = True,
        **adversarial_kwargs: Any,
    ) -> None:
        passed = {k: v for k, v in locals().items() if k not in ("self", "adversarial_kwargs")}
        adversarial_kwargs = fold_flat_bc_args(adversarial_kwargs)
        check_arguments(GAILSAC, {**passed, **adversarial_kwargs})
        self._init_adversarial(expert_demos=expert_demos, **adversarial_kwargs)
        SAC.__init__(self, policy, env, **{name: passed[name] for name in _SAC_ARGS}, _init_setup_model=False)  # type: ignore[arg-type]
        if _init_setup_model:
            self._setup_model()


GAILSAC.__init__.__signature__ = adversarial_signature(GAILSAC.__init__)  # type: ignore[attr-defined]
GAILSAC.__doc__ = (GAILSAC.__doc__ or "").rstrip() + ADVERSARIAL_PARAMS_DOC

#: the arguments GAILSAC hands to SAC: all but the GAIL ones
_SAC_ARGS = [name for name in inspect.signature(GAILSAC).parameters
             if name not in {"policy", "env", "_init_setup_model", *GAIL_ARGS}]
