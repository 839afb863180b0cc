"""benchmarks.studies.policy_sensitivity and benchmarks.studies.handle_probe in miniature, on the SAPIEN drawer (fixed Panda)."""

import json

import pytest

from benchmarks.studies import handle_probe, policy_sensitivity
from tests.helpers import config_path

pytestmark = pytest.mark.maniskill


def _untrained_bc_run(tmp_path, config_name):
    """A run directory as benchmarks.studies.paper_regime leaves it, of an untrained BC policy on ``config_name``."""
    from sb3_gasil.experiments.zoo import ExperimentConfig

    config = config_path(config_name)
    exp = ExperimentConfig.from_yaml(config).replace(algo="bc", n_envs=1)
    model = exp.build_model(0, None, verbose=0)
    run_dir = tmp_path / config_name
    run_dir.mkdir()
    model.save(run_dir / "model.zip")
    (run_dir / "result.json").write_text(json.dumps({"method": "BC", "config": str(config), "seed": 0}))
    return run_dir


def test_policy_sensitivity_asks_the_expert_and_the_policy_about_a_moved_handle(tmp_path):
    runs = [_untrained_bc_run(tmp_path, name) for name in ("opencabinetdrawer_balanced.yml",
                                                            "opencabinetdrawer_no_velocities.yml")]
    out = tmp_path / "sens"
    policy_sensitivity.main(["--run-dir", *map(str, runs), "--instances", "1", "--out", str(out)])
    with_velocities, without = json.loads(out.with_suffix(".json").read_text())
    for row in (with_velocities, without):
        assert row["point_cloud"] and row["frames"] > 5
        assert row["expert_change"] > 0.01, "the expert follows a moved handle"
        assert row["policy_change"] >= 0 and row["gain"] == row["gain"]
    assert with_velocities["still_change"] > 0 and without["still_change"] is None
    assert "no velocities" in out.with_suffix(".md").read_text()


def test_handle_probe_learns_the_offset_from_points_and_from_state(tmp_path):
    out = tmp_path / "probe"
    handle_probe.main(["--config", str(config_path("opencabinetdrawer_balanced.yml")), "--instances", "5",
                       "--updates", "30", "--out", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [r["inputs"] for r in rows] == ["both", "state", "points"]
    for r in rows:
        assert r["frames"] > 100 and [c["updates"] for c in r["curve"]] == [30]
        assert 0 < r["curve"][0]["unseen_rmse_cm"] < 100
    assert "unseen cabinets" in out.with_suffix(".md").read_text()
