"""GAILTQC: the same adversarial imitation on sb3-contrib's TQC (truncated quantile critics).

The GAIL arguments are :class:`~sb3_gasil.algorithms.gail_sac.GAILSAC`'s; every other
argument is TQC's own, with TQC's defaults.
"""

from __future__ import annotations

from typing import Any, Union

from sb3_contrib import TQC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from sb3_gasil.adversarial.bc_term import fold_flat_bc_args
from sb3_gasil.adversarial.gail import (
    ADVERSARIAL_PARAMS_DOC,
    GAIL_ARGS,
    AdversarialImitationMixin,
    DemoSource,
    adversarial_signature,
)
from sb3_gasil.common.arguments import check_arguments


class GAILTQC(AdversarialImitationMixin, TQC):
    """GAIL with TQC as the generator.

    :param policy: a TQC policy (``"MlpPolicy"``, ``"MultiInputPolicy"``)
    :param env: the env
    :param expert_demos: demonstrations, as for GAILSAC
    :param kwargs: TQC's own arguments (TQC's defaults) and the GAIL arguments below
    """

    def __init__(
        self,
        policy: Union[str, type[BasePolicy]],
        env: Union[GymEnv, str],
        expert_demos: DemoSource = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs = fold_flat_bc_args(kwargs)
        check_arguments(GAILTQC, {"policy": policy, "env": env, "expert_demos": expert_demos, **kwargs})
        gail_kwargs = {k: kwargs.pop(k) for k in list(kwargs) if k in GAIL_ARGS}
        self._init_adversarial(expert_demos=expert_demos, **gail_kwargs)
        TQC.__init__(self, policy, env, _init_setup_model=False, **kwargs)  # type: ignore[arg-type]
        if _init_setup_model:
            self._setup_model()


GAILTQC.__init__.__signature__ = adversarial_signature(GAILTQC.__init__, TQC.__init__)  # type: ignore[attr-defined]
GAILTQC.__doc__ = (GAILTQC.__doc__ or "").rstrip() + ADVERSARIAL_PARAMS_DOC
