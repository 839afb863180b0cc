"""MeshSampler: equal pools per scene, batched world points equal to a per-scene reference, no loop over scenes;
the balanced layout's pool and draw."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from sb3_gasil.common.point_sampling import balanced_counts, mask_minimum
from sb3_gasil.envs.maniskill import make_env, mesh_sampling
from sb3_gasil.envs.maniskill.mesh_sampling import MeshSampler, pool_counts
from sb3_gasil.envs.maniskill.pointcloud import PointCloudObservationWrapper, draw_indices


class FakeObject:
    """A ManiSkill Actor or Link as :meth:`MeshSampler.from_env` reads it: one body per scene it lives in, its
    poses batched over those scenes (or one row they share), and a count of how often its pose is read."""

    def __init__(self, name, scene_idxs, extents, raw_pose, seg_id):
        self.name = name
        self._scene_idxs = torch.tensor(scene_idxs, dtype=torch.int32)
        self.extents = extents  # per scene, or None: no collision shape
        self._bodies = [SimpleNamespace(meshes=[] if extents is None else [trimesh.creation.box(extents[s])])
                        for s in scene_idxs]
        self.per_scene_id = torch.full((len(scene_idxs),), seg_id, dtype=torch.int32)
        self.raw_pose = raw_pose
        self.pose_reads = 0

    @property
    def pose(self):
        self.pose_reads += 1
        return SimpleNamespace(raw_pose=self.raw_pose)

    def row_in(self, scene):
        return 0 if self.raw_pose.shape[0] == 1 else self._scene_idxs.tolist().index(scene)


def _random_poses(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return torch.from_numpy(np.concatenate([rng.uniform(-1, 1, (n, 3)), q], axis=1).astype(np.float32))


def fake_env(num_scenes, seed=0):
    """``num_scenes`` scenes that share some objects and not others, with a static actor, the ground, a hidden
    object and one without collision shapes; scene 1 has one body more than the others."""
    rng = np.random.default_rng(seed)
    every = list(range(num_scenes))
    box = {s: (0.1, 0.2, 0.3) for s in every}
    spec = [  # name, scenes, extents per scene (None: no surface), shared single pose row
        ("ground", every, {s: (4.0, 4.0, 0.01) for s in every}, False),
        ("robot_hand", every, box, False),
        ("cabinet", every, {s: (0.4 + 0.1 * (s % 3), 0.3 + 0.05 * s, 0.8) for s in every}, False),
        ("drawer", every[0::2], {s: (0.3, 0.25, 0.1) for s in every}, False),
        ("knob", every[1::2], {s: (0.02, 0.02, 0.02) for s in every}, False),
        ("handle", every[1:2], {s: (0.02, 0.12, 0.02) for s in every}, False),
        ("table", every, {s: (1.0, 0.6, 0.05) for s in every}, True),
        ("marker", every, None, False),
        ("goal", every, box, False),
    ]
    objects = {}
    for seg_id, (name, scenes, extents, shared) in enumerate(spec, start=1):
        if scenes:
            objects[seg_id] = FakeObject(name, scenes, extents, _random_poses(rng, 1 if shared else len(scenes)), seg_id)
    by_name = {o.name: o for o in objects.values()}
    env = SimpleNamespace(num_envs=num_scenes, device=torch.device("cpu"), segmentation_id_map=objects,
                          _hidden_objects=[by_name["goal"]])
    return env, by_name


@pytest.fixture()
def fake_meshes(monkeypatch):
    monkeypatch.setattr(mesh_sampling, "get_component_meshes", lambda component: component.meshes)


def test_pool_counts_share_exactly_n_pool_by_area():
    np.testing.assert_array_equal(pool_counts(np.ones(3), 10), [4, 3, 3])  # 7 spare: 2 each, the first remainder
    counts = pool_counts(np.array([1e-9, 2.0, 1.0, 5.0]), 1000)
    assert counts.sum() == 1000 and counts[0] == 1
    np.testing.assert_allclose(counts[1:] / counts[1:].sum(), [0.25, 0.125, 0.625], atol=2e-3)
    with pytest.raises(ValueError, match="at least one point for each of 4 bodies"):
        pool_counts(np.ones(4), 3)


def test_batched_world_points_equal_a_per_scene_reference(fake_meshes):
    env, objects = fake_env(3)
    n_pool = 500
    sampler = MeshSampler.from_env(env, n_pool, np.random.default_rng(0))
    # every scene's pool has exactly n_pool points, shared by area, over that scene's own bodies
    names = [[objects_name(objects, b.seg_id) for b in sampler.bodies[s]] for s in range(3)]
    assert names == [["robot_hand", "cabinet", "drawer", "table"], ["robot_hand", "cabinet", "knob", "handle", "table"],
                     ["robot_hand", "cabinet", "drawer", "table"]]
    assert sampler.local_points.shape == (3, n_pool, 3) and sampler.body_slot.shape == sampler.seg.shape == (3, n_pool)
    assert sampler.rgb.shape == (3, n_pool, 3) and sampler.rgb.dtype == torch.uint8 and sampler.n_slots == 5
    for s in range(3):
        counts = np.bincount(sampler.body_slot[s].numpy(), minlength=len(names[s]))
        np.testing.assert_array_equal(counts, pool_counts(np.array([b.mesh.area for b in sampler.bodies[s]]), n_pool))

    idx = draw_indices(3, n_pool, 200, torch.Generator().manual_seed(0))
    xyz, rgb, seg = sampler.points(idx)
    assert xyz.shape == (3, 200, 3) and rgb.shape == (3, 200, 3) and seg.shape == (3, 200)
    for s in range(3):
        for n, p in enumerate(idx[s].tolist()):
            obj = objects[objects_name(objects, int(seg[s, n]))]
            local = sampler.local_points[s, p].numpy().astype(np.float64)
            # the point lies on the surface of its own body's box in this scene
            half = np.asarray(obj.extents[s]) / 2
            assert np.abs(local / half).max() == pytest.approx(1.0, abs=1e-4), (s, obj.name)
            raw = obj.raw_pose[obj.row_in(s)].numpy().astype(np.float64)
            w, x, y, z = raw[3:]
            expected = Rotation.from_quat([x, y, z, w]).apply(local) + raw[:3]
            np.testing.assert_allclose(xyz[s, n].numpy(), expected, atol=1e-5)


def objects_name(objects, seg_id):
    return next(name for name, obj in objects.items() if int(obj.per_scene_id[0]) == seg_id)


class _CountTorchCalls(torch.overrides.TorchFunctionMode):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        self.calls += 1
        return func(*args, **(kwargs or {}))


def _per_step_cost(num_scenes, balanced=False):
    env, objects = fake_env(num_scenes)
    if balanced:  # the hand and the cabinet as the task masks
        parts = [_part([2] * num_scenes), _part([3] * num_scenes)]
        sampler = MeshSampler.from_env(env, 400, np.random.default_rng(0), parts=parts, n_points=100)
    else:
        sampler = MeshSampler.from_env(env, 300, np.random.default_rng(0))
    gen = torch.Generator().manual_seed(0)
    for obj in objects.values():
        obj.pose_reads = 0
    with _CountTorchCalls() as counter:
        idx = sampler.balanced_indices(gen) if balanced else draw_indices(num_scenes, sampler.n_pool, 100, gen)
        sampler.points(idx)
    return counter.calls, {name: obj.pose_reads for name, obj in objects.items()}


@pytest.mark.parametrize("balanced", [False, True])
def test_a_step_reads_each_object_once_and_does_not_loop_over_scenes(fake_meshes, balanced):
    calls_3, reads_3 = _per_step_cost(3, balanced)
    calls_8, reads_8 = _per_step_cost(8, balanced)
    expected = {"ground": 0, "robot_hand": 1, "cabinet": 1, "drawer": 1, "knob": 1, "handle": 1, "table": 1,
                "marker": 0, "goal": 0}
    assert reads_3 == reads_8 == expected
    assert 0 < calls_3 == calls_8, "the torch calls of a step do not grow with the number of scenes"


def _part(seg_ids, boxes=None):
    """A task part as the balanced layout reads it: its segmentation id per scene, and a box per scene or none."""
    return SimpleNamespace(seg_ids=torch.tensor(seg_ids), local_boxes=boxes)


def test_the_balanced_layout_gives_every_mask_its_share_from_enough_distinct_candidates(fake_meshes):
    env, objects = fake_env(3)
    ids = {name: int(obj.per_scene_id[0]) for name, obj in objects.items()}
    # mask 0: the drawer (the knob in scene 1); mask 1: the cabinet's +x face, narrowed to a box of the cabinet (the
    # whole handle in scene 1, whose box holds all of it)
    faces = []
    for s in range(3):
        hx = objects["cabinet"].extents[s][0] / 2
        faces.append([[hx - 1e-3, -1, -1], [hx + 1e-3, 1, 1]] if s != 1 else [[-1e3] * 3, [1e3] * 3])
    parts = [_part([ids["drawer"], ids["knob"], ids["drawer"]]),
             _part([ids["cabinet"], ids["handle"], ids["cabinet"]], np.array(faces, np.float32))]
    n_points, n_pool = 120, 480
    sampler = MeshSampler.from_env(env, n_pool, np.random.default_rng(0), parts=parts, n_points=n_points)
    assert sampler.local_points.shape == (3, n_pool, 3)
    gen = torch.Generator().manual_seed(4)
    idx = sampler.balanced_indices(gen)
    np.testing.assert_array_equal(idx, sampler.balanced_indices(torch.Generator().manual_seed(4)))
    assert idx.shape == (3, n_points) and all(len(set(row.tolist())) == n_points for row in idx), "no point twice"
    for s in range(3):
        bodies = sampler.bodies[s]
        area = np.zeros(3)
        for b in bodies:
            area[b.group if b.group >= 0 else 2] += b.mesh.area
        np.testing.assert_array_equal(sampler.draw_counts[s], balanced_counts(area[:2], area[2], n_points, finite=False))
        group = np.array([bodies[g].group for g in sampler.body_slot[s].tolist()])
        for k in range(2):
            assert sampler.draw_counts[s, k] >= mask_minimum(n_points)
            # the pool holds four times each mask's points, all distinct
            assert (group == k).sum() == 4 * sampler.draw_counts[s, k]
            assert np.bincount(group[idx[s].numpy()] + 1, minlength=3)[k + 1] == sampler.draw_counts[s, k]
        face = sampler.local_points[s][torch.from_numpy(group == 1)].numpy()
        if s != 1:  # the cabinet's points of mask 1 all lie on its +x face
            np.testing.assert_allclose(face[:, 0], objects["cabinet"].extents[s][0] / 2, atol=1e-4)
            assert sum(b.seg_id == ids["cabinet"] for b in bodies) == 2, "the cabinet split into its face and the rest"
    with pytest.raises(ValueError, match="n_points"):
        MeshSampler.from_env(env, 100, np.random.default_rng(0), parts=parts, n_points=200)
    # a tiny N: the other bodies' pool (2 points) is smaller than their number (3 or more); the small ones go without
    tiny = MeshSampler.from_env(env, 8, np.random.default_rng(0), parts=parts, n_points=4)
    np.testing.assert_array_equal(tiny.draw_counts[:, 2], [1, 1, 1])
    assert all(len(set(row.tolist())) == 4 for row in tiny.balanced_indices(gen))


def test_bad_bodies_are_refused(fake_meshes):
    env, _ = fake_env(3)
    with pytest.raises(ValueError, match="at least one point for each of the 5 bodies of scene 1"):
        MeshSampler.from_env(env, 4, np.random.default_rng(0))
    mesh = trimesh.creation.box((1, 1, 1))
    obj = SimpleNamespace(pose=SimpleNamespace(raw_pose=torch.zeros(2, 7)))
    body = mesh_sampling.BodySurface(0, 0, 0, mesh, np.zeros(3, np.uint8), 1)
    with pytest.raises(ValueError, match="scene 1: expected at least one body"):
        MeshSampler([obj], [body], 2, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="pose_row: expected 0 <= pose_row < 2"):
        MeshSampler([obj], [body, mesh_sampling.BodySurface(1, 0, 5, mesh, np.zeros(3, np.uint8), 1)], 2, 10,
                    np.random.default_rng(0))


@pytest.mark.maniskill
def test_a_sapien_env_builds_steps_and_reproduces_a_seeded_reset():
    env = make_env("GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=256, robot="panda_fixed", instance_ids=[3])
    try:
        obs_a, _ = env.reset(seed=5)
        wrapper = env
        while not isinstance(wrapper, PointCloudObservationWrapper):
            wrapper = wrapper.env
        base, sampler = env.unwrapped, wrapper.point_source.sampler
        assert sampler.local_points.shape == (1, 1024, 3) and len(sampler.bodies[0]) > 10
        assert all(t.device == base.device for t in (sampler.local_points, sampler.body_slot, sampler.rgb, sampler.seg))
        rng = np.random.default_rng(0)
        for _ in range(3):
            obs, *_ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
            assert env.observation_space.contains(obs)
        # the CPU simulation reads SAPIEN's entities directly: the same values as ManiSkill's batched poses
        assert sampler.cpu_poses is not None
        raw = torch.cat([obj.pose.raw_pose for obj in sampler.objects]).float()[sampler._pose_rows]
        assert torch.equal(sampler.body_poses(), raw)
        # every pool point at its body's pose, against ManiSkill's own transform of each actor or link
        world = sampler.world_points(torch.arange(sampler.n_pool)[None])[0].numpy()
        local = sampler.local_points[0].numpy()
        for g, body in enumerate(sampler.bodies[0]):
            m = sampler.objects[body.source].pose.to_transformation_matrix()[body.pose_row].numpy()
            on_body = sampler.body_slot[0].numpy() == g
            np.testing.assert_allclose(world[on_body], local[on_body] @ m[:3, :3].T + m[:3, 3], atol=1e-5)
        obs_b, _ = env.reset(seed=5)
        for key in ("xyz", "rgb", "mask", "state"):
            np.testing.assert_array_equal(obs_a[key], obs_b[key])
        assert not np.array_equal(env.reset(seed=6)[0]["xyz"], obs_a["xyz"])
    finally:
        env.close()


class _Link:
    def __init__(self, sid):
        self.per_scene_id = torch.tensor([sid])


def test_part_masks_compare_every_scenes_part_id_at_once():
    from sb3_gasil.envs.maniskill.parts import TaskPart, part_masks

    seg = torch.tensor([[3, 4, 3, 9], [7, 7, 3, 8]])
    parts = [TaskPart([_Link(3), _Link(7)]), TaskPart([_Link(4), _Link(8)])]
    masks = part_masks(parts, torch.zeros(2, 4, 3), seg)
    assert masks.dtype == torch.uint8 and masks.shape == (2, 4, 2)
    assert masks[..., 0].tolist() == [[1, 0, 1, 0], [1, 1, 0, 0]]
    assert masks[..., 1].tolist() == [[0, 1, 0, 0], [0, 0, 0, 1]]
