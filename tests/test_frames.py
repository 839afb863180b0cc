"""The robot frame's arithmetic (:mod:`sb3_gasil.envs.maniskill.frames`), on tensors alone."""

import math

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from sb3_gasil.envs.maniskill.frames import pose_in_base, turn_into


def test_turn_into_gives_world_vectors_along_a_turned_frame():
    yaw = torch.tensor([math.pi / 2, 0.0])
    vectors = torch.tensor([[[1.0, 0.0, 0.5]], [[1.0, 2.0, 3.0]]])
    # facing +y, the world's +x lies to the frame's right (-y); the height stays
    np.testing.assert_allclose(turn_into(vectors, yaw).numpy(), [[[0.0, -1.0, 0.5]], [[1.0, 2.0, 3.0]]], atol=1e-6)
    np.testing.assert_allclose(turn_into(torch.tensor([[0.0, 1.0]]), yaw[:1]).numpy(), [[1.0, 0.0]], atol=1e-6)


def test_pose_in_base_undoes_the_base_pose():
    rng = np.random.default_rng(0)
    base = torch.tensor([[0.3, -1.2, 2.5]])
    local = Rotation.from_rotvec(rng.normal(size=3) * 0.5)
    world = Rotation.from_euler("z", 2.5) * local
    offset = np.array([0.6, -0.25, 0.8])
    p = Rotation.from_euler("z", 2.5).apply(offset) + [0.3, -1.2, 0.0]
    x, y, z, w = world.as_quat()
    got = pose_in_base(torch.tensor([[*p, w, x, y, z]], dtype=torch.float32), base)[0].numpy()
    np.testing.assert_allclose(got[:3], offset, atol=1e-5)
    x, y, z, w = local.as_quat()
    assert np.allclose(got[3:], [w, x, y, z], atol=1e-5) or np.allclose(got[3:], [-w, -x, -y, -z], atol=1e-5)
