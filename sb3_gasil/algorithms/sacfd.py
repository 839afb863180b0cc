"""SAC from demonstrations: SB3's SAC on the env's sparse reward, with the demos in a buffer of their own.

The baseline a user with demos and a success signal would try before GAIL. Each replay batch
draws ``demo_ratio`` of its samples from the demonstrations
(:class:`~sb3_gasil.buffers.replay.DemoMixReplayBuffer`): ``0.5`` is RLPD's symmetric sampling, ``0``
samples them in proportion, as a replay buffer prefilled with them would. RLPD's other parts
are SB3 arguments: LayerNorm critics (``policy_kwargs=dict(critic_layer_norm=True)``, the
default of this class's ``"MlpPolicy"`` and ``"MultiInputPolicy"``), a critic ensemble
(``policy_kwargs=dict(n_critics=10)``) and the update-to-data ratio (``gradient_steps`` per
``train_freq``).

Demo transitions are rewarded as the sparse env reward would reward them: 1 at the step that
ends an episode by success, 0 elsewhere.

The entropy coefficient starts at 0.01 (``ent_coef="auto_0.01"``), not at SAC's 1.0. The actor
trades ``alpha * log pi`` against differences in Q between actions, and with a 0/1 reward those
are at most 1 and shrink by gamma per step from success; at alpha near 1 the entropy term wins
and the policy stays near uniform (a 4-D tanh-Gaussian has at most 4 log 2 = 2.8 nats), while SAC
tunes alpha down only at its learning rate. Pass ``ent_coef`` to choose otherwise.

With a ``bc_term`` the actor's loss gets the same behaviour-cloning term as GAILSAC's
(:mod:`sb3_gasil.adversarial.bc_term`), on pairs drawn from the demo part of the replay buffer: SAC + BC on the
sparse reward, the control that tells what GAIL's reward adds to a GAILSAC run with the term.
"""

from __future__ import annotations

import pathlib
from typing import Any, ClassVar, Optional, Union

import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from sb3_gasil.adversarial.bc_term import (
    BCTermArg,
    BCTermSettings,
    BehaviourCloningTerm,
    adopt_flat_bc_attributes,
    attach_bc_term,
    fold_flat_bc_args,
    pretrain_once,
)
from sb3_gasil.buffers.replay import DemoMixDictReplayBuffer, DemoMixReplayBuffer, _DemoMixMixin
from sb3_gasil.common.arguments import check_arguments
from sb3_gasil.common.atomic import AtomicSaveMixin
from sb3_gasil.data.demos import DemoDataset, demos_for, scale_demo_actions
from sb3_gasil.policies.sac import LayerNormMlpPolicy, LayerNormMultiInputPolicy, PointCloudPolicy

__all__ = ["SACfD"]


class SACfD(AtomicSaveMixin, SAC):
    """SAC with a set share of every batch drawn from demonstrations.

    :param policy: ``"MlpPolicy"`` / ``"MultiInputPolicy"`` (LayerNorm critics by default) or
        ``"PointCloudPolicy"`` (``critic_layer_norm`` off unless asked for)
    :param env: the env, with its sparse success reward
    :param expert_demos: a :class:`~sb3_gasil.data.demos.DemoDataset` or a ``.h5`` path; never saved in the zip
        (pass it again to :meth:`load`)
    :param demo_ratio: share of every batch drawn from the demonstrations (RLPD: 0.5)
    :param ent_coef: SAC's entropy coefficient; ``"auto_0.01"`` auto-tunes it from 0.01 (see the module's
        docstring for why not from SAC's 1.0)
    :param bc_term: a behaviour-cloning term in the actor's loss, GAILSAC's
        (:class:`~sb3_gasil.adversarial.bc_term.BCTermSettings` or a mapping of its fields), its pairs drawn from
        the demonstrations (``source="demos"``); ``None``: none, plain SACfD. The former ``bc_coef=``, ... are
        taken with a DeprecationWarning
    :param kwargs: SAC's arguments, with SAC's defaults
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **SAC.policy_aliases,
        "MlpPolicy": LayerNormMlpPolicy,
        "MultiInputPolicy": LayerNormMultiInputPolicy,
        "PointCloudPolicy": PointCloudPolicy,
    }

    def __init__(
        self,
        policy: Union[str, type[BasePolicy]],
        env: Union[GymEnv, str],
        expert_demos: Union[DemoDataset, str, pathlib.Path, None] = None,
        demo_ratio: float = 0.5,
        ent_coef: Union[str, float] = "auto_0.01",
        bc_term: BCTermArg = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs = fold_flat_bc_args({"bc_term": bc_term, **kwargs})
        bc_term = kwargs.pop("bc_term")
        check_arguments(SACfD, {k: v for k, v in locals().items() if k not in ("self", "__class__", "kwargs")} | kwargs)
        if not 0.0 <= demo_ratio <= 1.0:
            raise ValueError(f"demo_ratio: expected a value in [0, 1], got {demo_ratio}")
        self.expert_demos = expert_demos
        self.demo_ratio = demo_ratio
        self.bc_term = BCTermSettings.of(bc_term)
        self.actor_pretrained = False  # bc_term.pretrain_updates has run (kept in the zip: it runs once)
        if self.bc_term.source != "demos":
            raise ValueError(f"bc_term.source={self.bc_term.source!r}: SACfD's term draws from the demonstrations "
                             "(source='demos'); it has no expert buffer")
        super().__init__(policy, env, ent_coef=ent_coef, _init_setup_model=False, **kwargs)  # type: ignore[arg-type]
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None:
            dict_obs = isinstance(self.observation_space, spaces.Dict)
            self.replay_buffer_class = DemoMixDictReplayBuffer if dict_obs else DemoMixReplayBuffer
        elif not issubclass(self.replay_buffer_class, _DemoMixMixin):
            raise TypeError(f"replay_buffer_class: expected a DemoMixReplayBuffer (or a subclass), got "
                            f"{self.replay_buffer_class.__name__}; it would not sample the demonstrations")
        self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "demo_ratio": self.demo_ratio}
        super()._setup_model()
        if self.expert_demos is not None:  # a dataset or a .h5 path (set_expert_demos loads and checks it)
            self.set_expert_demos(self.expert_demos)
        self._setup_bc_term()

    def _setup_bc_term(self) -> None:
        """The behaviour-cloning term of the actor's loss, when there is one (as GAILSAC's)."""
        self.bc_term = adopt_flat_bc_attributes(self)  # a model saved before bc_term= has its bc_* attributes
        self.bc_hook: Optional[BehaviourCloningTerm] = attach_bc_term(self, lambda: self._sample_demo_pairs)

    def _sample_demo_pairs(self, n: int) -> Any:
        """``n`` demonstration pairs from the replay buffer's demo part (numpy's global generator, as SB3's)."""
        demo_buffer = getattr(self.replay_buffer, "demo_buffer", None)
        if demo_buffer is None:
            raise ValueError("a behaviour-cloning term needs the demonstrations: pass expert_demos= (to load() too) "
                             "or call set_expert_demos()")
        return demo_buffer.sample(n)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        super().train(gradient_steps, batch_size)
        if self.bc_hook is not None:
            self.bc_hook.record(self.logger)

    def set_expert_demos(self, demos: Union[DemoDataset, str, pathlib.Path]) -> None:
        """Put these demonstrations in the replay buffer's demo part (replacing any there)."""
        demos = demos_for(demos, self.observation_space, self.action_space)  # type: ignore[arg-type]
        self.expert_demos = demos
        data = scale_demo_actions(demos, self.action_space).transitions()  # type: ignore[arg-type]
        ends_in_success = np.concatenate([t.terminated & t.success for t in demos])
        self.replay_buffer.set_demos(  # type: ignore[union-attr]
            data["obs"], data["next_obs"], data["actions"], ends_in_success.astype(np.float32), data["dones"]
        )

    def learn(self, *args: Any, **kwargs: Any) -> SACfD:
        if getattr(self.replay_buffer, "demo_buffer", None) is None:
            raise ValueError("no expert demonstrations: pass expert_demos= (a DemoDataset or a .h5 path) "
                             "or call set_expert_demos()")
        return super().learn(*args, **kwargs)

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        setup = super()._setup_learn(*args, **kwargs)
        pretrain_once(self, self._sample_demo_pairs)  # bc_term.pretrain_updates, once per model
        return setup

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "expert_demos", "bc_hook"]

    def load_replay_buffer(self, path: Union[str, pathlib.Path, Any], truncate_last_traj: bool = True) -> None:
        demo_buffer = getattr(self.replay_buffer, "demo_buffer", None)
        super().load_replay_buffer(path, truncate_last_traj)
        if getattr(self.replay_buffer, "demo_buffer", None) is None and demo_buffer is not None:
            self.replay_buffer.demo_buffer = demo_buffer  # type: ignore[union-attr]
