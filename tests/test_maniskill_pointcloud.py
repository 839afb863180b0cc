"""PointCloudObservationWrapper: the project's layout from cameras and from meshes, for SB3; the balanced draw
on every task, robot and source.

Checks that hold on any robot run on the tasks' default (the mobile robots); those whose sizes are the fixed
Panda's (state sizes, 7-D actions) pin ``robot="panda_fixed"``."""


import numpy as np
import pytest
import torch
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

from sb3_gasil.common.point_sampling import balanced_counts, mask_minimum
from sb3_gasil.common.spaces import PointCloudLayout
from sb3_gasil.envs import make
from sb3_gasil.envs.maniskill import TASK_IDS, make_env
from sb3_gasil.envs.maniskill.pointcloud import CameraSource, PointCloudObservationWrapper, draw_indices

pytestmark = pytest.mark.maniskill
FIXED = dict(robot="panda_fixed")
UNCONVENTIONAL = "ignore:Your observation .* has an unconventional shape"  # a custom extractor reads them


@pytest.mark.parametrize("source", ["mesh", "camera"])
def test_layout_and_non_empty_masks_from_both_sources(source):
    env = make_env("GASIL-OpenCabinetDrawer-v0", source=source, n_points=600, instance_ids=[3], **FIXED)
    obs, _ = env.reset(seed=0)
    assert PointCloudLayout.from_space(env.observation_space) == PointCloudLayout(600, 2, 25)
    assert obs["xyz"].dtype == np.float32 and obs["rgb"].dtype == np.uint8 and obs["mask"].dtype == np.uint8
    drawer, handle = obs["mask"][:, 0].astype(bool), obs["mask"][:, 1].astype(bool)
    assert drawer.sum() > 20 and handle.sum() > 0
    assert not np.any(drawer & handle), "the handle is its own link"
    # handle points lie around the handle's grasp centre; no point is below the floor
    centre = env.unwrapped.handle_grasp_point()[0].numpy()
    assert np.linalg.norm(obs["xyz"][handle] - centre, axis=1).max() < 0.2
    assert obs["xyz"][:, 2].min() > -0.01
    env.close()


@pytest.mark.parametrize("task", TASK_IDS)
def test_masks_are_non_empty_on_every_task(task):
    # The fixed Panda at 1200 points, the balanced draw (the default); with sampling="area" a thin cabinet handle
    # is missed in some frames (docs/pointcloud_sampling.md).
    env = make_env(task, source="mesh", n_points=1200, **FIXED)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        assert np.all(obs["mask"].sum(axis=0) > 0), f"{task}: an empty mask {obs['mask'].sum(axis=0)}"
    env.close()


def test_mesh_points_follow_the_moving_parts():
    env = make_env("GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=1200, instance_ids=[3], **FIXED)
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    before = obs["xyz"][obs["mask"][:, 1] == 1].mean(axis=0)
    qpos = base.cabinet.get_qpos()
    qpos[:, base.instances[0].target] = 0.2
    base.cabinet.set_qpos(qpos)
    obs, *_ = env.step(np.zeros(7, np.float32))
    after = obs["xyz"][obs["mask"][:, 1] == 1].mean(axis=0)
    moved = np.linalg.norm(after - before)
    assert 0.15 < moved < 0.25, moved
    env.close()


@pytest.mark.filterwarnings(UNCONVENTIONAL)
@pytest.mark.parametrize("task", TASK_IDS)
def test_check_env_passes_on_every_wrapped_task(task):
    env = make_env(task, source="mesh", n_points=128)
    check_env(env, warn=True)
    env.close()


@pytest.mark.filterwarnings(UNCONVENTIONAL)
@pytest.mark.parametrize("task", TASK_IDS)
def test_check_env_passes_with_the_camera_source(task):
    env = make_env(task, source="camera", n_points=128, camera_size=64)
    check_env(env, warn=True)
    env.close()


def test_subproc_vec_env_runs_tasks_in_several_processes():
    venv = make_vec_env(make, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                        env_kwargs=dict(env_id="GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=64, **FIXED))
    try:
        obs = venv.reset()
        assert obs["xyz"].shape == (2, 64, 3)
        for _ in range(3):
            obs, rewards, dones, infos = venv.step(np.zeros((2, 7), np.float32))
        assert rewards.shape == (2,) and {"instance_id", "success"} <= set(infos[0])
        assert len({p.pid for p in venv.processes}) == 2 and all(p.is_alive() for p in venv.processes)
    finally:
        venv.close()


def test_the_subsampling_draws_every_scene_at_once_and_is_seeded():
    gen = torch.Generator()
    for n_scenes in (1, 4):
        idx = draw_indices(n_scenes, 50, 20, gen.manual_seed(3))
        assert idx.shape == (n_scenes, 20) and idx.dtype == torch.int64 and 0 <= int(idx.min()) and int(idx.max()) < 50
        assert all(len(set(row.tolist())) == 20 for row in idx), "without replacement"
        np.testing.assert_array_equal(idx, draw_indices(n_scenes, 50, 20, gen.manual_seed(3)))
    assert len({tuple(row.tolist()) for row in idx}) == 4, "each scene its own draw"
    few = draw_indices(2, 5, 20, gen)
    assert few.shape == (2, 20) and int(few.max()) < 5, "with replacement when there are fewer candidates than N"


@pytest.mark.parametrize("task,robot", [("GASIL-OpenCabinetDrawer-v0", "panda_fixed"), ("GASIL-PushChair-v0", "mobile")])
def test_the_tcp_origin_moves_every_point_by_minus_the_tcp_and_keeps_the_masks(task, robot):
    frames = {}
    for origin in ("world", "tcp"):
        env = make_env(task, source="mesh", n_points=256, robot=robot, point_origin=origin)
        obs, _ = env.reset(seed=4)
        obs, *_ = env.step(env.action_space.sample() * 0 + 0.3)
        base = env.unwrapped
        links = base.tcp_links() if hasattr(base, "tcp_links") else [base.agent.tcp]
        tcp = np.mean([link.pose.p[0].numpy() for link in links], axis=0)
        assert len(links) == (2 if "Chair" in task else 1)
        frames[origin] = (obs, tcp)
        env.close()
    (world, tcp), (moved, tcp_again) = frames["world"], frames["tcp"]
    np.testing.assert_allclose(tcp, tcp_again, atol=1e-6)
    np.testing.assert_allclose(moved["xyz"], world["xyz"] - tcp, atol=1e-5)
    for key in ("mask", "rgb", "state"):
        np.testing.assert_array_equal(moved[key], world[key])


@pytest.mark.parametrize("task,robot,qvel", [("GASIL-OpenCabinetDrawer-v0", "panda_fixed", 9), ("GASIL-PushChair-v0", "mobile", 21)])
def test_without_velocities_the_state_is_the_same_less_the_joint_velocities(task, robot, qvel):
    states = {}
    for velocities in (True, False):
        env = make_env(task, source="mesh", n_points=64, robot=robot, robot_velocities=velocities)
        env.reset(seed=2)
        obs, *_ = env.step(env.action_space.sample() * 0 + 0.5)  # moving: the velocities are not zero
        states[velocities] = (obs["state"], env.observation_space["state"].shape, env.unwrapped.agent.robot.get_qvel()[0].numpy())
        env.close()
    (full, full_shape, qvel_now), (short, short_shape, _) = states[True], states[False]
    assert full_shape[0] - short_shape[0] == qvel == len(qvel_now) and short.shape == short_shape
    n_qpos = qvel  # every joint has one position and one velocity
    np.testing.assert_allclose(full[n_qpos : 2 * n_qpos], qvel_now, atol=1e-5)
    assert np.abs(qvel_now).max() > 1e-3
    np.testing.assert_allclose(short, np.concatenate([full[:n_qpos], full[2 * n_qpos :]]), atol=1e-5)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="source"):
        make_env("GASIL-OpenCabinetDrawer-v0", source="lidar")
    with pytest.raises(ValueError, match="origin.*'base'"):
        make_env("GASIL-OpenCabinetDrawer-v0", point_origin="base")
    import gymnasium as gym

    raw = gym.make("GASIL-OpenCabinetDrawer-v0", obs_mode="none", num_envs=1)
    with pytest.raises(ValueError, match="obs_mode='pointcloud'"):
        PointCloudObservationWrapper(raw, source="camera")
    raw.close()


def _partnet_assets_present(kind: str) -> bool:
    from mani_skill import ASSET_DIR

    meta = ASSET_DIR / "partnet_mobility" / "meta" / f"info_cabinet_{kind}_train.json"
    return meta.exists() and (ASSET_DIR / "partnet_mobility" / "dataset").exists()


@pytest.mark.parametrize("env_id,kind", [("OpenCabinetDrawer-v1", "drawer"), ("OpenCabinetDoor-v1", "door")])
def test_the_same_wrapper_runs_maniskill_own_cabinet_tasks(env_id, kind):
    if not _partnet_assets_present(kind):
        pytest.skip(f"{env_id} needs ManiSkill's PartNet-Mobility cabinet assets, which are not on this machine "
                    "(python -m mani_skill.utils.download_asset partnet_mobility_cabinet)")
    for source in ("mesh", "camera"):
        env = make_env(env_id, source=source, n_points=512)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        assert np.all(obs["mask"].sum(axis=0) > 0)
        env.close()


def test_state_observations_hold_the_privileged_quantities_and_serve_the_expert():
    from sb3_gasil.data.demos import record_expert_demos

    env = make("GASIL-OpenCabinetDrawer-v0", obs_mode="state", instance_ids=[3], **FIXED)
    check_env(env, warn=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (39,) and obs.dtype == np.float32  # 9 qpos, 9 qvel, TCP pose, part pose, handle, TCP-to-handle, open
    base = env.unwrapped
    np.testing.assert_allclose(obs[32:35], base.handle_grasp_point()[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(obs[35:38], obs[32:35] - obs[18:21], atol=1e-5)
    demos = record_expert_demos(env, 1, instance_ids=[3])
    assert len(demos) == 1 and demos.trajectories[0].obs.shape[1] == 39
    assert demos.trajectories[0].obs[-1, 38] >= 0.9, "the last observation has the drawer open"
    with pytest.raises(ValueError, match="obs_mode"):
        make("GASIL-OpenCabinetDrawer-v0", obs_mode="rgbd")


# --- the balanced draw (the default) on every task, robot and source ------------------------------------------
N_BALANCED = 256
BALANCED_CASES = [(task, robot, source) for task in TASK_IDS for robot in ("mobile", "panda_fixed")
                  for source in ("mesh", "camera")]


def _wrapper(env):
    while not isinstance(env, PointCloudObservationWrapper):
        env = env.env
    return env


def _rule(wrapper):
    """What the balanced rule asks of the current frame: each mask's candidates (``None`` for the mesh source,
    whose surfaces have as many as asked for) and its points."""
    base, source = wrapper.base_env, wrapper.point_source
    if isinstance(source, CameraSource):
        pts, _, sid = source.candidates(base, base.get_obs(), 0)  # the same render as the observation's
        sizes = torch.bincount(source.candidate_groups(pts, sid, 0), minlength=3).numpy()
        return sizes[:2], balanced_counts(sizes[:2], int(sizes[2]), N_BALANCED)[:2]
    sampler = source.sampler
    area = np.zeros(3)
    for body in sampler.bodies[0]:
        area[body.group if body.group >= 0 else 2] += body.mesh.area
    np.testing.assert_array_equal(sampler.draw_counts[0], balanced_counts(area[:2], area[2], N_BALANCED, finite=False))
    return None, sampler.draw_counts[0, :2]


@pytest.fixture(scope="module")
def balanced_frames():
    """``get(task, robot, source)``: an env made once for the module (balanced, 256 points), and its frames: two
    resets (seeds 0, 1), each followed by two random steps, each frame with what the rule asks of it."""
    made = {}

    def get(task, robot, source):
        if (task, robot, source) not in made:
            env = make_env(task, source=source, n_points=N_BALANCED, robot=robot, camera_size=64)
            frames = []
            for seed in (0, 1):
                obs, _ = env.reset(seed=seed)
                frames.append((obs, *_rule(_wrapper(env))))
                rng = np.random.default_rng(seed)
                for _ in range(2):
                    obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                    frames.append((obs, *_rule(_wrapper(env))))
            made[task, robot, source] = env, frames
        return made[task, robot, source]

    yield get
    for env, _ in made.values():
        env.close()


@pytest.mark.parametrize("task,robot,source", BALANCED_CASES)
def test_every_mask_holds_its_minimum_in_every_frame(balanced_frames, task, robot, source):
    env, frames = balanced_frames(task, robot, source)
    assert _wrapper(env).sampling == "balanced", "the default"
    for obs, sizes, _ in frames:
        counts = obs["mask"].sum(axis=0)
        floor = np.full(2, mask_minimum(N_BALANCED)) if sizes is None else np.minimum(sizes, mask_minimum(N_BALANCED))
        assert np.all(counts >= floor), (counts, sizes)


@pytest.mark.parametrize("task,robot,source", BALANCED_CASES)
def test_the_shares_follow_the_rule(balanced_frames, task, robot, source):
    _, frames = balanced_frames(task, robot, source)
    for obs, _, expected in frames:
        np.testing.assert_array_equal(obs["mask"].sum(axis=0), expected)
        assert obs["mask"].sum() <= 171 + 1, "2/3 of the points on the masks (more only if the rest ran short)"
        if source == "mesh":  # (two camera pixels can see the same point)
            assert len(np.unique(obs["xyz"], axis=0)) == N_BALANCED, "no point twice"


@pytest.mark.parametrize("source", ["mesh", "camera"])
def test_the_same_seed_gives_the_same_points(balanced_frames, source):
    env, _ = balanced_frames("GASIL-OpenCabinetDrawer-v0", "panda_fixed", source)
    action = np.full(env.action_space.shape, 0.3, np.float32)
    runs = []
    for seed in (5, 5, 6):
        env.reset(seed=seed)
        runs.append(env.step(action)[0]["xyz"])
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])
