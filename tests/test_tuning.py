import optuna
import pytest

from sb3_gasil.experiments.cli import main
from sb3_gasil.experiments.tuning import TrialEvalCallback, make_objective, sample_adversarial_params
from sb3_gasil.experiments.zoo import ExperimentConfig

from .conftest import SMALL_STATE

CFG = ExperimentConfig.from_mapping("GASIL-FastDrawer-v0", {
    "env_kwargs": SMALL_STATE,
    "n_envs": 2,
    "method": "IV",
    "policy": "MlpPolicy",
    "hyperparams": dict(learning_starts=60, batch_size=16, disc_batch_size=16, buffer_size=1000),
})


def test_objective_reports_and_can_be_pruned(state_demos):
    objective = make_objective(CFG, state_demos, n_timesteps=160, eval_freq=80)
    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.ThresholdPruner(lower=2.0))
    study.optimize(objective, n_trials=2)
    assert all(t.state == optuna.trial.TrialState.PRUNED for t in study.trials)
    assert all(len(t.intermediate_values) == 1 for t in study.trials)
    study = optuna.create_study(direction="maximize")
    study.optimize(objective, n_trials=1)
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.COMPLETE and 0.0 <= trial.value <= 1.0
    assert set(trial.params) == {"disc_learning_rate", "n_disc_updates", "disc_train_freq", "disc_reward_form",
                                 "slot_capacity"}  # method IV: CLIB


def test_search_space_is_valid():
    trial = optuna.trial.FixedTrial(
        {"disc_learning_rate": 1e-4, "n_disc_updates": 3, "disc_train_freq": 8, "disc_reward_form": "logit"}
    )
    assert sample_adversarial_params(trial)["disc_train_freq"] == 8
    assert TrialEvalCallback  # exported for custom objectives


def test_tune_subcommand_with_sqlite_storage(tmp_path):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(
        "GASIL-FastDrawer-v0:\n"
        "  env_kwargs: {obs_mode: state, n_train: 2, n_heldout: 1}\n"
        "  n_envs: 2\n  n_timesteps: 100\n  policy: MlpPolicy\n  method: I\n"
        "  demos: {episodes_per_instance: 1}\n"
        "  hyperparams: {learning_starts: 60, batch_size: 16, disc_batch_size: 16, buffer_size: 500}\n"
    )
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    assert main(["tune", "--config", str(cfg), "--trials", "1", "--eval-freq", "1000", "--storage", storage]) == 0
    study = optuna.load_study(study_name="sb3-gasil", storage=storage)
    assert len(study.trials) == 1
    with pytest.raises(SystemExit):
        main(["tune", "--config", str(cfg), "--method", "VI"])


def test_search_space_follows_the_method():
    from sb3_gasil.experiments.tuning import search_space

    fixed = {"disc_learning_rate": 1e-4, "n_disc_updates": 3, "disc_train_freq": 8, "disc_reward_form": "logit",
             "slot_capacity": 6000, "schedule_stable_share": 0.25, "schedule_growth_share": 0.5}
    v = search_space(CFG.with_method("V"), budget=1000)(optuna.trial.FixedTrial(fixed))
    assert v["slot_capacity"] == 6000
    assert v["progressive_schedule"] == {"unit": "env_steps", "stable_steps": 250, "growth_steps": 500}
    one = search_space(CFG.with_method("I"), budget=1000)(optuna.trial.FixedTrial(fixed))
    assert "slot_capacity" not in one and "progressive_schedule" not in one


def test_a_diverging_trial_is_pruned_not_crashed(state_demos, monkeypatch):
    import torch as th

    from sb3_gasil.adversarial.discriminator import Discriminator

    real = Discriminator.reward

    def nan_reward(self, obs, actions, form):
        return real(self, obs, actions, form) * th.nan

    monkeypatch.setattr(Discriminator, "reward", nan_reward)
    objective = make_objective(CFG, state_demos, n_timesteps=120, eval_freq=1000)
    study = optuna.create_study(direction="maximize")
    study.optimize(objective, n_trials=1)
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert "relabelled reward" in trial.user_attrs["diverged"]


@pytest.mark.parametrize("algo", ["sacfd", "bc"])
def test_the_baselines_are_swept_over_their_own_settings(algo, state_demos):
    config = CFG.replace(algo=algo, sacfd={"demo_ratio": 0.5}, bc={"n_updates": 60})
    objective = make_objective(config, state_demos, n_timesteps=120, eval_freq=60)
    study = optuna.create_study(direction="maximize")
    study.optimize(objective, n_trials=1)
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.COMPLETE and len(trial.intermediate_values) == 2
    expected = {"sacfd": {"demo_ratio", "ent_coef", "gradient_steps", "learning_rate"},
                "bc": {"learning_rate", "batch_size", "weight_decay"}}[algo]
    assert set(trial.params) == expected
    from sb3_gasil.experiments.tuning import trial_config

    model = trial_config(config, trial).build_model(seed=0, demos=state_demos, verbose=0)
    if algo == "sacfd":  # the sampled share wins over the config's sacfd block
        assert model.demo_ratio == pytest.approx(trial.params["demo_ratio"])
        assert model.gradient_steps == trial.params["gradient_steps"]
    else:
        assert model.batch_size == trial.params["batch_size"]
        assert model.weight_decay == trial.params["weight_decay"]
