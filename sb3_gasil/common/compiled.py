"""``compile=True``: the networks under ``torch.compile``, compiled in place so that saving and loading see plain modules.

:func:`compile_in_place` calls ``nn.Module.compile`` on each module: the module objects, their
parameters and their ``state_dict`` keys stay what they were (``torch.compile(module)`` would wrap
them and prefix every key with ``_orig_mod.``), only calling them runs the compiled code. SB3's
``save`` / ``load`` / ``set_parameters``, the optimizers and the target networks' Polyak updates
are untouched, and a loaded model compiles again in ``_setup_model`` (``compile`` is saved with
the other arguments).

The modules compiled are the ones the updates call as modules: the actor's features extractor and
latent MLP (SB3 calls them from ``action_log_prob``, not from ``forward``), both critics (their
``forward`` is what SAC and TQC call), and the discriminator's backbone, pooling head and logit MLP
(its ``reward`` calls ``forward`` as a method). On the CPU, TorchInductor needs a C++ compiler:
:func:`check_can_compile` refuses ``compile=True`` at construction where there is none.
"""

from __future__ import annotations

import os
import shutil
from typing import Any, Iterable, Optional

import torch as th
from torch import nn


def policy_modules(policy: Any) -> list[nn.Module]:
    """The modules of an SB3 SAC / TQC policy that its updates call: actor extractor and latent MLP, critic, target
    (or the policy's own list, ``policy.compiled_modules()``, where it has one)."""
    own = getattr(policy, "compiled_modules", None)
    if callable(own):
        return list(own())
    actor = policy.actor
    return [actor.features_extractor, actor.latent_pi, policy.critic, policy.critic_target]


def discriminator_modules(discriminator: nn.Module) -> list[nn.Module]:
    """A discriminator's backbone (if any), pooling head and logit MLP."""
    parts = [getattr(discriminator, name, None) for name in ("backbone", "head", "mlp")]
    return [p for p in parts if isinstance(p, nn.Module) and not isinstance(p, nn.Identity)]


def check_can_compile(device: th.device) -> None:
    """Raise where ``torch.compile`` cannot build kernels: on the CPU, TorchInductor needs a C++ compiler."""
    if device.type != "cpu":
        return
    compiler: Optional[str] = os.environ.get("CXX")
    candidates = [compiler] if compiler else ["g++", "c++", "clang++"]
    if not any(shutil.which(c) for c in candidates):
        raise RuntimeError(
            f"compile=True: expected a C++ compiler for TorchInductor on the CPU ({' / '.join(candidates)}), got none "
            "on PATH; install one (e.g. g++) or use compile=False"
        )


def compile_in_place(modules: Iterable[nn.Module], **compile_kwargs: Any) -> None:
    """``module.compile(**compile_kwargs)`` for each module not compiled yet."""
    for module in modules:
        if not is_compiled(module):
            module.compile(**compile_kwargs)


def is_compiled(module: nn.Module) -> bool:
    return getattr(module, "_compiled_call_impl", None) is not None
