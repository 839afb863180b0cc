"""The package's layout: subpackages by role whose imports run only down, and the old module paths still working."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from sb3_gasil._moved import MOVED
from sb3_gasil.common.source import module_imports

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "sb3_gasil"
#: the subpackages from the bottom up; a module may import its own subpackage and those below it
FLOORS = (("common",), ("envs",), ("data",), ("buffers", "policies"), ("adversarial",), ("algorithms",),
          ("experiments",))
FLOOR = {name: i for i, names in enumerate(FLOORS) for name in names}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(path: Path, module: str) -> set[str]:
    """The package's modules ``path`` imports, at its top or inside a function."""
    return module_imports(path, module) & set(_modules())


def _subpackage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in FLOOR else None


def test_every_module_lives_in_a_subpackage_by_role():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert top == ["__init__.py", "_moved.py", "version.py"], top
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").is_file()} == set(FLOOR)


def test_imports_run_only_down_and_there_are_no_circles():
    modules = _modules()
    upward, graph = [], {}
    for module, path in modules.items():
        graph[module] = _imports(path, module) - {module}
        here = _subpackage(module)
        for target in graph[module]:
            there = _subpackage(target)
            if here and there and FLOOR[there] > FLOOR[here]:
                upward.append(f"{module} -> {target}")
            if here and target in ("sb3_gasil", "sb3_gasil._moved"):
                upward.append(f"{module} -> {target}")
    assert not upward, upward
    # no circle among the modules (the package's own __init__ imports everything and is left out)
    graph.pop("sb3_gasil")
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if nxt == "sb3_gasil" or nxt.startswith(node + ".") and node.count(".") == 1:
                continue  # a subpackage's __init__ importing its own modules
            if state.get(nxt) == 1:
                pytest.fail(f"import circle: {' -> '.join(trail + [node, nxt])}")
            if nxt not in state:
                visit(nxt, trail + [node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_path_is_the_new_module_with_a_warning(old):
    sys.modules.pop(old, None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        module = importlib.import_module(old)
    if old == "sb3_gasil.callbacks":  # split in two: each name from where it went
        assert module.SuccessEvalCallback is importlib.import_module(MOVED[old]).SuccessEvalCallback
        assert module.SelfImitationCallback.__module__ == "sb3_gasil.adversarial.self_imitation"
    else:
        assert module is importlib.import_module(MOVED[old])
    assert any(issubclass(w.category, DeprecationWarning) and MOVED[old] in str(w.message) for w in caught)


def test_names_the_old_top_modules_held_still_come_from_the_packages_that_took_their_names():
    from sb3_gasil.adversarial import DiscriminatorTrainer
    from sb3_gasil.adversarial.trainer import DiscriminatorTrainer as trainer
    from sb3_gasil.buffers import GAILCompactDictReplayBuffer, TransitionStorage
    from sb3_gasil.buffers.replay import GAILCompactDictReplayBuffer as replay
    from sb3_gasil.buffers.storage import TransitionStorage as storage
    from sb3_gasil.policies import PointCloudPolicy
    from sb3_gasil.policies.sac import PointCloudPolicy as sac

    assert (DiscriminatorTrainer, GAILCompactDictReplayBuffer, TransitionStorage, PointCloudPolicy) == (
        trainer, replay, storage, sac)


def test_the_old_cli_module_still_runs_with_python_dash_m():
    res = subprocess.run([sys.executable, "-m", "sb3_gasil.cli", "--help"], capture_output=True, text=True, timeout=120,
                         cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "train" in res.stdout


def test_the_gail_arguments_are_written_once_and_shown_by_both_learners():
    import inspect

    from sb3_contrib import TQC

    from sb3_gasil import GAILSAC, GAILTQC
    from sb3_gasil.adversarial.gail import GAIL_ARGS, AdversarialImitationMixin

    source = inspect.signature(AdversarialImitationMixin._init_adversarial).parameters
    for learner in (GAILSAC, GAILTQC):
        shown = inspect.signature(learner).parameters
        for name in GAIL_ARGS:
            assert shown[name].default == source[name].default, (learner.__name__, name)
        assert list(shown)[-1] == "_init_setup_model"
        assert learner.__doc__.count(":param n_disc_updates:") == 1
    tqc_own = set(inspect.signature(TQC).parameters) - {"policy", "env", "_init_setup_model"}
    assert tqc_own <= set(inspect.signature(GAILTQC).parameters)
    # GAILSAC's source restates none of them: its __init__ takes them as **adversarial_kwargs
    code = inspect.getsource(GAILSAC.__init__)
    assert "n_disc_updates" not in code and "bc_encoder_coef" not in code
