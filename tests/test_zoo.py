"""ExperimentConfig: one validated config builds the envs, demos and model for every entry point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from sb3_gasil.experiments.zoo import ConfigError, ExperimentConfig
from tests.helpers import SHIPPED_CONFIGS, config_path

ROOT = Path(__file__).resolve().parent.parent
TINY = {
    "env_kwargs": {"obs_mode": "state", "n_train": 3, "n_heldout": 1},
    "n_envs": 2, "n_timesteps": 100, "policy": "MlpPolicy", "method": "IV",
    "demos": {"episodes_per_instance": 1},
    "hyperparams": {"learning_starts": 50, "batch_size": 16, "disc_batch_size": 16, "buffer_size": 1000},
}


def _write(tmp_path: Path, settings: dict, env_id: str = "GASIL-FastDrawer-v0") -> Path:
    path = tmp_path / "cfg.yml"
    path.write_text(yaml.safe_dump({env_id: settings}))
    return path


@pytest.mark.parametrize("change, message", [
    ({"n_envz": 2}, r"unknown keys \['n_envz'\] under GASIL-FastDrawer-v0"),
    ({"n_envs": 0}, r"GASIL-FastDrawer-v0.n_envs: expected a positive integer, got 0"),
    ({"n_timesteps": "lots"}, r"GASIL-FastDrawer-v0.n_timesteps: expected a positive integer, got 'lots'"),
    ({"method": "VI"}, r"GASIL-FastDrawer-v0.method: expected one of"),
    ({"vec_env": "ray"}, r"GASIL-FastDrawer-v0.vec_env: expected one of \('dummy', 'subproc'\)"),
    ({"env_kwargs": [1, 2]}, r"GASIL-FastDrawer-v0.env_kwargs: expected a mapping, got list"),
    ({"demos": {"episodes": 3}}, r"GASIL-FastDrawer-v0.demos.episodes: unknown key"),
    ({"eval": {"episodes_per_instance": -1}}, r"eval.episodes_per_instance: expected a positive integer, got -1"),
    ({"eval": {"min_episodes": 0}}, r"eval.min_episodes: expected a positive integer, got 0"),
    ({"demos": {"execution_noise": -0.1}}, r"demos.execution_noise: expected a standard deviation >= 0"),
    ({"demos": {"execution_noise": [0.1, "x"]}}, r"demos.execution_noise: expected a standard deviation >= 0"),
    ({"hyperparams": {"n_disc_updatez": 3}}, r"hyperparams.n_disc_updatez: not an argument of GAILSAC"),
    ({"hyperparams": {"learning_rate": "lin_x"}}, r"hyperparams.learning_rate: expected a number > 0 or 'lin_<number>'"),
    ({"bc": {"learning_rate": -1.0}}, r"bc.learning_rate: expected a number > 0 or 'lin_<number>'"),
    ({"hyperparams": {"self_imitation": True}}, r"hyperparams.self_imitation: is set by `method`"),
    ({"method": "I", "hyperparams": {"progressive_schedule": {"stable_steps": 5}}},
     r"hyperparams.progressive_schedule: method I has no progressive discriminator"),
    ({"method": "V", "hyperparams": {"disc_kwargs": {"progressive": False}}},
     r"hyperparams.disc_kwargs.progressive: is set by `method`"),
])
def test_bad_settings_name_the_file_and_the_key(tmp_path, change, message):
    path = _write(tmp_path, {**TINY, **change})
    with pytest.raises(ConfigError, match=message) as err:
        ExperimentConfig.from_yaml(path)
    assert str(path) in str(err.value)
    assert isinstance(err.value, ValueError), "a library error, not a SystemExit (Optuna trials and tests catch it)"


def test_file_level_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read it"):
        ExperimentConfig.from_yaml(tmp_path / "missing.yml")
    (tmp_path / "two.yml").write_text("a: {}\nb: {}\n")
    with pytest.raises(ConfigError, match="expected exactly one top-level key"):
        ExperimentConfig.from_yaml(tmp_path / "two.yml")
    (tmp_path / "bad.yml").write_text("a: [\n")
    with pytest.raises(ConfigError, match="expected YAML"):
        ExperimentConfig.from_yaml(tmp_path / "bad.yml")


@pytest.mark.parametrize("path", SHIPPED_CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_is_valid_for_every_method(path):
    config = ExperimentConfig.from_yaml(path)
    for method in ("I", "II", "III", "IV", "V"):
        variant = config.with_method(method)
        assert variant.method == method
        assert ("progressive_schedule" in variant.hyperparams) <= (method in ("II", "V"))


def test_one_config_builds_envs_demos_model_and_run_files(tmp_path):
    config = ExperimentConfig.from_mapping("GASIL-FastDrawer-v0", TINY, source="tiny")
    heldout = config.make_env("heldout")
    assert heldout.unwrapped.split == "heldout" and heldout.unwrapped.obs_mode == "state"
    demos = config.record_demos(seed=0)
    assert len(demos) == 3
    model = config.build_model(seed=0, demos=demos, verbose=0)
    assert model.instance_balanced and model.self_imitation and model.n_envs == 2
    info = config.write_run_files(tmp_path, seed=0, timesteps=config.budget)
    again = ExperimentConfig.from_yaml(tmp_path / "config.yml")
    assert again == config, "the resolved config reads back as the same experiment"
    assert json.loads((tmp_path / "run.json").read_text()) == info and info["method"] == "IV"
    assert config.replace(algo="bc", bc={"n_updates": 7}).budget == 7
    assert config.with_hyperparams(n_disc_updates=2).hyperparams["n_disc_updates"] == 2


@pytest.mark.maniskill
@pytest.mark.parametrize("name, instance, action_dim", [("opencabinetdrawer_mobile.yml", 3, 12),
                                                       ("pushchair_mobile.yml", 0, 11)])
def test_the_mobile_configs_learn_a_few_steps_on_their_robots(name, instance, action_dim):
    """Method I on the mobile robots as shipped, sized down (test_cli runs them through ``sb3-gasil train``)."""
    from sb3_gasil.data.demos import record_expert_demos

    shipped = ExperimentConfig.from_yaml(config_path(name)).with_method("I")
    assert shipped.env_kwargs["robot"] == "mobile"
    config = shipped.replace(n_envs=1).with_hyperparams(learning_starts=60, batch_size=16, disc_batch_size=16,
                                                        buffer_size=1000, disc_train_freq=[1, "episode"])
    demos = record_expert_demos(config.make_env(), 1, instance_ids=[instance])
    assert len(demos) == 1 and demos.trajectories[0].actions.shape[1] == action_dim
    model = config.build_model(seed=0, demos=demos, verbose=0)
    model.learn(120)
    assert model.num_timesteps >= 120 and model.action_space.shape == (action_dim,) and model._n_updates > 0


POINTCLOUD_PROFILES = ("fastdrawer_pointcloud.yml", "opencabinetdrawer.yml", "opencabinetdrawer_balanced.yml",
                       "opencabinetdrawer_mobile_pointcloud.yml", "opencabinetdrawer_no_velocities.yml",
                       "opencabinetdrawer_noisy_demos.yml", "opencabinetdrawer_tcp.yml",
                       "opencabinetdrawer_tcp_no_velocities.yml", "pushchair_mobile.yml",
                       "opencabinetdoor_mobile_pointcloud.yml", "movebucket_mobile_pointcloud.yml")


def test_pointcloud_profiles_name_their_encoder_layout_and_bc_keeps_its_own():
    from sb3_gasil.policies.sac import layout_of
    from sb3_gasil.policies.torch_layers import PointCloudExtractor

    def layout(name):
        return layout_of(ExperimentConfig.from_yaml(config_path(name)).hyperparams["policy_kwargs"])

    # The CPU-sized point-cloud profiles share the critic's encoder and take the target Q on its online features;
    # paper.yml keeps the paper's per-point critic.
    for name in POINTCLOUD_PROFILES:
        assert layout(name) == "shared-online-next", name
    assert layout("paper.yml") == "separate"
    # BC has no critic to train that encoder: the zoo builds it with the actor's own extractor.
    base = ExperimentConfig.from_yaml(config_path("fastdrawer_pointcloud.yml"))
    bc = base.replace(algo="bc", n_envs=1).build_model(0, None, verbose=0)
    assert isinstance(bc.policy.actor.features_extractor, PointCloudExtractor)
    # A committed row made before the profile's default changed is pinned back by one dotted override, in today's
    # spelling or in the old one its run recorded (which warns).
    for key, value in (("policy_kwargs.encoder_layout", "shared"), ("policy_kwargs.target_q_on_online_encoder", False)):
        pinned = base.with_method("I").replace(n_envs=1).with_overrides(**{key: value})
        model = pinned.build_model(0, None, verbose=0)
        assert model.policy.encoder_layout == "shared" and not model.policy.target_q_on_online_encoder, key
        assert model.policy.critic_target.features_extractor._online is None


def test_a_dotted_override_sets_one_entry_of_a_mapping_and_keeps_the_rest(tmp_path):
    config = ExperimentConfig.from_yaml(_write(tmp_path, {**TINY, "hyperparams": {
        **TINY["hyperparams"], "policy_kwargs": {"net_arch": [32], "optimizer_kwargs": {"weight_decay": 1e-5}}}}))
    changed = config.with_overrides(**{"policy_kwargs.optimizer_kwargs.eps": 1e-6, "policy_kwargs.n_critics": 3})
    assert changed.hyperparams["policy_kwargs"] == {"net_arch": [32], "n_critics": 3,
                                                     "optimizer_kwargs": {"weight_decay": 1e-5, "eps": 1e-6}}
    assert config.hyperparams["policy_kwargs"] == {"net_arch": [32], "optimizer_kwargs": {"weight_decay": 1e-5}}
    # Plain keys first, dotted ones over them, whatever their order; a missing mapping is made.
    both = config.with_overrides(**{"policy_kwargs.n_critics": 3, "policy_kwargs": {"net_arch": [8]}})
    assert both.hyperparams["policy_kwargs"] == {"net_arch": [8], "n_critics": 3}
    assert both.with_method("I").build_model(0, None, verbose=0).policy.net_arch == [8]
    assert config.with_overrides(**{"disc_kwargs.mlp_hidden": [16]}).hyperparams["disc_kwargs"] == {"mlp_hidden": [16]}
    with pytest.raises(ConfigError, match=r"cfg.yml: GASIL-FastDrawer-v0.hyperparams.policy_kwargs.net_arch: is \[32\], "
                                          r"not a mapping: cannot set policy_kwargs.net_arch.x inside it"):
        config.with_overrides(**{"policy_kwargs.net_arch.x": 1})
    with pytest.raises(ConfigError, match=r"hyperparams.policy_kwargs..x: expected a dotted key with no empty part"):
        config.with_overrides(**{"policy_kwargs..x": 1})
    with pytest.raises(ConfigError, match=r"hyperparams.n_disc_updatez: not an argument of GAILSAC"):
        config.with_overrides(**{"n_disc_updatez.x": 1})
    # SACfD's own keys go to its block, dotted or not.
    sacfd = config.replace(algo="sacfd", sacfd={"demo_ratio": 0.5})
    with pytest.raises(ConfigError, match=r"sacfd.demo_ratio: is 0.5, not a mapping"):
        sacfd.with_overrides(**{"demo_ratio.x": 2.0})


def test_a_dotted_override_that_names_a_block_sets_that_block(tmp_path):
    config = ExperimentConfig.from_yaml(_write(tmp_path, {**TINY, "demos": {"episodes_per_instance": 2}}))
    changed = config.with_overrides(**{"demos.execution_noise": [0.1, 0.0], "env_kwargs.n_train": 2,
                                       "bc.n_updates": 50, "hyperparams.gamma": 0.9, "eval.episodes_per_instance": 4})
    assert changed.demos == {"episodes_per_instance": 2, "execution_noise": [0.1, 0.0]}
    assert changed.env_kwargs == {**config.env_kwargs, "n_train": 2} != config.env_kwargs
    assert changed.bc == {**config.bc, "n_updates": 50} and changed.hyperparams["gamma"] == 0.9
    assert changed.eval["episodes_per_instance"] == 4 and "demos" not in changed.hyperparams
    # Each block's own checks still apply.
    with pytest.raises(ConfigError, match=r"demos.execution_noise: expected a standard deviation >= 0"):
        config.with_overrides(**{"demos.execution_noise": -1.0})
    with pytest.raises(ConfigError, match=r"demos.episodes: unknown key"):
        config.with_overrides(**{"demos.episodes": 3})
    with pytest.raises(ConfigError, match=r"demos..x: expected a dotted key with no empty part"):
        config.with_overrides(**{"demos..x": 3})


def test_overrides_go_where_the_algorithm_reads_them(tmp_path, state_demos):
    """hyperparams' bc_term is GAILSAC's; SACfD's term is set in its own block, where --set puts it."""
    config = ExperimentConfig.from_yaml(_write(tmp_path, {**TINY, "algo": "sacfd", "hyperparams": {
        **TINY["hyperparams"], "bc_term": {"coef": 300.0}}}))
    assert config.build_model(0, state_demos, verbose=0).bc_hook is None, "GAILSAC's bc_term is not SACfD's"
    tuned = config.with_overrides(**{"bc_term.coef": 30.0, "demo_ratio": 0.25, "gamma": 0.9})
    assert tuned.sacfd == {"bc_term": {"coef": 30.0}, "demo_ratio": 0.25} and tuned.hyperparams["gamma"] == 0.9
    model = tuned.build_model(0, state_demos, verbose=0)
    assert model.bc_term.coef == 30.0 and model.bc_hook is not None and model.demo_ratio == 0.25
    gail = ExperimentConfig.from_yaml(_write(tmp_path, TINY)).with_overrides(**{"bc_term.coef": 30.0})
    assert gail.hyperparams["bc_term"] == {"coef": 30.0} and "bc_term" not in gail.sacfd
    # The former flat names (a committed study's overrides) set the same entries, with a warning.
    with pytest.warns(DeprecationWarning, match=r"overrides \['bc_coef'\] are deprecated"):
        assert config.with_overrides(bc_coef=30.0).sacfd == {"bc_term": {"coef": 30.0}}
    with pytest.warns(DeprecationWarning, match=r"cfg.yml: hyperparams: \['bc_coef'\] are deprecated"):
        flat = ExperimentConfig.from_yaml(_write(tmp_path, {**TINY, "hyperparams": {**TINY["hyperparams"], "bc_coef": 3}}))
    assert flat.hyperparams["bc_term"] == {"coef": 3} and "bc_coef" not in flat.hyperparams
    with pytest.raises(ConfigError, match=r"hyperparams.bc_term.cof: unknown setting"):
        ExperimentConfig.from_yaml(_write(tmp_path, {**TINY, "hyperparams": {**TINY["hyperparams"], "bc_term": {"cof": 3}}}))
    with pytest.raises(ConfigError, match=r"sacfd.bc_term.loss: expected one of"):
        config.with_overrides(**{"bc_term.loss": "l1"})


def test_a_lin_learning_rate_decays_to_zero_over_training_in_every_algorithm(state_demos):
    config = ExperimentConfig.from_mapping("GASIL-FastDrawer-v0", {**TINY, "hyperparams": {
        **TINY["hyperparams"], "learning_rate": "lin_1e-3"}}, source="tiny")
    for algo in ("gailsac", "sacfd", "bc"):
        model = config.replace(algo=algo).build_model(seed=0, demos=state_demos, verbose=0)
        assert [model.lr_schedule(p) for p in (1.0, 0.5, 0.0)] == pytest.approx([1e-3, 5e-4, 0.0]), algo
    bc = config.replace(algo="bc", bc={"learning_rate": "lin_2e-3"}).build_model(seed=0, demos=state_demos, verbose=0)
    assert bc.lr_schedule(0.5) == pytest.approx(1e-3), "the bc block's own rate wins"


def test_every_shipped_config_resolves_to_the_settings_it_had_before_the_overlays():
    """Seven configs became overlays (``base:``) of the file they copied; each config of that time still exists and
    gives the same settings (the former flat ``bc_*`` keys of the recorded ones read as the library reads them
    today, in ``bc_term``). Configs added since have no recorded settings to keep."""
    before = json.loads((ROOT / "tests" / "data" / "zoo_configs_before_overlays.json").read_text())
    for name, recorded in before.items():
        want = {env_id: ExperimentConfig.from_mapping(env_id, settings, source=name).to_dict()[env_id]
                for env_id, settings in recorded.items()}
        assert ExperimentConfig.from_yaml(config_path(name)).to_dict() == want, name
    overlays = [p.name for p in SHIPPED_CONFIGS if "\nbase: " in "\n" + p.read_text()]
    assert len(overlays) >= 7, overlays


def test_an_overlay_merges_into_its_base_and_null_takes_a_key_out(tmp_path):
    (tmp_path / "base.yml").write_text(yaml.safe_dump({"GASIL-FastDrawer-v0": {
        **TINY, "env_kwargs": {"obs_mode": "state", "n_train": 4}, "hyperparams": {**TINY["hyperparams"], "gamma": 0.9}}}))
    (tmp_path / "mid.yml").write_text("base: base.yml\nGASIL-FastDrawer-v0:\n  env_kwargs: {n_train: 3}\n  n_envs: 1\n")
    (tmp_path / "top.yml").write_text("base: mid.yml\nGASIL-FastDrawer-v0:\n  hyperparams: {gamma: null, tau: 0.01}\n")
    top = ExperimentConfig.from_yaml(tmp_path / "top.yml")
    assert top.env_kwargs == {"obs_mode": "state", "n_train": 3} and top.n_envs == 1
    assert "gamma" not in top.hyperparams and top.hyperparams["tau"] == 0.01
    assert "top.yml" in top.source and "base.yml" in top.source
    (tmp_path / "a.yml").write_text("base: b.yml\nGASIL-FastDrawer-v0: {}\n")
    (tmp_path / "b.yml").write_text("base: a.yml\nGASIL-FastDrawer-v0: {}\n")
    with pytest.raises(ConfigError, match="circle"):
        ExperimentConfig.from_yaml(tmp_path / "a.yml")
    (tmp_path / "lost.yml").write_text("base: nowhere.yml\nGASIL-FastDrawer-v0: {}\n")
    with pytest.raises(ConfigError, match=r"nowhere\.yml \(base of .*lost\.yml\): cannot read it"):
        ExperimentConfig.from_yaml(tmp_path / "lost.yml")
    (tmp_path / "bad.yml").write_text("base: base.yml\nGASIL-FastDrawer-v0:\n  hyperparams: {gamma: 2.0}\n")
    with pytest.raises(ConfigError, match=r"bad\.yml \(over .*base\.yml\).*gamma"):
        ExperimentConfig.from_yaml(tmp_path / "bad.yml")


def test_set_changes_the_algorithm_and_the_method_like_the_files_that_copied_a_config_for_it():
    regime = ExperimentConfig.from_yaml(config_path("fastdrawer_paper_regime.yml"))
    for algo in ("bc", "sacfd"):
        pinned = ExperimentConfig.from_yaml(config_path(f"fastdrawer_paper_regime_{algo}.yml"))
        assert regime.with_overrides(algo=algo, method="I").to_dict() == pinned.to_dict()
    # the block of the algorithm chosen in the same --set takes its own keys
    assert regime.with_overrides(algo="sacfd", demo_ratio=0.25).sacfd["demo_ratio"] == 0.25
    with pytest.raises(ConfigError, match="algo: expected one of"):
        regime.with_overrides(algo="ppo")


def test_building_a_model_leaves_the_config_as_it_was(state_demos):
    """SB3 writes into the policy_kwargs it is given (use_sde); the config hands out copies, so what a run records as
    its settings is what it was built from."""
    config = ExperimentConfig.from_mapping("GASIL-FastDrawer-v0", {**TINY, "hyperparams": {
        **TINY["hyperparams"], "policy_kwargs": {"net_arch": [32]}}}, source="tiny")
    before = json.loads(json.dumps(config.to_dict()))
    for algo in ("gailsac", "sacfd", "bc"):
        config.replace(algo=algo).build_model(seed=0, demos=state_demos, verbose=0)
        assert config.to_dict() == before, algo
