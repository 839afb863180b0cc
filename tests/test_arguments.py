"""Settings checked before anything runs: the checker itself, every key of every shipped config, Python kwargs."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, Literal, Optional, Sequence, Union

import gymnasium as gym
import pytest

from sb3_gasil.common.arguments import BOUNDS, ArgumentError, Bound, accepted, check_arguments, describe, matches
from sb3_gasil.experiments.zoo import ConfigError, ExperimentConfig, read_settings
from tests.helpers import SHIPPED_CONFIGS

CONFIGS = SHIPPED_CONFIGS


# --- the checker ---------------------------------------------------------------------------

@pytest.mark.parametrize("value, annotation, ok", [
    (3, int, True), (True, int, False), (3.0, int, False), ("3", int, False),
    (3, float, True), (2.5, float, True), (False, float, False),
    (None, Optional[int], True), ("auto", Union[int, str], True), (1.5, Union[int, str], False),
    ("mse", Literal["mse", "l1"], True), ("l2", Literal["mse", "l1"], False),
    ([8, "episode"], tuple[int, str], True), ([8, 8], tuple[int, str], False), ([1, 2, 3], tuple[int, ...], True),
    ([64, 64], Sequence[int], True), ("64", Sequence[int], False), ([64, "a"], list[int], False),
    ({"a": 1}, dict[str, Any], True), ([("a", 1)], dict[str, Any], False),
    (len, Union[float, Any], True), (abs, Optional[type], False), (int, type[float], False), (bool, type[int], True),
])
def test_matches_each_form(value: Any, annotation: Any, ok: bool) -> None:
    assert matches(value, annotation) is ok


def test_describe_says_what_is_expected() -> None:
    assert describe(Optional[int]) == "int or None"
    assert describe(Union[int, tuple[int, str]]) == "int or a list [int, str]"
    assert describe(Literal["a", "b"]) == "'a' or 'b'"


def test_bounds() -> None:
    assert 0.0 in Bound(0.0) and 0.0 not in Bound(0.0, low_open=True)
    assert 1.0 in BOUNDS["gamma"] and 1.01 not in BOUNDS["gamma"]
    assert str(BOUNDS["tau"]) == "a number in (0, 1]"


def _f(a: int, b: Optional[float] = None, *, mode: str = "x") -> None:
    pass


def test_check_arguments_names_the_key_value_and_expectation() -> None:
    check_arguments(_f, {"a": 1, "b": 2, "mode": "y"})
    with pytest.raises(ArgumentError, match=r"^cfg\.a: expected int, got 'abc' \(str\)$"):
        check_arguments(_f, {"a": "abc"}, where="cfg")
    with pytest.raises(ArgumentError, match=r"^c: not an argument of _f; it takes \['a', 'b', 'mode'\]"):
        check_arguments(_f, {"c": 1})
    with pytest.raises(ArgumentError, match=r"mode: expected one of \['x', 'y'\], got 'z'"):
        check_arguments(_f, {"mode": "z"}, choices={"mode": ("x", "y")})
    with pytest.raises(ArgumentError, match=r"write 5\.0e-4"):
        check_arguments(_f, {"b": "5e-4"})


def test_keywords_are_followed_up_the_mro() -> None:
    from stable_baselines3 import SAC

    from sb3_gasil.algorithms.sacfd import SACfD

    params, open_ended = accepted(SACfD)
    assert {"demo_ratio", "gamma", "buffer_size"} <= set(params) and not open_ended
    assert params["gamma"] is accepted(SAC)[0]["gamma"]


@pytest.mark.parametrize("cls_name, kwargs, message", [
    ("GAILSAC", {"batch_size": "abc"}, "batch_size: expected int, got 'abc'"),
    ("GAILSAC", {"gamma": 1.5}, r"gamma: expected a number in \[0, 1\], got 1.5"),
    ("SACfD", {"tau": 0.0}, r"tau: expected a number in \(0, 1\], got 0.0"),
    ("BC", {"batch_size": 0}, "batch_size: expected a number > 0, got 0"),
    ("GAILTQC", {"disc_learning_rate": "fast"}, "disc_learning_rate: expected float, got 'fast'"),
])
def test_python_keyword_arguments_are_checked_before_anything_is_built(cls_name: str, kwargs: dict[str, Any],
                                                                        message: str) -> None:
    from sb3_gasil.algorithms.bc import BC
    from sb3_gasil.algorithms.gail_sac import GAILSAC
    from sb3_gasil.algorithms.gail_tqc import GAILTQC
    from sb3_gasil.algorithms.sacfd import SACfD

    cls = {"GAILSAC": GAILSAC, "SACfD": SACfD, "BC": BC, "GAILTQC": GAILTQC}[cls_name]
    with pytest.raises(ArgumentError, match=message):
        cls("MlpPolicy", gym.make("Pendulum-v1"), **kwargs)


# --- every key of every shipped config -----------------------------------------------------

def _leaves(mapping: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    """(path, value) of every non-mapping entry, nested ones too."""
    out: list[tuple[tuple[str, ...], Any]] = []
    for key, value in mapping.items():
        if isinstance(value, dict) and value:
            out += _leaves(value, prefix + (key,))
        else:
            out.append((prefix + (key,), value))
    return out


def _mappings(mapping: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The path of every mapping (the settings themselves first), where an unknown name can be put."""
    out = [prefix]
    for key, value in mapping.items():
        if isinstance(value, dict) and key not in ("sim_config", "sensor_configs"):
            out += _mappings(value, prefix + (key,))
    return out


def _with(settings: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    out = copy.deepcopy(settings)
    inner = out
    for key in path[:-1]:
        inner = inner.setdefault(key, {})
    inner[path[-1]] = value
    return out


def _wrong_type(value: Any) -> Any:
    """A value of a type that a key holding ``value`` does not take, as a YAML file or --set could give it."""
    if isinstance(value, bool):
        return "yes"
    if isinstance(value, (int, float)):
        return "abc"
    if isinstance(value, str):
        return [1, 2]
    return "abc"  # a list or a mapping


def _refused(env_id: str, settings: dict[str, Any], source: str, dotted: str) -> str:
    with pytest.raises(ConfigError) as info:
        ExperimentConfig.from_mapping(env_id, settings, source=source)
    message = str(info.value)
    assert message.startswith(f"{source}: "), message
    assert dotted in message, message
    return message


#: what the test tried, by fault kind, over all shipped configs (read by the last test)
TRIED: dict[str, int] = {"wrong type": 0, "out of range": 0, "unknown name": 0, "unknown choice": 0}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_every_key_of_a_shipped_config_refuses_a_wrong_value(path: Path) -> None:
    env_id, settings = read_settings(path)
    source = str(path)
    ExperimentConfig.from_mapping(env_id, settings, source=source)
    leaves = [(p, v) for p, v in _leaves(settings) if v is not None]
    assert leaves
    for key_path, value in leaves:
        dotted = ".".join(key_path)
        _refused(env_id, _with(settings, key_path, _wrong_type(value)), source, dotted)
        TRIED["wrong type"] += 1
        bound = BOUNDS.get(key_path[-1])
        if bound is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            below = bound.low - 1 if math.isfinite(bound.low) else bound.high + 1
            bad = int(below) if isinstance(value, int) else float(below)
            _refused(env_id, _with(settings, key_path, bad), source, dotted)
            TRIED["out of range"] += 1
        if isinstance(value, str) and key_path[-1] in _NAMED:
            message = _refused(env_id, _with(settings, key_path, "no_such_name"), source, dotted)
            assert "expected one of" in message, message
            TRIED["unknown choice"] += 1
    for where in _mappings(settings):
        key_path = where + ("no_such_key",)
        _refused(env_id, _with(settings, key_path, 1), source, ".".join(key_path))
        TRIED["unknown name"] += 1


#: the str settings with a fixed set of names, in the shipped configs
_NAMED = {"source", "obs_mode", "sampling", "point_origin", "robot", "split", "disc_reward_form", "unit", "head",
          "vec_env", "method", "algo", "policy", "loss", "weighting", "nan_policy", "self_imitation_actions"}


def test_the_count_of_what_was_tried() -> None:
    """Runs after the configs' test in the same file (pytest keeps a file's order); with -k it may see none."""
    if not TRIED["wrong type"]:
        pytest.skip("the configs' test did not run in this process")
    print("settings tried:", TRIED)
    assert TRIED["wrong type"] > 200 and TRIED["out of range"] > 50 and TRIED["unknown name"] > 50
    assert TRIED["unknown choice"] > 20


# --- Optuna search spaces ------------------------------------------------------------------

def test_a_search_space_is_checked_before_any_trial() -> None:
    import optuna

    from sb3_gasil.experiments.tuning import check_search_space, make_objective, search_space

    config = ExperimentConfig.from_yaml(next(p for p in CONFIGS if p.name == "fastdrawer.yml")).with_method("V")
    assert check_search_space(config, search_space(config, 10_000)) > 10  # the shipped spaces pass

    def bad(trial: optuna.Trial) -> dict[str, Any]:
        return {"batch_size": trial.suggest_categorical("batch_size", [64, "big"]),
                "gamma": trial.suggest_float("gamma", 0.9, 0.99)}

    with pytest.raises(ConfigError, match=r"search space: .*batch_size='big'.*: .*hyperparams.batch_size: expected int"):
        make_objective(config, demos=None, sampler=bad)

    def out_of_range(trial: optuna.Trial) -> dict[str, Any]:
        return {"tau": trial.suggest_float("tau", 0.0, 0.1)}

    with pytest.raises(ConfigError, match=r"search space: tau=0.0: .*tau: expected a number in \(0, 1\]"):
        check_search_space(config, out_of_range)
