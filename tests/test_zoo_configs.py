"""The shipped baseline configs: the BC and SACfD rows of the paper-regime tables, each trained through
``sb3-gasil train`` at a tiny size."""

import json
from pathlib import Path

import pytest
import yaml

from sb3_gasil.experiments.ablation import variant
from sb3_gasil.experiments.cli import main
from sb3_gasil.experiments.zoo import ExperimentConfig, read_settings
from tests.helpers import config_path

ROOT = Path(__file__).resolve().parent.parent
PAPER_REGIME = config_path("fastdrawer_paper_regime.yml")
BASELINES = {"bc": "BC", "sacfd": "SACfD"}


@pytest.mark.parametrize("algo", list(BASELINES))
def test_baseline_config_is_the_paper_regime_row(algo):
    """The file is what ``benchmarks.studies.paper_regime --methods BC / SACfD`` runs: the regime's config as its row."""
    shipped = ExperimentConfig.from_yaml(config_path(f"fastdrawer_paper_regime_{algo}.yml"))
    assert shipped.algo == algo
    assert shipped == variant(ExperimentConfig.from_yaml(PAPER_REGIME), BASELINES[algo])


@pytest.mark.parametrize("algo", list(BASELINES))
def test_baseline_config_trains_through_the_cli(tmp_path, algo):
    """Every setting of the shipped file, shrunk: 3 + 1 instances, 1 demo each, 2 envs, small batches."""
    path = config_path(f"fastdrawer_paper_regime_{algo}.yml")
    env_id, settings = read_settings(path)
    settings["env_kwargs"].update(n_train=3, n_heldout=1)
    settings.update(n_envs=2, demos={"episodes_per_instance": 1}, eval={"episodes_per_instance": 1})
    settings["hyperparams"].update(learning_starts=60, batch_size=16, disc_batch_size=16, buffer_size=2000)
    settings["bc"] = {**settings["bc"], "n_updates": 50}
    tiny = tmp_path / path.name
    tiny.write_text(yaml.safe_dump({env_id: settings}))
    run = tmp_path / "run"
    budget = 50 if algo == "bc" else 200  # BC's budget is gradient updates, SACfD's env steps
    assert main(["train", "--config", str(tiny), "--total-timesteps", str(budget), "--eval-freq", str(budget),
                 "--out", str(run)]) == 0
    results = json.loads((run / "results.json").read_text())
    assert results["algo"] == algo and results["timesteps"] == budget and results["gradient_updates"] > 0
    assert 0.0 <= results["success_heldout"] <= 1.0 and (run / "model.zip").is_file()
    assert json.loads((run / "run.json").read_text())["algo"] == algo
