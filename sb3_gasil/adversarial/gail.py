"""The adversarial-imitation hooks, shared by every off-policy algorithm the project wraps.

:class:`AdversarialImitationMixin` holds everything GAIL adds to an SB3
off-policy algorithm, through the algorithm's own hooks (``_setup_model``,
``train``, ``_store_transition``, ``_init_callback``, ``dump_logs``, the save
parameters): rollouts feed the generated buffer, replay samples get rewards from
the current discriminator, and each iteration ends with discriminator updates.
:class:`~sb3_gasil.algorithms.gail_sac.GAILSAC` puts it on SAC, :class:`~sb3_gasil.algorithms.gail_tqc.GAILTQC`
on sb3-contrib's TQC.

Method switches (the paper's Table III):

=====================  ============================  ================  ===================
method                 progressive_discriminator     self_imitation    instance_balanced
=====================  ============================  ================  ===================
I   GAIL + SAC         False                         False             False
II  + progressive D    True                          False             False
III + self-imitation   False                         True              False
IV  + SI + CLIB        False                         True              True
V   all                True                          True              True
=====================  ============================  ================  ===================
"""

from __future__ import annotations

import inspect
import pathlib
from typing import TYPE_CHECKING, Any, Callable, Optional, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_gasil.adversarial.bc_term import (
    BCTermArg,
    BCTermSettings,
    BehaviourCloningTerm,
    adopt_flat_bc_attributes,
    attach_bc_term,
    pretrain_once,
)
from sb3_gasil.adversarial.discriminator import Discriminator
from sb3_gasil.adversarial.schedules import ProgressiveSchedule
from sb3_gasil.adversarial.self_imitation import SelfImitationCallback
from sb3_gasil.adversarial.trainer import REWARD_SCALES, DiscriminatorTrainer
from sb3_gasil.buffers.expert import AnyExpertBuffer, ExpertBuffer, GeneratedBuffer, InstanceBalancedExpertBuffer
from sb3_gasil.buffers.replay import (
    GAILCompactDictReplayBuffer,
    GAILDictReplayBuffer,
    GAILReplayBuffer,
    is_relabelling_buffer,
)
from sb3_gasil.common.atomic import AtomicSaveMixin
from sb3_gasil.common.compiled import check_can_compile, compile_in_place, discriminator_modules, policy_modules
from sb3_gasil.common.guards import (
    NonFiniteError,
    check_buffer_memory,
    check_env_arrays,
    check_nan_policy,
    first_nonfinite_parameter,
    replay_nbytes,
    warn_edge_actions,
)
from sb3_gasil.common.obs import index_obs, stack_obs
from sb3_gasil.common.spaces import is_pointcloud_space
from sb3_gasil.data.demos import (
    DemoDataset,
    clip_demo_actions,
    demos_for,
    scale_demo_actions,
    trajectories_to_transitions,
)
from sb3_gasil.policies.torch_layers import ProgressiveHead

DemoSource = Union[DemoDataset, str, pathlib.Path, None]
DiscTrainFreq = Union[int, tuple[int, str]]
DISC_FREQ_UNITS = ("step", "episode")
SELF_IMITATION_ACTIONS = ("sampled", "mean")
AMP_MODES = (None, "bf16")
AUTO = "auto"
# "auto" buffer sizes, in about the proportions of the authors' public code (about 10k demo frames
# per instance against 30k-frame slots; a single FIFO of 600-700k for about 235 x 42 demos).
AUTO_SLOT_FACTOR = 3.0
AUTO_FIFO_FACTOR = 1.5
PAPER_SLOT_CAPACITY = 6_000
PAPER_EXPERT_BUFFER_SIZE = 600_000


def parse_disc_train_freq(freq: DiscTrainFreq) -> tuple[int, str]:
    """``disc_train_freq`` as ``(n, unit)``, spelled as SB3 spells ``train_freq``.

    An int ``n`` or ``(n, "step")``: a discriminator phase every ``n`` iterations (``train`` calls).
    ``(n, "episode")``: a phase at the first iteration after at least ``n`` episodes have
    finished, counted over all envs (the authors' cadence is ``(8, "episode")``).
    """
    if isinstance(freq, (tuple, list)):
        if len(freq) != 2:
            raise ValueError(f"disc_train_freq: expected an int or (n, unit), got {freq!r}")
        n, unit = freq
    else:
        n, unit = freq, "step"
    if unit not in DISC_FREQ_UNITS:
        raise ValueError(f"disc_train_freq: expected a unit in {DISC_FREQ_UNITS}, got {unit!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"disc_train_freq: expected n >= 1 (an int), got {n!r}")
    return int(n), str(unit)


def auto_buffer_sizes(demos: Optional[DemoDataset]) -> tuple[int, int]:
    """``(slot_capacity, expert_buffer_size)`` sized from the demonstrations.

    A slot holds ``AUTO_SLOT_FACTOR`` times the mean demo transitions of an instance (and never
    less than the largest instance's demos, so none is dropped at the start); the single FIFO
    ``AUTO_FIFO_FACTOR`` times all demo transitions. B_E then stays mostly demonstrations until
    the policy has pushed about as many successful transitions as there are demo transitions.
    Without demonstrations, the paper's sizes.
    """
    if demos is None or len(demos) == 0:
        # A model loaded without demos (to evaluate, or before set_expert_demos) gets the paper's sizes;
        # set_expert_demos() sizes the buffer again once demonstrations arrive.
        return PAPER_SLOT_CAPACITY, PAPER_EXPERT_BUFFER_SIZE
    per_instance = [sum(len(t) for t in trajs) for trajs in demos.by_instance().values()]
    slot = max(int(np.ceil(AUTO_SLOT_FACTOR * np.mean(per_instance))), max(per_instance))
    fifo = int(np.ceil(AUTO_FIFO_FACTOR * demos.n_transitions))
    return slot, fifo

if TYPE_CHECKING:  # the mixin is only ever combined with an off-policy algorithm
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm as _AlgorithmBase
else:
    _AlgorithmBase = object

METHODS: dict[str, dict[str, Any]] = {
    "I": dict(progressive_discriminator=False, self_imitation=False, instance_balanced=False),
    "II": dict(progressive_discriminator=True, self_imitation=False, instance_balanced=False),
    "III": dict(progressive_discriminator=False, self_imitation=True, instance_balanced=False),
    "IV": dict(progressive_discriminator=False, self_imitation=True, instance_balanced=True),
    "V": dict(progressive_discriminator=True, self_imitation=True, instance_balanced=True),
}


class AdversarialImitationMixin(AtomicSaveMixin, _AlgorithmBase):
    """GAIL (with progressive D, self-imitation and CLIB) for an SB3 off-policy algorithm.

    Put it before the algorithm in the bases and call :meth:`_init_adversarial`
    with the GAIL arguments before the algorithm's own ``__init__``
    (with ``_init_setup_model=False``), then ``_setup_model()``. The arguments
    are documented on :class:`~sb3_gasil.algorithms.gail_sac.GAILSAC`.
    """

    adversary: DiscriminatorTrainer

    def _init_adversarial(
        self,
        expert_demos: DemoSource = None,
        n_disc_updates: int = 5,
        disc_train_freq: DiscTrainFreq = 1,
        disc_batch_size: int = 1024,
        disc_learning_rate: float = 5e-4,
        disc_weight_decay: float = 0.0,
        disc_grad_penalty: float = 0.0,
        disc_kwargs: Optional[dict[str, Any]] = None,
        disc_reward_form: str = "neg_log_d",
        disc_reward_scale: str = "none",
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
        bc_term: BCTermArg = None,
        demo_action_limit: Optional[float] = None,
    ) -> None:
        self.expert_demos = expert_demos
        self.bc_term = BCTermSettings.of(bc_term)
        self.actor_pretrained = False  # bc_term.pretrain_updates has run (kept in the zip: it runs once)
        self.nan_policy = check_nan_policy(nan_policy)
        if amp not in AMP_MODES:
            raise ValueError(f"amp: expected one of {AMP_MODES}, got {amp!r}")
        self.amp = amp
        if not isinstance(compile, bool):
            raise TypeError(f"compile: expected True or False, got {compile!r}")
        self.compile = compile
        if demo_action_limit is not None and (isinstance(demo_action_limit, bool)
                                              or not isinstance(demo_action_limit, (int, float))
                                              or not 0.0 < demo_action_limit <= 1.0):
            raise ValueError(f"demo_action_limit: expected None or a number in (0, 1], got {demo_action_limit!r}")
        self.demo_action_limit = None if demo_action_limit is None else float(demo_action_limit)
        parse_disc_train_freq(disc_train_freq)
        for name, size in (("expert_buffer_size", expert_buffer_size), ("slot_capacity", slot_capacity)):
            if size != AUTO and (isinstance(size, str) or int(size) < 1):
                raise ValueError(f"{name}: expected a positive int or {AUTO!r}, got {size!r}")
        if self_imitation_actions not in SELF_IMITATION_ACTIONS:
            raise ValueError(f"self_imitation_actions: expected one of {SELF_IMITATION_ACTIONS}, got {self_imitation_actions!r}")
        if self_imitation_start < 0:
            raise ValueError(f"self_imitation_start: expected >= 0 env steps, got {self_imitation_start}")
        self.n_disc_updates = n_disc_updates
        self.disc_train_freq = disc_train_freq
        self._iterations_since_disc_phase = 0
        self._episodes_since_disc_phase = 0
        self.disc_batch_size = disc_batch_size
        self.disc_learning_rate = disc_learning_rate
        self.disc_weight_decay = disc_weight_decay
        self.disc_grad_penalty = disc_grad_penalty
        self.disc_kwargs = dict(disc_kwargs or {})
        self.env_reward_coef = env_reward_coef
        self.disc_reward_form = disc_reward_form
        if disc_reward_scale not in REWARD_SCALES:
            raise ValueError(f"disc_reward_scale: expected one of {REWARD_SCALES}, got {disc_reward_scale!r}")
        self.disc_reward_scale = disc_reward_scale
        self.prefill_replay_with_demos = prefill_replay_with_demos
        self.generated_buffer_size = generated_buffer_size
        self.progressive_discriminator = progressive_discriminator
        self.progressive_schedule = dict(progressive_schedule or {})
        self.self_imitation = self_imitation
        self.instance_balanced = instance_balanced
        self.expert_buffer_size = expert_buffer_size
        self.slot_capacity = slot_capacity
        self.expert_instance_ids = expert_instance_ids
        self.compact_storage = compact_storage
        self.grow_generator = grow_generator
        self.self_imitation_actions = self_imitation_actions
        self.self_imitation_start = self_imitation_start
        if grow_generator and not progressive_discriminator:
            raise ValueError("grow_generator=True grows policy and critics with the discriminator's schedule: "
                             "it needs progressive_discriminator=True")

    # --- model set-up ------------------------------------------------------------------
    def _setup_model(self) -> None:
        self._disc_phase_every = parse_disc_train_freq(self.disc_train_freq)
        if self.grow_generator:
            # The paper's Table II ablation: policy and critics grow from max-pooling too.
            extractor_kwargs = dict(self.policy_kwargs.get("features_extractor_kwargs") or {})  # type: ignore[attr-defined]
            extractor_kwargs["head"] = "progressive"
            self.policy_kwargs = {**self.policy_kwargs, "features_extractor_kwargs": extractor_kwargs}  # type: ignore[attr-defined]
        if self.replay_buffer_class is None:
            if self.compact_storage and is_pointcloud_space(self.observation_space):
                self.replay_buffer_class = GAILCompactDictReplayBuffer
            elif isinstance(self.observation_space, spaces.Dict):
                self.replay_buffer_class = GAILDictReplayBuffer
            else:
                self.replay_buffer_class = GAILReplayBuffer
        elif not is_relabelling_buffer(self.replay_buffer_class):
            raise TypeError(
                f"replay_buffer_class: expected a GAILReplayBuffer/GAILDictReplayBuffer (or a subclass), "
                f"got {self.replay_buffer_class.__name__}; its rewards would not come from the discriminator"
            )
        super()._setup_model()
        if self.expert_demos is not None:  # a dataset or a .h5 path, loaded and checked as every algorithm does
            self.expert_demos = demos_for(self.expert_demos, self.observation_space, self.action_space)  # type: ignore[arg-type]
            self._warn_edge_actions()
        if self.compile:
            check_can_compile(self.device)
            compile_in_place(policy_modules(self.policy))
        self._setup_adversary()
        self._setup_bc_term()
        self._check_memory()
        if self.prefill_replay_with_demos and self.expert_demos is not None and self.replay_buffer.size() == 0:  # type: ignore[union-attr]
            self._prefill_replay(self.expert_demos)

    def _warn_edge_actions(self) -> None:
        scaled = self._scaled_demos()
        if scaled is not None and len(scaled):
            warn_edge_actions(np.concatenate([t.actions for t in scaled.trajectories]), scaled.source,
                              dims=self.disc_kwargs.get("action_dims"))

    def _check_memory(self) -> None:
        """The buffers are allocated lazily: refuse them before a page is touched if they cannot fit."""
        check_buffer_memory({
            "replay buffer": replay_nbytes(self.replay_buffer),
            "expert buffer": sum(s.nbytes for s in self.adversary.expert_buffer.storages),
            "generated buffer": self.adversary.generated_buffer.storage.nbytes,
        })

    def _buffer_seed(self, offset: int) -> Optional[int]:
        return None if self.seed is None else int(self.seed) + offset

    def _setup_adversary(self) -> None:
        disc_kwargs = dict(self.disc_kwargs)
        disc_kwargs.setdefault("progressive", self.progressive_discriminator)
        discriminator = Discriminator(self.observation_space, self.action_space, **disc_kwargs).to(self.device)  # type: ignore[arg-type]
        if self.compile:
            compile_in_place(discriminator_modules(discriminator))
        demos = self._scaled_demos()
        slot_capacity, fifo_size = self.slot_capacity, self.expert_buffer_size
        if AUTO in (slot_capacity, fifo_size):
            auto_slot, auto_fifo = auto_buffer_sizes(demos)
            slot_capacity = auto_slot if slot_capacity == AUTO else slot_capacity
            fifo_size = auto_fifo if fifo_size == AUTO else fifo_size
        expert_buffer: AnyExpertBuffer
        if self.instance_balanced:
            # The slots' ids: given, else the demos', else those a saved model had (a model loaded
            # without demos can predict and be evaluated; only learn() asks for the demos).
            ids = self.expert_instance_ids
            if ids is None and demos is not None:
                ids = demos.instance_ids
            if ids is None:
                ids = getattr(self, "_slot_instance_ids", None)
            if ids is None:
                raise ValueError("instance_balanced=True needs expert_demos (or expert_instance_ids) to know its slots")
            self._slot_instance_ids = sorted(int(i) for i in ids)
            expert_buffer = InstanceBalancedExpertBuffer(self.observation_space, self.action_space, ids, int(slot_capacity),  # type: ignore[arg-type]
                                                         demos, self.device, seed=self._buffer_seed(1))
        else:
            expert_buffer = ExpertBuffer(self.observation_space, self.action_space, int(fifo_size), demos, self.device,  # type: ignore[arg-type]
                                         seed=self._buffer_seed(1))
        generated = GeneratedBuffer(self.observation_space, self.action_space, self.generated_buffer_size, self.device,  # type: ignore[arg-type]
                                    seed=self._buffer_seed(2))
        schedule = ProgressiveSchedule(**self.progressive_schedule) if self.progressive_discriminator else None
        self.adversary = DiscriminatorTrainer(
            discriminator,
            expert_buffer,
            generated,
            learning_rate=self.disc_learning_rate,
            weight_decay=self.disc_weight_decay,
            grad_penalty=getattr(self, "disc_grad_penalty", 0.0),  # a model saved before the setting had none
            batch_size=self.disc_batch_size,
            n_updates=self.n_disc_updates,
            env_reward_coef=self.env_reward_coef,
            schedule=schedule,
            reward_form=self.disc_reward_form,
            nan_policy=self.nan_policy,
            reward_scale=getattr(self, "disc_reward_scale", "none"),  # a model saved before the setting had none
        )
        self._attach_reward()
        self.self_imitation_callback: Optional[SelfImitationCallback] = (
            SelfImitationCallback(
                buffer_getter=lambda: self.adversary.expert_buffer,
                actions=self.self_imitation_actions,
                start_timesteps=self.self_imitation_start,
            )
            if self.self_imitation
            else None
        )

    def _setup_bc_term(self) -> None:
        """The behaviour-cloning term of the actor's loss (:mod:`sb3_gasil.adversarial.bc_term`), when there is one."""
        self.bc_term = adopt_flat_bc_attributes(self)  # a model saved before bc_term= has its bc_* attributes
        self.bc_hook: Optional[BehaviourCloningTerm] = attach_bc_term(self, self._bc_sampler)

    def _bc_sampler(self) -> Any:
        """Draws the BC term's expert pairs: from B_E, or from :attr:`bc_demo_store` (the demonstrations alone).

        Both draw with B_E's generator, so that a checkpoint of B_E also restores where the BC batches were.
        """
        if self.bc_term.source == "expert_buffer":
            self.bc_demo_store: Optional[ExpertBuffer] = None
            return lambda n: self.adversary.expert_buffer.sample(n)
        demos = self._scaled_demos()
        # A model loaded without demos keeps none (a checkpoint restores the store from its own file).
        self.bc_demo_store = None if demos is None or len(demos) == 0 else ExpertBuffer(
            self.observation_space, self.action_space, demos.n_transitions, demos, self.device)  # type: ignore[arg-type]

        def sample(n: int) -> Any:
            store = self.bc_demo_store
            if store is None or len(store) == 0:
                raise ValueError("bc_term.source='demos' needs the demonstrations: pass expert_demos= to load() "
                                 "or call set_expert_demos()")
            store.rng = self.adversary.expert_buffer.rng  # type: ignore[attr-defined]
            return store.sample(n)
        return sample

    def _attach_reward(self) -> None:
        self.replay_buffer.reward_fn = self.adversary.relabel  # type: ignore[union-attr]
        self.replay_buffer.nan_policy = self.nan_policy  # type: ignore[union-attr]

    def _scaled_demos(self) -> Optional[DemoDataset]:
        """The demonstrations with actions in the policy's [-1, 1] scale (clipped to ``demo_action_limit``), as the
        buffers, D and the BC term see them."""
        demos = self.expert_demos
        if demos is None or not isinstance(demos, DemoDataset):
            return None
        scaled = scale_demo_actions(demos, self.action_space)  # type: ignore[arg-type]
        limit = getattr(self, "demo_action_limit", None)  # a model saved before the setting existed has none
        return scaled if limit is None else clip_demo_actions(scaled, limit)

    def _prefill_replay(self, demos: DemoDataset) -> None:
        """Add every demo transition to SAC's replay buffer (as the authors' public code does).

        SB3's buffer takes one transition per env column per ``add``: the episodes are
        dealt to ``n_envs`` streams and added in order, as if the envs had run them.
        A stream that runs out early is padded with copies of random demo steps,
        marked as time-outs so that they bootstrap and keep their own next observation.
        """
        scaled = self._scaled_demos()
        assert scaled is not None
        n_envs = self.n_envs
        dealt = [scaled.trajectories[i::n_envs] for i in range(min(n_envs, len(scaled)))]
        streams = [trajectories_to_transitions(trajs) for trajs in dealt]
        lengths = [len(s["actions"]) for s in streams]
        last = []  # where each stream's episodes end
        for trajs, length in zip(dealt, lengths):
            ends = np.zeros(length, bool)
            ends[np.cumsum([len(t) for t in trajs]) - 1] = True
            last.append(ends)
        everything = trajectories_to_transitions(scaled.trajectories)
        rng = np.random.default_rng(self._buffer_seed(3))

        #: demo transitions put in the replay buffer (the padding's copies included)
        self.prefilled_demo_transitions = max(lengths) * n_envs
        for t in range(max(lengths)):
            obs, next_obs, act, done, infos = [], [], [], [], []
            for env_idx in range(n_envs):
                if env_idx < len(streams) and t < lengths[env_idx]:
                    transitions, i, end = streams[env_idx], t, bool(last[env_idx][t])
                    terminated = bool(transitions["dones"][i])
                    truncated = end and not terminated
                else:
                    transitions, i = everything, int(rng.integers(len(everything["actions"])))
                    terminated, truncated = False, True
                obs.append(index_obs(transitions["obs"], i))
                next_obs.append(index_obs(transitions["next_obs"], i))
                act.append(transitions["actions"][i])
                done.append(terminated or truncated)
                infos.append({"TimeLimit.truncated": truncated})
            self.replay_buffer.add(  # type: ignore[union-attr]
                stack_obs(obs), stack_obs(next_obs), np.stack(act), np.zeros(n_envs, np.float32), np.array(done), infos,  # type: ignore[arg-type]
            )

    def set_expert_demos(self, demos: DemoSource) -> None:
        """Replace the demonstrations (a dataset or a ``.h5`` path) and rebuild the expert buffer.

        The discriminator, its optimizer, the schedule and the self-imitation counters are kept;
        self-imitation data in the old buffer is dropped with it.
        """
        if demos is not None:
            demos = demos_for(demos, self.observation_space, self.action_space)  # type: ignore[arg-type]
        state = self.adversary.state_dict()
        counters = self.self_imitation_callback.state_dict() if self.self_imitation_callback is not None else None
        self.expert_demos = demos
        if demos is not None:
            self._warn_edge_actions()
        self._setup_adversary()
        self._setup_bc_term()
        self.adversary.load_state_dict(state)
        if counters is not None and self.self_imitation_callback is not None:
            self.self_imitation_callback.load_state_dict(counters)

    @property
    def expert_buffer(self) -> AnyExpertBuffer:
        return self.adversary.expert_buffer

    @property
    def discriminator(self) -> Discriminator:
        return self.adversary.discriminator

    # --- learning hooks ------------------------------------------------------------------
    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False) -> tuple[int, BaseCallback]:
        if self._vec_normalize_env is not None:
            raise ValueError(
                "GAILSAC does not support VecNormalize: the discriminator must see the same observations "
                "in the expert, generated and replay buffers; normalise inside the env instead"
            )
        if len(self.adversary.expert_buffer) == 0:
            raise ValueError(
                "no expert demonstrations: pass expert_demos= (a DemoDataset or a .h5 path) or call set_expert_demos()"
            )
        setup = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if self.bc_term.pretrain_updates and not getattr(self, "actor_pretrained", False):
            sample = self.bc_hook.sample if self.bc_hook is not None else self._bc_sampler()
            with self._autocast():
                pretrain_once(self, sample)
        return setup

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if self.self_imitation_callback is not None:
            if callback is None:
                callback = [self.self_imitation_callback]
            elif isinstance(callback, list):
                callback = [self.self_imitation_callback, *callback]
            else:
                callback = CallbackList([self.self_imitation_callback, callback])  # type: ignore[list-item]
        return super()._init_callback(callback, progress_bar)

    def _store_transition(self, replay_buffer: ReplayBuffer, buffer_action: np.ndarray, new_obs: Any,
                          reward: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        check_env_arrays(new_obs, reward, infos)
        # _last_obs is still s_t here; the parent moves it to s_{t+1}.
        self.adversary.observe(self._last_obs, buffer_action)  # type: ignore[arg-type]
        self._episodes_since_disc_phase += int(np.sum(dones))
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _autocast(self) -> Any:
        """bfloat16 autocast for the updates when ``amp="bf16"`` (a no-op context otherwise)."""
        return th.autocast(device_type=self.device.type, dtype=th.bfloat16, enabled=self.amp == "bf16")

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        with self._autocast():
            super().train(gradient_steps, batch_size)
        self._check_sac_losses()
        if self.bc_hook is not None:
            self.bc_hook.record(self.logger)
        self._iterations_since_disc_phase += 1
        n, unit = self._disc_phase_every
        done = self._episodes_since_disc_phase if unit == "episode" else self._iterations_since_disc_phase
        if done >= n:
            with self._autocast():
                self.adversary.train(self.num_timesteps, self.logger)
            self._iterations_since_disc_phase = 0
            self._episodes_since_disc_phase = 0
            if self.grow_generator:
                self._sync_generator_alpha()

    def _check_sac_losses(self) -> None:
        """SB3 has applied the updates already: a non-finite loss is raised whatever nan_policy says."""
        logged = self.logger.name_to_value
        for key in ("train/critic_loss", "train/actor_loss", "train/ent_coef_loss", "train/ent_coef"):
            if key in logged and not np.isfinite(logged[key]):
                bad = first_nonfinite_parameter(self.policy)  # type: ignore[arg-type]
                raise NonFiniteError(
                    f"the SAC update after {self._n_updates} updates logged {key} = {logged[key]}"
                    + (f"; first non-finite policy parameter: {bad}" if bad else "")
                    + f" (replay rewards come from D: check disc/loss; nan_policy={self.nan_policy!r} cannot skip this)"
                )
        skipped = self.adversary.nonfinite_batches + getattr(self.replay_buffer, "nonfinite_batches", 0)
        if skipped:
            self.logger.record("train/nonfinite_batches", skipped)

    def _sync_generator_alpha(self) -> None:
        """Give every progressive head of the policy and critics the discriminator's alpha."""
        heads = [m for m in self.policy.modules() if isinstance(m, ProgressiveHead)]  # type: ignore[attr-defined]
        if not heads:
            raise TypeError("grow_generator=True needs a policy built on PointCloudExtractor (\"PointCloudPolicy\")")
        for head in heads:
            head.set_alpha(self.adversary.alpha)

    def dump_logs(self) -> None:
        if self.self_imitation_callback is not None:
            self.self_imitation_callback.record_buffer_stats(self.logger)
        super().dump_logs()

    # --- persistence --------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "adversary", "expert_demos", "self_imitation_callback", "bc_hook",
                "bc_demo_store"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        state_dicts = [*state_dicts, "adversary"]
        if self.self_imitation_callback is not None:
            state_dicts.append("self_imitation_callback")
        return state_dicts, variables

    def load_replay_buffer(self, path: Union[str, pathlib.Path, Any], truncate_last_traj: bool = True) -> None:
        super().load_replay_buffer(path, truncate_last_traj)
        self._attach_reward()

    def save_expert_buffer(self, path: Union[str, pathlib.Path]) -> None:
        """Save B_E (demonstrations and self-imitation data) on its own, beside the model zip."""
        self.adversary.expert_buffer.save(path)

    def load_expert_buffer(self, path: Union[str, pathlib.Path]) -> None:
        """Restore B_E saved by :meth:`save_expert_buffer`."""
        cls = type(self.adversary.expert_buffer)
        self.adversary.expert_buffer = cls.load(path, device=self.device)

    def load_bc_demo_store(self, path: Union[str, pathlib.Path]) -> None:
        """Restore the BC term's demonstrations (``bc_term.source="demos"``), as a checkpoint saved them."""
        self.bc_demo_store = ExpertBuffer.load(path, device=self.device)


#: the GAIL arguments, those of :meth:`AdversarialImitationMixin._init_adversarial` (GAILSAC and GAILTQC take them)
GAIL_ARGS = tuple(name for name in inspect.signature(AdversarialImitationMixin._init_adversarial).parameters if name != "self")

#: the GAIL arguments' ``:param:`` lines, written once: GAILSAC's and GAILTQC's docstrings end with them
ADVERSARIAL_PARAMS_DOC = """
    :param n_disc_updates: discriminator updates per discriminator phase (paper: 5)
    :param disc_train_freq: how often a discriminator phase runs, spelled as SB3's ``train_freq``:
        an int ``n`` or ``(n, "step")`` is every ``n`` iterations (``train`` calls); ``(n, "episode")``
        is the first iteration after at least ``n`` episodes have finished over all envs (the authors'
        code: ``(8, "episode")``). B_G holds every transition since the last phase and is emptied by it
    :param disc_batch_size: samples per side per discriminator update (paper: 1024)
    :param disc_learning_rate: discriminator learning rate (paper: 5e-4)
    :param disc_weight_decay: Adam weight decay of the discriminator
    :param disc_grad_penalty: weight of D's R1 gradient penalty on the expert batch (0: none; DAC-style
        off-policy GAIL uses 10); see :class:`~sb3_gasil.adversarial.trainer.DiscriminatorTrainer`
    :param disc_kwargs: keyword arguments of :class:`~sb3_gasil.adversarial.discriminator.Discriminator`
    :param disc_reward_form: ``"neg_log_d"`` (the paper's ``-log D``), ``"logit"`` (``-logit``, AIRL)
        or ``"log_one_minus_d"``; see :mod:`sb3_gasil.adversarial.discriminator`
    :param disc_reward_scale: ``"none"``, or ``"rms"``: D's reward divided by its running root mean square over
        the relabelled replay batches, so the critic's targets keep one scale however sharp D grows (logged as
        ``disc/reward_rms``); see :class:`~sb3_gasil.adversarial.trainer.DiscriminatorTrainer`
    :param env_reward_coef: weight of the env reward in the SAC reward (paper's dense variant: 0.5)
    :param prefill_replay_with_demos: put the demonstrations in the replay buffer before training
    :param generated_buffer_size: most transitions B_G holds between two discriminator phases
    :param progressive_discriminator: grow D from max-pool to attention pooling (Method II)
    :param progressive_schedule: :class:`~sb3_gasil.adversarial.schedules.ProgressiveSchedule` keyword arguments
    :param self_imitation: successful episodes join the expert buffer (Method III)
    :param instance_balanced: one expert slot per training instance (CLIB, Method IV)
    :param expert_buffer_size: capacity of the single FIFO expert buffer (paper: 6e5), or ``"auto"``:
        1.5x the demonstrations' transitions (see :func:`~sb3_gasil.adversarial.gail.auto_buffer_sizes`)
    :param slot_capacity: capacity of each CLIB slot (paper: 6e3), or ``"auto"``: 3x an instance's
        mean demo transitions, so that B_E starts and stays mostly demonstrations, as in the authors' code
    :param expert_instance_ids: CLIB slots; by default the instances of the demonstrations
    :param compact_storage: keep point clouds compact in every buffer (int16 xyz, bit masks;
        see :mod:`sb3_gasil.buffers.storage`)
    :param grow_generator: grow the policy's and critics' heads on the discriminator's schedule
        too (the paper's Table II ablation; needs ``"PointCloudPolicy"``)
    :param self_imitation_actions: the actions pushed with a successful episode's states:
        ``"sampled"`` (those the rollout took; the paper's) or ``"mean"`` (the policy's mean action
        at each state, computed when the episode is pushed)
    :param self_imitation_start: env steps before which successes are counted but not pushed
    :param nan_policy: ``"raise"`` or ``"skip"`` on a non-finite relabelled reward or D loss (see :mod:`sb3_gasil.common.guards`)
    :param amp: ``"bf16"`` runs the SAC and discriminator updates' forward and backward passes under
        ``torch.autocast`` in bfloat16 (parameters, optimiser state and rollouts stay float32); ``None``: float32
    :param compile: ``torch.compile`` the actor's extractor and latent MLP, the critics and the discriminator's
        parts, in place (parameters and ``state_dict`` keys unchanged, so saving and loading are too; a loaded
        model compiles again); the first updates pay for compiling (see :mod:`sb3_gasil.common.compiled`)
    :param demo_action_limit: clip the demonstrations' actions, in the policy's [-1, 1] scale, to
        ``[-limit, limit]`` before the buffers, D and the BC term see them (``None``: as recorded). An expert action
        at the box's edge (a gripper commanded at exactly -1) has no finite pre-image under the policy's ``tanh``:
        D can tell the policy apart by it alone, and a policy held there has a squashed entropy far below SAC's
        target in that dimension, which SAC's temperature then makes up for with noise in the others
    :param bc_term: a behaviour-cloning term in the actor's loss (GAIL augmented with BC,
        :mod:`sb3_gasil.adversarial.bc_term`): a mapping of
        :class:`~sb3_gasil.adversarial.bc_term.BCTermSettings`' fields (``{"coef": 300, "encoder_coef": 300}``)
        or the settings; ``None``: no term (the paper's method). The former ``bc_coef=``, ``bc_loss=``, ... are
        taken with a DeprecationWarning
"""


def adversarial_signature(own: Callable[..., Any], *sources: Callable[..., Any]) -> inspect.Signature:
    """The signature an algorithm's ``__init__`` shows: ``own``'s parameters with its ``**kwargs`` spelled out.

    ``own`` takes the algorithm's own arguments and ``**kwargs``; the keyword arguments that ``**kwargs`` stands
    for are those of each of ``sources`` (the RL algorithm's ``__init__`` where ``own`` does not restate it) and
    then of :meth:`AdversarialImitationMixin._init_adversarial`, keyword-only, each once, defaults as there.
    ``_init_setup_model`` goes last. :func:`inspect.signature`, ``help()``, Sphinx and the settings check
    (:func:`~sb3_gasil.common.arguments.check_arguments`) all read it, so the GAIL arguments are written once.
    """
    params = [p for p in inspect.signature(own).parameters.values() if p.kind is not p.VAR_KEYWORD]
    last = [p.replace(kind=p.KEYWORD_ONLY) for p in params if p.name == "_init_setup_model"]
    params = [p for p in params if p.name != "_init_setup_model"]
    seen = {p.name for p in params}
    for source in (*sources, AdversarialImitationMixin._init_adversarial):
        for p in inspect.signature(source).parameters.values():
            if p.name in seen or p.name in ("self", "_init_setup_model") or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            seen.add(p.name)
            params.append(p.replace(kind=p.KEYWORD_ONLY, annotation=_resolved(p.annotation, source)))
    return inspect.Signature(params + last, return_annotation=inspect.Signature.empty)


def _resolved(annotation: Any, source: Callable[..., Any]) -> Any:
    """A string annotation evaluated in its own module (the signature is read from another); else as it is."""
    if not isinstance(annotation, str):
        return annotation
    try:
        return eval(annotation, dict(vars(__import__("typing"))) | getattr(source, "__globals__", {}))  # noqa: S307
    except Exception:  # a forward reference that cannot resolve here: left as text, as inspect leaves it
        return annotation
