"""``"PointCloudPolicy"``: SAC's policy with the point-cloud extractor.

Importing :mod:`sb3_gasil` registers the alias on SB3's ``SAC`` too, so
``SAC("PointCloudPolicy", env)`` works as well as ``GAILSAC("PointCloudPolicy", env)``.
"""

from __future__ import annotations

from typing import Any, Optional

from stable_baselines3 import SAC
from stable_baselines3.sac.policies import MultiInputPolicy

from sb3_gasil.torch_layers import PointCloudExtractor


class PointCloudPolicy(MultiInputPolicy):
    """SAC actor and critics on :class:`~sb3_gasil.torch_layers.PointCloudExtractor` features.

    Actor and critics get extractors of their own (``share_features_extractor=False``),
    each with the full PointNet + Transformer + attention-pooling stack from the start.
    Every other argument is SB3's ``SACPolicy``'s.
    """

    def __init__(
        self,
        *args: Any,
        features_extractor_class: type = PointCloudExtractor,
        features_extractor_kwargs: Optional[dict[str, Any]] = None,
        share_features_extractor: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            *args,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            **kwargs,
        )


def register_policy_alias() -> None:
    """Make ``"PointCloudPolicy"`` a policy name of SB3's SAC."""
    SAC.policy_aliases.setdefault("PointCloudPolicy", PointCloudPolicy)
