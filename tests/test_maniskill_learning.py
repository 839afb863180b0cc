"""GAILSAC with the point-cloud policy on the SAPIEN tasks: a miniature by default, a short run in the slow tier.

On the fixed Panda(s) (``robot="panda_fixed"``), whose experts' cases and the documented figures (docs/results/sapien.md) these are; the mobile
robots are run through their zoo configs (test_zoo)."""

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC
from sb3_gasil.data.demos import record_expert_demos
from sb3_gasil.envs.maniskill import TASK_IDS, make_env
from sb3_gasil.experiments.evaluation import evaluate_success, model_policy, random_policy

from .conftest import TINY_DISC, TINY_EXTRACTOR

pytestmark = pytest.mark.maniskill
FIXED = dict(robot="panda_fixed")


def _model(task: str, n_points: int, n_envs: int, demos_per_instance: int, instances: list[int], **kw) -> GAILSAC:
    demo_env = make_env(task, source="mesh", n_points=n_points, instance_ids=instances, **FIXED)
    demos = record_expert_demos(demo_env, demos_per_instance, seed=0, instance_ids=instances)
    demo_env.close()
    assert len(demos) == demos_per_instance * len(instances), "the expert solved every demo episode"
    venv = DummyVecEnv([lambda: make_env(task, source="mesh", n_points=n_points, instance_ids=instances, **FIXED)
                        for _ in range(n_envs)])
    venv.seed(0)
    return GAILSAC("PointCloudPolicy", venv, expert_demos=demos, seed=0, **kw)


@pytest.mark.parametrize("task", TASK_IDS)
def test_gailsac_point_cloud_learn_in_miniature(task):
    model = _model(task, n_points=64, n_envs=1, demos_per_instance=1, instances=[0, 1],
                   policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32]), disc_kwargs=TINY_DISC,
                   learning_starts=60, batch_size=32, disc_batch_size=32, buffer_size=1000, expert_buffer_size=1000,
                   gradient_steps=1)
    model.learn(120)
    assert model.num_timesteps >= 120
    assert model.adversary.disc_updates_done > 0
    obs = model.env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,) + model.action_space.shape and np.all(np.abs(action) <= 1)
    batch = model.replay_buffer.sample(16, env=model._vec_normalize_env)
    assert np.all(np.isfinite(batch.rewards.numpy()))


@pytest.mark.slow
@pytest.mark.parametrize("task", TASK_IDS)
def test_gailsac_point_cloud_short_run_on_each_task(task):
    """4000 env steps on 4 training instances: the discriminator learns to tell the expert apart, and nothing breaks.

    This budget is far too small for the policy to solve the task on this CPU (~20 env steps/s with
    learning); held-out success is measured and printed next to a random policy's, not asserted.
    """
    instances = [0, 1, 2, 3]
    model = _model(task, n_points=128, n_envs=2, demos_per_instance=3, instances=instances,
                   policy_kwargs=dict(features_extractor_kwargs=dict(width=32), net_arch=[64, 64]),
                   disc_kwargs=dict(width=32), learning_starts=500, batch_size=128, disc_batch_size=128,
                   buffer_size=20_000, expert_buffer_size=20_000, gradient_steps=1, disc_train_freq=4)
    model.learn(4000)
    stats = {k: v for k, v in model.logger.name_to_value.items() if k.startswith("disc/")}
    last = model.adversary.train(model.num_timesteps) if len(model.adversary.generated_buffer) else stats
    assert last["disc/acc_expert"] > 0.6 and last["disc/acc_generated"] > 0.6, last
    ev = make_env(task, source="mesh", n_points=128, split="heldout", **FIXED)
    ids = ev.unwrapped.instance_ids("heldout")[:5]
    learned = np.mean(list(evaluate_success(model_policy(model), ev, ids, 1).values()))
    rand = np.mean(list(evaluate_success(random_policy(ev.action_space, 0), ev, ids, 1).values()))
    print(f"{task}: held-out success after 4000 steps {learned:.2f}, random {rand:.2f}")
    ev.close()
