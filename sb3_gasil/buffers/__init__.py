"""Buffers: SAC's replay buffers that relabel GAIL's reward at sampling time (:mod:`~sb3_gasil.buffers.replay`), the
expert and generated (s, a) buffers, instance-balanced or not (:mod:`~sb3_gasil.buffers.expert`), and the compact
storage both are made of (:mod:`~sb3_gasil.buffers.storage`).

The buffers' and the storage's names are also importable from here, where older releases kept them (older pickled
buffers name them so).
"""

from sb3_gasil.buffers.expert import ExpertBuffer, GeneratedBuffer, InstanceBalancedExpertBuffer
from sb3_gasil.buffers.replay import (
    DemoMixDictReplayBuffer,
    DemoMixReplayBuffer,
    GAILCompactDictReplayBuffer,
    GAILDictReplayBuffer,
    GAILReplayBuffer,
    is_relabelling_buffer,
)
from sb3_gasil.buffers.storage import DEMO_SOURCE, SELF_SOURCE, PointCloudCodec, TransitionStorage

__all__ = ["DEMO_SOURCE", "SELF_SOURCE", "DemoMixDictReplayBuffer", "DemoMixReplayBuffer", "ExpertBuffer", "GAILCompactDictReplayBuffer",
           "GAILDictReplayBuffer", "GAILReplayBuffer", "GeneratedBuffer", "InstanceBalancedExpertBuffer",
           "PointCloudCodec", "TransitionStorage", "is_relabelling_buffer"]
