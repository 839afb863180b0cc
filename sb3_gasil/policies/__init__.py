"""Policies: SAC's point-cloud policy and its LayerNorm critics (:mod:`~sb3_gasil.policies.sac`), the point-cloud
features extractor and its layers (:mod:`~sb3_gasil.policies.torch_layers`), and the encoder the actor and the
critics share (:mod:`~sb3_gasil.policies.shared_encoder`).

The policies' names are also importable from here, where they lived before the package had subpackages (older
saved models name them so).
"""

from sb3_gasil.policies.sac import (
    ENCODER_LAYOUTS,
    CriticLayerNormMixin,
    LayerNormMlpPolicy,
    LayerNormMultiInputPolicy,
    PointCloudCritic,
    PointCloudPolicy,
    SharedEncoderActor,
    SharedEncoderCritic,
    layer_normed,
    register_policy_alias,
)
from sb3_gasil.policies.torch_layers import PointCloudExtractor

__all__ = ["ENCODER_LAYOUTS", "CriticLayerNormMixin", "LayerNormMlpPolicy", "LayerNormMultiInputPolicy",
           "PointCloudCritic", "PointCloudExtractor", "PointCloudPolicy", "SharedEncoderActor", "SharedEncoderCritic",
           "layer_normed", "register_policy_alias"]
