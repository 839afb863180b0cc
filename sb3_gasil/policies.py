"""``"PointCloudPolicy"``: SAC's policy with the point-cloud extractor.

Importing :mod:`sb3_gasil` registers the alias on SB3's ``SAC`` too, so
``SAC("PointCloudPolicy", env)`` works as well as ``GAILSAC("PointCloudPolicy", env)``.
"""

from __future__ import annotations

from typing import Any, Optional

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import MultiInputPolicy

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


class PointCloudPolicy(MultiInputPolicy):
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
        **kwargs: Any,
    ) -> None:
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
            return super().make_critic(features_extractor)
        extractor = self.features_extractor_class(
            self.observation_space, action_dim=int(self.action_space.shape[0]), **self.features_extractor_kwargs  # type: ignore[index, arg-type]
        )
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, extractor)
        return PointCloudCritic(**critic_kwargs).to(self.device)


def register_policy_alias() -> None:
    """Make ``"PointCloudPolicy"`` a policy name of SB3's SAC."""
    SAC.policy_aliases.setdefault("PointCloudPolicy", PointCloudPolicy)
