"""GAILTQC: the same adversarial imitation on sb3-contrib's TQC (truncated quantile critics).

The GAIL arguments are :class:`~sb3_gasil.gail_sac.GAILSAC`'s; every other
argument is TQC's own, with TQC's defaults.
"""

from __future__ import annotations

from typing import Any, Union

from sb3_contrib import TQC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from sb3_gasil.arguments import check_arguments
from sb3_gasil.gail import GAIL_ARGS, AdversarialImitationMixin, DemoSource


class GAILTQC(AdversarialImitationMixin, TQC):
    """GAIL with TQC as the generator.

    :param policy: a TQC policy (``"MlpPolicy"``, ``"MultiInputPolicy"``)
    :param env: the env
    :param expert_demos: demonstrations, as for GAILSAC
    :param kwargs: GAIL arguments (see GAILSAC) and TQC arguments
    """

    def __init__(
        self,
        policy: Union[str, type[BasePolicy]],
        env: Union[GymEnv, str],
        expert_demos: DemoSource = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        gail_kwargs = {k: kwargs.pop(k) for k in list(kwargs) if k in GAIL_ARGS}
        check_arguments(AdversarialImitationMixin._init_adversarial, {"expert_demos": expert_demos, **gail_kwargs})
        check_arguments(TQC, kwargs, skip=("self", "policy", "env", "_init_setup_model"))
        self._init_adversarial(expert_demos=expert_demos, **gail_kwargs)
        TQC.__init__(self, policy, env, _init_setup_model=False, **kwargs)  # type: ignore[arg-type]
        if _init_setup_model:
            self._setup_model()
