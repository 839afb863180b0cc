import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC
from sb3_gasil.common.compiled import (
    check_can_compile,
    compile_in_place,
    discriminator_modules,
    is_compiled,
    policy_modules,
)

from .conftest import SMALL_CLOUD, SMALL_STATE, TINY_DISC, TINY_EXTRACTOR, make_env

FAST = dict(learning_starts=40, batch_size=16, disc_batch_size=16, buffer_size=1000, expert_buffer_size=1000, seed=0)


def _state_model(demos, **kw):
    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE)] * 2)
    return GAILSAC("MlpPolicy", venv, expert_demos=demos, policy_kwargs=dict(net_arch=[16]), **{**FAST, **kw})


def test_compile_in_place_keeps_modules_parameters_and_state_dict_keys():
    net = th.nn.Sequential(th.nn.Linear(3, 4), th.nn.ReLU(), th.nn.Linear(4, 1))
    keys, params = list(net.state_dict()), [id(p) for p in net.parameters()]
    compile_in_place([net])
    assert is_compiled(net) and list(net.state_dict()) == keys and [id(p) for p in net.parameters()] == params


def test_compile_true_compiles_the_update_networks_and_saves_plain_state_dicts(state_demos, cloud_demos):
    eager, compiled = _state_model(state_demos), _state_model(state_demos, compile=True)
    assert not any(is_compiled(m) for m in policy_modules(eager.policy))
    assert all(is_compiled(m) for m in policy_modules(compiled.policy) + discriminator_modules(compiled.discriminator))
    assert list(compiled.policy.state_dict()) == list(eager.policy.state_dict())
    assert list(compiled.discriminator.state_dict()) == list(eager.discriminator.state_dict())
    cloud = GAILSAC("PointCloudPolicy", DummyVecEnv([lambda: make_env(**SMALL_CLOUD)]), expert_demos=cloud_demos,
                    policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[16]), disc_kwargs=TINY_DISC,
                    compile=True, **FAST)
    assert [type(m).__name__ for m in discriminator_modules(cloud.discriminator)] == ["PointCloudBackbone", "MaxPoolHead",
                                                                                     "Sequential"]
    # a discriminator rebuilt with new demos is compiled too
    cloud.set_expert_demos(cloud_demos)
    assert all(is_compiled(m) for m in discriminator_modules(cloud.discriminator))


def test_compile_boundary_errors(state_demos, monkeypatch):
    with pytest.raises(TypeError, match="compile: expected bool, got 'yes'"):
        _state_model(state_demos, compile="yes")
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CXX", raising=False)
    with pytest.raises(RuntimeError, match="expected a C\\+\\+ compiler"):
        check_can_compile(th.device("cpu"))
    with pytest.raises(RuntimeError, match="compile=True"):
        _state_model(state_demos, compile=True)
    check_can_compile(th.device("cuda"))  # TorchInductor's GPU kernels need no C++ compiler on PATH
    _state_model(state_demos)  # compile=False needs none


@pytest.mark.slow  # compiling its graphs took 34 s on the 2 loaded CPU cores (9 s with Inductor's cache warm)
def test_compiled_model_trains_saves_and_loads(tmp_path, state_demos):
    model = _state_model(state_demos, compile=True)
    model.learn(60)
    assert model._n_updates > 0 and model.adversary.disc_updates_done > 0
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=model.get_env(), expert_demos=state_demos)
    assert loaded.compile and all(is_compiled(m) for m in policy_modules(loaded.policy))
    obs = model.get_env().reset()
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0],
                               atol=1e-6)
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[name]), name
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == model.num_timesteps + 20
