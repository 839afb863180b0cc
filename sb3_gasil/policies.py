"""``"PointCloudPolicy"``: SAC's policy with the point-cloud extractor; LayerNorm critics as an option.

Importing :mod:`sb3_gasil` registers the alias on SB3's ``SAC`` too, so
``SAC("PointCloudPolicy", env)`` works as well as ``GAILSAC("PointCloudPolicy", env)``.

``critic_layer_norm=True`` (a policy keyword of :class:`PointCloudPolicy`, :class:`LayerNormMlpPolicy`
and :class:`LayerNormMultiInputPolicy`) puts a LayerNorm after every hidden layer of each Q-network,
as RLPD does; SB3's own critics have no such option.
"""

from __future__ import annotations

from typing import Any, Optional

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import MultiInputPolicy, SACPolicy
from torch import nn

from sb3_gasil.torch_layers import PointCloudExtractor


class PointCloudCritic(ContinuousCritic):
    """Q-networks on features computed with the action fed to every point (the paper's critic).

    SB3's critic concatenates the action after the extractor; here the extractor
    sees it too (as the discriminator does), and the concatenation is kept.
    """

    def _features(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        with th.set_grad_enabled(not self.share_features_extractor):
            preprocessed = preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
            return self.features_extractor(preprocessed, actions)

    def forward(self, obs: Any, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        qvalue_input = th.cat([self._features(obs, actions), actions], dim=1)
        return tuple(q_net(qvalue_input) for q_net in self.q_networks)

    def q1_forward(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        return self.q_networks[0](th.cat([self._features(obs, actions), actions], dim=1))


def layer_normed(q_net: nn.Sequential) -> nn.Sequential:
    """The same Q-network (same layers, same weights) with a LayerNorm after each hidden linear layer."""
    layers: list[nn.Module] = []
    linears = [m for m in q_net if isinstance(m, nn.Linear)]
    for module in q_net:
        layers.append(module)
        if isinstance(module, nn.Linear) and module is not linears[-1]:
            layers.append(nn.LayerNorm(module.out_features))
    return nn.Sequential(*layers)


class CriticLayerNormMixin:
    """Adds ``critic_layer_norm`` to a SAC policy: LayerNorm in every Q-network (built before the optimizer)."""

    critic_layer_norm: bool = False

    def _init_layer_norm(self, critic_layer_norm: bool) -> None:
        self.critic_layer_norm = critic_layer_norm

    def _normed(self, critic: ContinuousCritic) -> ContinuousCritic:
        if self.critic_layer_norm:
            for idx, q_net in enumerate(critic.q_networks):
                normed = layer_normed(q_net)  # type: ignore[arg-type]
                critic.q_networks[idx] = normed
                critic.add_module(f"qf{idx}", normed)
        return critic

    def make_critic(self, features_extractor: Optional[BaseFeaturesExtractor] = None) -> ContinuousCritic:
        return self._normed(super().make_critic(features_extractor))  # type: ignore[misc]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data["critic_layer_norm"] = self.critic_layer_norm
        return data


class LayerNormMlpPolicy(CriticLayerNormMixin, SACPolicy):
    """SAC's ``MlpPolicy`` with ``critic_layer_norm`` (default True)."""

    def __init__(self, *args: Any, critic_layer_norm: bool = True, **kwargs: Any) -> None:
        self._init_layer_norm(critic_layer_norm)
        super().__init__(*args, **kwargs)


class LayerNormMultiInputPolicy(CriticLayerNormMixin, MultiInputPolicy):
    """SAC's ``MultiInputPolicy`` with ``critic_layer_norm`` (default True)."""

    def __init__(self, *args: Any, critic_layer_norm: bool = True, **kwargs: Any) -> None:
        self._init_layer_norm(critic_layer_norm)
        super().__init__(*args, **kwargs)


class PointCloudPolicy(CriticLayerNormMixin, MultiInputPolicy):
    """SAC actor and critics on :class:`~sb3_gasil.torch_layers.PointCloudExtractor` features.

    Actor and critics get extractors of their own (``share_features_extractor=False``),
    each with the full PointNet + Transformer + attention-pooling stack from the start.
    The critics' extractor also takes the action on every point
    (``critic_action_per_point``; impossible with a shared extractor, which the actor
    uses without an action). Every other argument is SB3's ``SACPolicy``'s.
    """

    def __init__(
        self,
        *args: Any,
        features_extractor_class: type = PointCloudExtractor,
        features_extractor_kwargs: Optional[dict[str, Any]] = None,
        share_features_extractor: bool = False,
        critic_action_per_point: bool = True,
        critic_layer_norm: bool = False,
        **kwargs: Any,
    ) -> None:
        self._init_layer_norm(critic_layer_norm)
        self.critic_action_per_point = critic_action_per_point and not share_features_extractor
        super().__init__(  # type: ignore[misc]
            *args,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            **kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["critic_action_per_point"] = self.critic_action_per_point
        return data

    def make_critic(self, features_extractor: Optional[BaseFeaturesExtractor] = None) -> ContinuousCritic:
        if not self.critic_action_per_point or not issubclass(self.features_extractor_class, PointCloudExtractor):
            return super().make_critic(features_extractor)  # normed by the mixin
        extractor = self.features_extractor_class(
            self.observation_space, action_dim=int(self.action_space.shape[0]), **self.features_extractor_kwargs  # type: ignore[index, arg-type]
        )
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, extractor)
        return self._normed(PointCloudCritic(**critic_kwargs).to(self.device))


def register_policy_alias() -> None:
    """Make ``"PointCloudPolicy"`` a policy name of SB3's SAC."""
    SAC.policy_aliases.setdefault("PointCloudPolicy", PointCloudPolicy)
