"""GAILSAC: generative adversarial (self-)imitation learning on top of SB3's SAC.

Each iteration (one ``train`` call of SB3's off-policy loop):

1. rollouts fill SAC's replay buffer and the generated buffer B_G;
2. ``gradient_steps`` SAC updates on replay batches whose reward is recomputed with
   the current discriminator, ``-log D(s, a) + env_reward_coef * r_env``
   (:class:`~sb3_gasil.buffers.GAILReplayBuffer`);
3. ``n_disc_updates`` discriminator updates, expert vs generated, after which B_G is emptied
   (:class:`~sb3_gasil.adversarial.DiscriminatorTrainer`).

The hooks that do it live in :class:`~sb3_gasil.gail.AdversarialImitationMixin`;
the method switches are listed in :data:`~sb3_gasil.gail.METHODS`.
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

from sb3_gasil.arguments import check_arguments
from sb3_gasil.gail import GAIL_ARGS, METHODS, AdversarialImitationMixin, DemoSource, DiscTrainFreq
from sb3_gasil.policies import PointCloudPolicy

__all__ = ["GAILSAC", "METHODS"]


class GAILSAC(AdversarialImitationMixin, SAC):
    """GAIL with SAC as the generator, with the paper's progressive discriminator,
    self-imitation and instance-balanced expert buffer as switches.

    Arguments shared with :class:`stable_baselines3.SAC` mean the same; their
    defaults are the paper's (public code where the paper is silent). With 8
    parallel envs, ``train_freq=1`` and ``gradient_steps=4`` give the paper's
    4 SAC updates per 8 env steps. SAC's ``n_steps`` is not taken: an n-step return
    sums stored env rewards, while GAIL's reward is D's at each (s, a) when sampled.

    :param expert_demos: demonstrations: a :class:`~sb3_gasil.demos.DemoDataset` or the path
        of a ManiSkill-format ``.h5`` (``.json`` beside it). Never saved in the model zip;
        pass it again to :meth:`load` (``GAILSAC.load(path, env, expert_demos=...)``).
    :param n_disc_updates: discriminator updates per discriminator phase (paper: 5)
    :param disc_train_freq: how often a discriminator phase runs, spelled as SB3's ``train_freq``:
        an int ``n`` or ``(n, "step")`` is every ``n`` iterations (``train`` calls); ``(n, "episode")``
        is the first iteration after at least ``n`` episodes have finished over all envs (the authors'
        code: ``(8, "episode")``). B_G holds every transition since the last phase and is emptied by it
    :param disc_batch_size: samples per side per discriminator update (paper: 1024)
    :param disc_learning_rate: discriminator learning rate (paper: 5e-4)
    :param disc_weight_decay: Adam weight decay of the discriminator
    :param disc_kwargs: keyword arguments of :class:`~sb3_gasil.discriminator.Discriminator`
    :param disc_reward_form: ``"neg_log_d"`` (the paper's ``-log D``), ``"logit"`` (``-logit``, AIRL)
        or ``"log_one_minus_d"``; see :mod:`sb3_gasil.discriminator`
    :param env_reward_coef: weight of the env reward in the SAC reward (paper's dense variant: 0.5)
    :param prefill_replay_with_demos: put the demonstrations in the replay buffer before training
    :param generated_buffer_size: most transitions B_G holds between two discriminator phases
    :param progressive_discriminator: grow D from max-pool to attention pooling (Method II)
    :param progressive_schedule: :class:`~sb3_gasil.schedules.ProgressiveSchedule` keyword arguments
    :param self_imitation: successful episodes join the expert buffer (Method III)
    :param instance_balanced: one expert slot per training instance (CLIB, Method IV)
    :param expert_buffer_size: capacity of the single FIFO expert buffer (paper: 6e5), or ``"auto"``:
        1.5x the demonstrations' transitions (see :func:`~sb3_gasil.gail.auto_buffer_sizes`)
    :param slot_capacity: capacity of each CLIB slot (paper: 6e3), or ``"auto"``: 3x an instance's
        mean demo transitions, so that B_E starts and stays mostly demonstrations, as in the authors' code
    :param expert_instance_ids: CLIB slots; by default the instances of the demonstrations
    :param compact_storage: keep point clouds compact in every buffer (int16 xyz, bit masks;
        see :mod:`sb3_gasil.storage`)
    :param grow_generator: grow the policy's and critics' heads on the discriminator's schedule
        too (the paper's Table II ablation; needs ``"PointCloudPolicy"``)
    :param self_imitation_actions: the actions pushed with a successful episode's states:
        ``"sampled"`` (those the rollout took; the paper's) or ``"mean"`` (the policy's mean action
        at each state, computed when the episode is pushed)
    :param self_imitation_start: env steps before which successes are counted but not pushed
    :param nan_policy: ``"raise"`` or ``"skip"`` on a non-finite relabelled reward or D loss (see :mod:`sb3_gasil.guards`)
    :param amp: ``"bf16"`` runs the SAC and discriminator updates' forward and backward passes under
        ``torch.autocast`` in bfloat16 (parameters, optimiser state and rollouts stay float32); ``None``: float32
    :param compile: ``torch.compile`` the actor's extractor and latent MLP, the critics and the discriminator's
        parts, in place (parameters and ``state_dict`` keys unchanged, so saving and loading are too; a loaded
        model compiles again); the first updates pay for compiling (see :mod:`sb3_gasil.compiled`)
    :param bc_coef: weight of a behaviour-cloning term added to the actor's loss (GAIL augmented with BC;
        see :mod:`sb3_gasil.bc_term`); 0 turns it off (the paper's method)
    :param bc_coef_final: the term's weight at the end of training, reached linearly from ``bc_coef``;
        ``None`` keeps ``bc_coef`` throughout
    :param bc_loss: ``"mse"`` (deterministic action against the expert's) or ``"log_likelihood"``
        (the expert action's negative log-likelihood under the policy)
    :param bc_weighting: ``"fixed"``, or ``"q_scaled"``: the weight times the batch's mean ``|Q(s, pi(s))|``
        (TD3+BC's normalisation)
    :param bc_source: where the term's expert pairs come from: ``"demos"`` (the demonstrations alone, the same
        in every method) or ``"expert_buffer"`` (B_E, with the pushed successes of self-imitation)
    :param bc_batch_size: expert pairs per actor update (default: ``batch_size``)
    :param bc_encoder_coef: with ``policy_kwargs={"shared_critic_encoder": True}``, the term's weight in the
        shared encoder's loss, added to the critic's (0: the critic alone trains the encoder and the term fits
        the actor's head only; see :mod:`sb3_gasil.bc_term`); needs ``bc_coef > 0`` and the shared encoder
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
        n_disc_updates: int = 5,
        disc_train_freq: DiscTrainFreq = 1,
        disc_batch_size: int = 1024,
        disc_learning_rate: float = 5e-4,
        disc_weight_decay: float = 0.0,
        disc_kwargs: Optional[dict[str, Any]] = None,
        disc_reward_form: str = "neg_log_d",
        env_reward_coef: float = 0.0,
        prefill_replay_with_demos: bool = False,
        generated_buffer_size: int = 100_000,
        progressive_discriminator: bool = False,
        progressive_schedule: Optional[dict[str, Any]] = None,
        self_imitation: bool = False,
        instance_balanced: bool = False,
        expert_buffer_size: Union[int, str] = 600_000,
        slot_capacity: Union[int, str] = 6_000,
        expert_instance_ids: Optional[list[int]] = None,
        compact_storage: bool = True,
        grow_generator: bool = False,
        self_imitation_actions: str = "sampled",
        self_imitation_start: int = 0,
        nan_policy: str = "raise",
        amp: Optional[str] = None,
        compile: bool = False,
        bc_coef: float = 0.0,
        bc_coef_final: Optional[float] = None,
        bc_loss: str = "mse",
        bc_weighting: str = "fixed",
        bc_source: str = "demos",
        bc_batch_size: Optional[int] = None,
        bc_encoder_coef: float = 0.0,
        _init_setup_model: bool = True,
    ) -> None:
        passed = locals()  # the arguments (no other local exists yet)
        check_arguments(GAILSAC, {k: v for k, v in passed.items() if k != "self"})
        self._init_adversarial(**{name: passed[name] for name in GAIL_ARGS})
        SAC.__init__(self, policy, env, **{name: passed[name] for name in _SAC_ARGS}, _init_setup_model=False)  # type: ignore[arg-type]
        if _init_setup_model:
            self._setup_model()


#: the arguments GAILSAC hands to SAC: all but the GAIL ones
_SAC_ARGS = [name for name in inspect.signature(GAILSAC).parameters
             if name not in {"policy", "env", "_init_setup_model", *GAIL_ARGS}]
