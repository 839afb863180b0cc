"""Behaviour cloning on the project's own policies: the simplest baseline a user would try first.

:class:`BC` fits the actor of a SAC policy - ``"MlpPolicy"``, ``"MultiInputPolicy"`` or
``"PointCloudPolicy"``, the very networks GAILSAC trains - to a
:class:`~sb3_gasil.data.demos.DemoDataset` by squared error of its mean action, and its
standard deviation by likelihood (see :meth:`BC.loss`). It is an SB3 algorithm (``predict``, ``save`` /
``load``, ``set_logger``, callbacks, progress bar), whose ``learn`` counts gradient
updates, not env steps: BC never steps the env. Its policy can be evaluated with
:func:`~sb3_gasil.experiments.evaluation.evaluate_success` like any other.

The ``imitation`` library's BC is not used: its releases pin Stable-Baselines3 2.2 and
gymnasium 0.29, and this project runs on SB3 2.9 and gymnasium 1.x.
"""

from __future__ import annotations

import pathlib
from typing import Any, ClassVar, Optional, TypeVar, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_gasil.adversarial.bc_term import cloning_loss
from sb3_gasil.common.arguments import check_arguments
from sb3_gasil.common.atomic import AtomicSaveMixin
from sb3_gasil.common.obs import to_torch_obs
from sb3_gasil.data.demos import DemoDataset, demos_for, scale_demo_actions
from sb3_gasil.policies.sac import PointCloudPolicy, layout_of

SelfBC = TypeVar("SelfBC", bound="BC")


class BC(AtomicSaveMixin, BaseAlgorithm):
    """Behaviour cloning of a SAC actor on demonstrations.

    :param policy: ``"MlpPolicy"``, ``"MultiInputPolicy"``, ``"PointCloudPolicy"`` or a SAC policy class
    :param env: an env of the task (for its spaces; BC does not step it)
    :param expert_demos: a :class:`~sb3_gasil.data.demos.DemoDataset` or a ``.h5`` path; never saved in the zip
    :param learning_rate: Adam learning rate of the actor, or a schedule of the progress remaining (SB3's
        ``Schedule``: 1 at the first update, 0 at the last), applied before every update
    :param batch_size: demo transitions per update
    :param weight_decay: Adam weight decay of the actor
    :param std_loss_coef: weight of the standard deviation's likelihood term
    :param policy_kwargs: the policy's keyword arguments, as for SAC / GAILSAC
    :param seed: seeds torch and the batch sampler
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**SAC.policy_aliases, "PointCloudPolicy": PointCloudPolicy}

    def __init__(
        self,
        policy: Union[str, type[BasePolicy]],
        env: Union[GymEnv, str, None],
        expert_demos: Union[DemoDataset, str, pathlib.Path, None] = None,
        learning_rate: Union[float, Schedule] = 3e-4,
        batch_size: int = 256,
        weight_decay: float = 0.0,
        std_loss_coef: float = 0.01,
        policy_kwargs: Optional[dict[str, Any]] = None,
        verbose: int = 0,
        seed: Optional[int] = None,
        device: Union[th.device, str] = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_arguments(BC, {k: v for k, v in locals().items() if k not in ("self", "__class__")})
        super().__init__(policy, env, learning_rate, policy_kwargs=policy_kwargs, verbose=verbose, device=device,
                         seed=seed, support_multi_env=True, supported_action_spaces=(spaces.Box,))
        if batch_size < 1:
            raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
        self.expert_demos = expert_demos
        self.batch_size = batch_size
        self.weight_decay = weight_decay
        self.std_loss_coef = std_loss_coef
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        policy_kwargs = dict(self.policy_kwargs)
        if layout_of(policy_kwargs) != "separate":
            raise ValueError(f"policy_kwargs encoder_layout={layout_of(policy_kwargs)!r}: BC trains the actor alone, and "
                             "a shared encoder is trained by the critic loss (the actor reads it detached); expected "
                             "'separate' for BC")
        optimizer_kwargs = {**policy_kwargs.pop("optimizer_kwargs", {}), "weight_decay": self.weight_decay}
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule,
                                        optimizer_kwargs=optimizer_kwargs, **policy_kwargs)
        self.policy = self.policy.to(self.device)
        self._rng = np.random.default_rng(self.seed)
        self._data: Optional[tuple[Any, np.ndarray]] = None
        if self.expert_demos is not None:  # a dataset or a .h5 path (set_expert_demos loads and checks it)
            self.set_expert_demos(self.expert_demos)

    def set_expert_demos(self, demos: Union[DemoDataset, str, pathlib.Path]) -> None:
        """Use these demonstrations (their actions scaled to the policy's [-1, 1]) from the next update on."""
        demos = demos_for(demos, self.observation_space, self.action_space)  # type: ignore[arg-type]
        self.expert_demos = demos
        data = scale_demo_actions(demos, self.action_space).transitions()  # type: ignore[arg-type]
        self._data = (data["obs"], data["actions"].astype(np.float32))

    def _sample(self) -> tuple[Any, th.Tensor]:
        assert self._data is not None
        obs, actions = self._data
        idx = self._rng.integers(len(actions), size=self.batch_size)
        batch_obs = {k: v[idx] for k, v in obs.items()} if isinstance(obs, dict) else obs[idx]
        return to_torch_obs(batch_obs, self.device), th.as_tensor(actions[idx], device=self.device)

    def loss(self, obs: Any, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The loss of one batch (``actions`` in [-1, 1]), and its mean-action squared error
        (:func:`~sb3_gasil.adversarial.bc_term.cloning_loss`, the standard deviation's term weighted by
        ``std_loss_coef``)."""
        return cloning_loss(self.policy.actor, obs, actions, self.std_loss_coef)

    def learn(
        self: SelfBC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 100,
        tb_log_name: str = "BC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfBC:
        """Run ``total_timesteps`` gradient updates (callbacks see one "step" per update)."""
        if self._data is None:
            raise ValueError("no expert demonstrations: pass expert_demos= (a DemoDataset or a .h5 path) "
                             "or call set_expert_demos()")
        total, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        callback.on_training_start(locals(), globals())
        optimizer: th.optim.Optimizer = self.policy.actor.optimizer  # type: ignore[union-attr, assignment]
        self.policy.set_training_mode(True)
        losses, errors = [], []
        while self.num_timesteps < total:
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._update_learning_rate(optimizer)
            obs, actions = self._sample()
            loss, mse = self.loss(obs, actions)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            self.num_timesteps += 1
            self._n_updates += 1
            losses.append(loss.item())
            errors.append(mse.item())
            callback.update_locals(locals())
            if not callback.on_step():
                break
            if log_interval and self._n_updates % log_interval == 0:
                self.logger.record("bc/loss", float(np.mean(losses)))
                self.logger.record("bc/action_mse", float(np.mean(errors)))
                self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
                self.logger.dump(step=self.num_timesteps)
                losses, errors = [], []
        self.policy.set_training_mode(False)
        callback.on_training_end()
        return self

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "expert_demos", "_data", "_rng"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.actor.optimizer"], []
