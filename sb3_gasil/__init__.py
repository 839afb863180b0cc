"""sb3_gasil: generative adversarial self-imitation learning from demonstrations, on Stable-Baselines3.

``from sb3_gasil import GAILSAC`` is the entry point; importing the package also
registers the project's envs with gymnasium, the ``"PointCloudPolicy"`` alias on
SB3's SAC, and points the Vulkan loader at the project's CPU driver when the
machine has no GPU driver (so ManiSkill envs can be made).
"""

from sb3_gasil import _moved
from sb3_gasil.common import vulkan as _vulkan

_moved.install()  # the module paths of before the subpackages
_vulkan.configure()

from sb3_gasil import envs  # noqa: E402  (registers the envs)
from sb3_gasil.adversarial.discriminator import Discriminator  # noqa: E402
from sb3_gasil.adversarial.gail import METHODS, AdversarialImitationMixin  # noqa: E402
from sb3_gasil.adversarial.schedules import ProgressiveSchedule  # noqa: E402
from sb3_gasil.adversarial.self_imitation import SelfImitationCallback  # noqa: E402
from sb3_gasil.adversarial.trainer import DiscriminatorTrainer  # noqa: E402
from sb3_gasil.algorithms.gail_sac import GAILSAC  # noqa: E402
from sb3_gasil.algorithms.gail_tqc import GAILTQC  # noqa: E402
from sb3_gasil.buffers.expert import ExpertBuffer, GeneratedBuffer, InstanceBalancedExpertBuffer  # noqa: E402
from sb3_gasil.buffers.replay import GAILDictReplayBuffer, GAILReplayBuffer  # noqa: E402
from sb3_gasil.common.heap import keep_heap  # noqa: E402
from sb3_gasil.data.demos import DemoDataset, DemoFormatError, Trajectory, load_demos, save_demos  # noqa: E402
from sb3_gasil.policies.sac import PointCloudPolicy, register_policy_alias  # noqa: E402
from sb3_gasil.policies.torch_layers import PointCloudExtractor  # noqa: E402
from sb3_gasil.version import __version__  # noqa: E402

register_policy_alias()

__all__ = [
    "GAILSAC",
    "GAILTQC",
    "AdversarialImitationMixin",
    "METHODS",
    "DemoDataset",
    "DemoFormatError",
    "Discriminator",
    "DiscriminatorTrainer",
    "ExpertBuffer",
    "GAILDictReplayBuffer",
    "GAILReplayBuffer",
    "GeneratedBuffer",
    "InstanceBalancedExpertBuffer",
    "PointCloudExtractor",
    "PointCloudPolicy",
    "ProgressiveSchedule",
    "SelfImitationCallback",
    "Trajectory",
    "__version__",
    "envs",
    "keep_heap",
    "load_demos",
    "save_demos",
]
