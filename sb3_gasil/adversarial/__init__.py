"""The adversarial part of the method, apart from any one RL algorithm: the mixin that puts GAIL on an SB3
off-policy learner (:mod:`~sb3_gasil.adversarial.gail`), the discriminator (:mod:`~sb3_gasil.adversarial.discriminator`)
and its trainer (:mod:`~sb3_gasil.adversarial.trainer`), the progressive schedule
(:mod:`~sb3_gasil.adversarial.schedules`), self-imitation (:mod:`~sb3_gasil.adversarial.self_imitation`), the
behaviour-cloning term on the actor (:mod:`~sb3_gasil.adversarial.bc_term`) and the diagnostics callback
(:mod:`~sb3_gasil.adversarial.diagnostics`).

:class:`DiscriminatorTrainer` is also importable from here, where it lived before the package had subpackages.
"""

from sb3_gasil.adversarial.trainer import DiscriminatorTrainer

__all__ = ["DiscriminatorTrainer"]
