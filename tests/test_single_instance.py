"""A task without a category of instances, made through sb3_gasil.envs.make, is a category of one instance, 0."""

import pytest

from sb3_gasil.envs import SingleInstance, has_instances, make


def test_a_gymnasium_task_is_one_instance_in_every_split():
    assert not has_instances("Pendulum-v1") and has_instances("GASIL-FastDrawer-v0")
    env = make("Pendulum-v1", split="heldout")  # the split means nothing to one task: accepted and dropped
    assert isinstance(env, SingleInstance)
    for split in ("train", "heldout", "all"):
        assert env.get_wrapper_attr("instance_ids")(split) == [0]
    with pytest.raises(ValueError, match="split: expected one of"):
        env.get_wrapper_attr("instance_ids")("test")
    _, info = env.reset(seed=0, options={"instance_id": 0})
    assert info["instance_id"] == 0
    *_, info = env.step(env.action_space.sample())
    assert info["instance_id"] == 0
    with pytest.raises(ValueError, match=r"instance_id: expected 0 \(the only instance of a single-instance task\), got 3"):
        env.reset(options={"instance_id": 3})


def test_a_category_is_not_wrapped():
    env = make("GASIL-FastDrawer-v0", obs_mode="state", split="heldout", n_train=3, n_heldout=1)
    assert not isinstance(env, SingleInstance) and env.get_wrapper_attr("instance_ids")("heldout") == [3]


def test_the_demos_command_points_a_single_task_to_another_recorder(tmp_path):
    from sb3_gasil.experiments.cli import main

    with pytest.raises(SystemExit, match="Pendulum-v1 has no scripted expert of this project"):
        main(["demos", "--env", "Pendulum-v1", "--out", str(tmp_path / "x.h5")])
