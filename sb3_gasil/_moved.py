"""The module paths of the package before it had subpackages, kept importable.

``import sb3_gasil.gail_sac`` (or ``from sb3_gasil.storage import PointCloudCodec``, or a pickle that names
``sb3_gasil.expert_buffers.ExpertBuffer``) gives the module that now lives at the new path, the same module object,
with a :class:`DeprecationWarning` that names the new path. ``python -m sb3_gasil.cli`` runs the new module.
Three old modules became the packages of the same name (``sb3_gasil.buffers``, ``sb3_gasil.policies``,
``sb3_gasil.adversarial``), which import their old names.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import CodeType, ModuleType
from typing import Optional, Sequence

#: old module path -> the module that holds its code now
MOVED = {
    "sb3_gasil.arguments": "sb3_gasil.common.arguments",
    "sb3_gasil.atomic": "sb3_gasil.common.atomic",
    "sb3_gasil.compiled": "sb3_gasil.common.compiled",
    "sb3_gasil.errors": "sb3_gasil.common.errors",
    "sb3_gasil.guards": "sb3_gasil.common.guards",
    "sb3_gasil.heap": "sb3_gasil.common.heap",
    "sb3_gasil.spaces": "sb3_gasil.common.spaces",
    "sb3_gasil.type_aliases": "sb3_gasil.common.type_aliases",
    "sb3_gasil.point_sampling": "sb3_gasil.common.point_sampling",
    "sb3_gasil.rollout": "sb3_gasil.common.rollout",
    "sb3_gasil._vulkan": "sb3_gasil.common.vulkan",
    "sb3_gasil.demos": "sb3_gasil.data.demos",
    "sb3_gasil.demo_cache": "sb3_gasil.data.cache",
    "sb3_gasil.native_obs": "sb3_gasil.data.native_obs",
    "sb3_gasil.envs.maniskill.conversion": "sb3_gasil.data.maniskill",
    "sb3_gasil.expert_buffers": "sb3_gasil.buffers.expert",
    "sb3_gasil.storage": "sb3_gasil.buffers.storage",
    "sb3_gasil.torch_layers": "sb3_gasil.policies.torch_layers",
    "sb3_gasil.shared_encoder": "sb3_gasil.policies.shared_encoder",
    "sb3_gasil.gail": "sb3_gasil.adversarial.gail",
    "sb3_gasil.discriminator": "sb3_gasil.adversarial.discriminator",
    "sb3_gasil.schedules": "sb3_gasil.adversarial.schedules",
    "sb3_gasil.bc_term": "sb3_gasil.adversarial.bc_term",
    "sb3_gasil.diagnostics": "sb3_gasil.adversarial.diagnostics",
    "sb3_gasil.gail_sac": "sb3_gasil.algorithms.gail_sac",
    "sb3_gasil.gail_tqc": "sb3_gasil.algorithms.gail_tqc",
    "sb3_gasil.sacfd": "sb3_gasil.algorithms.sacfd",
    "sb3_gasil.bc": "sb3_gasil.algorithms.bc",
    "sb3_gasil.zoo": "sb3_gasil.experiments.zoo",
    "sb3_gasil.experiment": "sb3_gasil.experiments.run",
    "sb3_gasil.ablation": "sb3_gasil.experiments.ablation",
    "sb3_gasil.tuning": "sb3_gasil.experiments.tuning",
    "sb3_gasil.evaluation": "sb3_gasil.experiments.evaluation",
    "sb3_gasil.plotting": "sb3_gasil.experiments.plotting",
    "sb3_gasil.cli": "sb3_gasil.experiments.cli",
    "sb3_gasil.checkpoints": "sb3_gasil.experiments.checkpoints",
    "sb3_gasil.callbacks": "sb3_gasil.experiments.callbacks",
    "sb3_gasil.resumed_logs": "sb3_gasil.experiments.resumed_logs",
}
#: three old modules whose names their new packages took, and the modules that hold their code now
BECAME_PACKAGES = {"sb3_gasil.buffers": "sb3_gasil.buffers.replay", "sb3_gasil.policies": "sb3_gasil.policies.sac",
                   "sb3_gasil.adversarial": "sb3_gasil.adversarial.trainer"}
#: new module path -> where the file was before the subpackages (for tools that read an older revision's files)
FORMER_PATHS = {new: old for old, new in {**MOVED, **BECAME_PACKAGES}.items()}
#: names an old module held that went to another new one than the rest of it
EXTRA = {"sb3_gasil.callbacks": {"SelfImitationCallback": "sb3_gasil.adversarial.self_imitation"}}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old path of :data:`MOVED` and loads it as the module at its new path."""

    def find_spec(self, fullname: str, path: Optional[Sequence[str]] = None,
                  target: Optional[ModuleType] = None) -> Optional[importlib.machinery.ModuleSpec]:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self, origin=MOVED[fullname])

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(f"{spec.name} has moved to {MOVED[spec.name]}; the old path will go in a later release",
                      DeprecationWarning, stacklevel=2)
        module = importlib.import_module(MOVED[spec.name])
        extra = EXTRA.get(spec.name)
        if not extra:
            return module
        # An old module split in two: a module of its own that finds each name where it went.
        combined = ModuleType(spec.name, module.__doc__)

        def find(name: str) -> object:
            home = extra.get(name)
            return getattr(importlib.import_module(home) if home else module, name)

        combined.__getattr__ = find  # type: ignore[method-assign]
        return combined

    def exec_module(self, module: ModuleType) -> None:
        """The module ran at its new path already."""

    def get_code(self, fullname: str) -> Optional[CodeType]:
        """For ``python -m <old path>``: the new module's code."""
        spec = importlib.util.find_spec(MOVED[fullname])
        assert spec is not None and spec.loader is not None
        return spec.loader.get_code(MOVED[fullname])  # type: ignore[attr-defined]


def install() -> None:
    """Puts the finder on :data:`sys.meta_path` (once)."""
    if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
        sys.meta_path.append(_MovedModules())
