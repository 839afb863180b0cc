"""The package's own source read as text, nothing run: which file a module is, and which modules a file imports.

The demo cache digests the files a recording runs (:func:`~sb3_gasil.data.cache.recording_sources`) and the
layout test checks that imports run only down; both follow imports with these.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Optional


def module_file(root: Path, module: str) -> Optional[Path]:
    """The file of ``sb3_gasil`` module ``module`` under the package folder ``root`` (its ``__init__.py`` for a
    package), or ``None`` where there is none (a name that is not a module)."""
    parts = module.split(".")[1:]
    package = root.joinpath(*parts, "__init__.py")
    if package.is_file():
        return package
    plain = root.joinpath(*parts[:-1], f"{parts[-1]}.py") if parts else None
    return plain if plain is not None and plain.is_file() else None


def module_imports(path: Path, module: str) -> set[str]:
    """The ``sb3_gasil`` modules ``path`` imports anywhere (in functions too), resolved relative ones included."""
    found: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)  # `from pkg import module`
    return {name for name in found if name == "sb3_gasil" or name.startswith("sb3_gasil.")}
