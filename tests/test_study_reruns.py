"""Every committed study run reruns from main: its config file and its overrides, resolved as the study resolves
them (``benchmarks.studies.paper_regime.run_settings``), give the settings its ``result.json`` recorded.

What is compared is the settings as they mean, not as they were spelled: the former flat ``bc_*`` keywords are
folded into ``bc_term`` and the former encoder booleans named as their ``encoder_layout``, both as the library
reads them today; ``policy_kwargs.use_sde: false`` is dropped (SB3 wrote it into the config's own mapping while the
model was built, before the config handed out copies). A run recorded before results kept their settings is
resolved too, so that its config and overrides still make a config at all. BC's ``n_updates`` may come from the
study's ``--bc-updates``, which the result records only in its settings: it is taken from there.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import pytest

from benchmarks.studies import paper_regime
from sb3_gasil.adversarial.bc_term import fold_flat_bc_args
from sb3_gasil.policies.sac import layout_of, with_encoder_layout

ROOT = Path(__file__).resolve().parent.parent
RUNS = sorted((ROOT / "benchmarks" / "results" / "runs").glob("*/*/result.json"))


def _meaning(settings: dict[str, Any]) -> dict[str, Any]:
    settings = json.loads(json.dumps(settings))
    for block in ("hyperparams", "sacfd"):
        values = settings.get(block)
        if values is None:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            values = fold_flat_bc_args(values)
        policy_kwargs = values.get("policy_kwargs")
        if policy_kwargs is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                policy_kwargs = with_encoder_layout(policy_kwargs, layout_of(policy_kwargs))
            if policy_kwargs.get("use_sde") is False:
                del policy_kwargs["use_sde"]
            values["policy_kwargs"] = policy_kwargs
        settings[block] = values
    return settings


def _rerun_settings(result: dict[str, Any]) -> dict[str, Any]:
    recorded = result.get("settings", {})
    bc_updates = recorded.get("bc", {}).get("n_updates") if result["method"] == "BC" else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        config = paper_regime.run_settings(str(paper_regime.config_file(result["config"])), result["method"], result["reward_form"],
                                           result.get("overrides", {}), bc_updates)
    return config.to_dict()[config.env_id]


def test_a_recorded_config_path_is_read_in_any_checkout(tmp_path) -> None:
    """Results record their config relative to the repository; older ones hold another checkout's absolute path,
    read from this one's zoo_configs/."""
    assert paper_regime.recorded_config(str(ROOT / "zoo_configs" / "fastdrawer.yml")) == "zoo_configs/fastdrawer.yml"
    assert paper_regime.config_file("zoo_configs/fastdrawer.yml") == ROOT / "zoo_configs" / "fastdrawer.yml"
    elsewhere = "/some/other/checkout/zoo_configs/fastdrawer.yml"
    assert paper_regime.config_file(elsewhere) == ROOT / "zoo_configs" / "fastdrawer.yml"
    moved = ROOT / "benchmarks" / "studies" / "configs" / "opencabinetdrawer_tcp.yml"
    assert paper_regime.config_file("zoo_configs/opencabinetdrawer_tcp.yml") == moved, "a study overlay, moved"
    with pytest.raises(FileNotFoundError, match="nowhere.yml: no such config file"):
        paper_regime.config_file("/some/other/checkout/zoo_configs/nowhere.yml")


def test_there_are_committed_runs_with_settings_to_check() -> None:
    with_settings = [p for p in RUNS if "settings" in json.loads(p.read_text())]
    assert len(RUNS) > 100 and len(with_settings) >= 20, (len(RUNS), len(with_settings))


@pytest.mark.parametrize("path", RUNS, ids=lambda p: f"{p.parent.parent.name}/{p.parent.name}")
def test_a_committed_run_resolves_to_its_recorded_settings(path: Path) -> None:
    result = json.loads(path.read_text())
    settings = _rerun_settings(result)
    if "settings" in result:
        want = _meaning(result["settings"])
        got = _meaning(settings)
        differ = sorted(k for k in set(got) | set(want) if got.get(k) != want.get(k))
        assert got == want, f"{path}: {differ} differ: {[(got.get(k), want.get(k)) for k in differ]}"


def test_the_comparison_sees_a_changed_setting() -> None:
    """A result whose recorded settings differ from what its config resolves to fails the check."""
    path = next(p for p in RUNS if "settings" in json.loads(p.read_text()))
    result = json.loads(path.read_text())
    changed = json.loads(json.dumps(result))
    changed["settings"]["hyperparams"]["gamma"] = 0.5
    assert _meaning(_rerun_settings(result)) == _meaning(result["settings"])
    assert _meaning(_rerun_settings(changed)) != _meaning(changed["settings"])
