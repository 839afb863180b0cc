"""``GASIL-FastDrawer-v0``'s env: a point-mass gripper and a drawer, in numpy (see :mod:`sb3_gasil.envs.fast_drawer`)."""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_gasil.common.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout
from sb3_gasil.envs.category import check_split, instance_from_options
from sb3_gasil.envs.fast_drawer.experts import FastDrawerExpert, PerInstanceDrawerExpert
from sb3_gasil.envs.fast_drawer.instances import HANDLE_TYPES, DrawerCategory, DrawerInstance
from sb3_gasil.envs.fast_drawer.render import sample_cloud, top_view

EXPERT_STYLES = ("uniform", "per_instance")
MAX_STEP_M = 0.04  # gripper displacement per step at |action| = 1
GRASP_RADIUS_M = 0.035
ROBOT_STATE_DIM = 7  # gripper xyz, gripper velocity, finger opening
PRIVILEGED_STATE_DIM = 20
#: ``[start, stop)`` groups of the privileged state: robot, gripper-to-handle, drawer and handle
#: geometry (for ``Discriminator(flat_token_groups=...)``)
PRIVILEGED_STATE_GROUPS = ((0, 7), (7, 10), (10, 20))
N_MASKS = 2  # target drawer, handle


class FastDrawerEnv(gym.Env):
    """A drawer-opening category with a point-mass gripper, in numpy.

    Action (4-D, in [-1, 1]): gripper displacement (x, y, z, scaled by 4 cm) and
    the gripper command (> 0 closes). The episode terminates when the target
    drawer is open to at least 90% of its travel and at rest.

    :param obs_mode: ``"pointcloud"`` (the project's layout) or ``"state"``
        (a privileged state vector)
    :param split: ``"train"``, ``"heldout"`` or ``"all"``: where reset draws instances from
    :param n_points: points per cloud
    :param category_seed: which category of instances
    :param n_train: training instances in the category
    :param n_heldout: held-out instances in the category
    :param reward_mode: ``"sparse"`` (1 on success) or ``"dense"`` (shaped, for the dense-reward variant)
    :param instance_ids: restrict reset to these ids (overrides ``split``)
    :param expert_style: what :meth:`make_expert` gives: ``"uniform"``, one smooth feedback law for
        every instance, or ``"per_instance"``, the hard variant: a strategy fixed by the instance
        (approach side and detour, grasp point, speeds, pull path, action noise) that the
        observation does not reveal, as demonstrations from separate per-instance experts are
    :param expert_noise_scale: the hard variant's action noise, as a multiple of each strategy's
        own (0: none; the strategies still differ by instance)
    """

    metadata = {"render_modes": ["rgb_array"]}
    MAX_STEP_M = MAX_STEP_M
    GRASP_RADIUS_M = GRASP_RADIUS_M

    def __init__(self, obs_mode: str = "pointcloud", split: str = "train", n_points: int = 1200, category_seed: int = 0,
                 n_train: int = 42, n_heldout: int = 10, reward_mode: str = "sparse", instance_ids: Optional[list[int]] = None,
                 render_mode: Optional[str] = None, expert_style: str = "uniform", expert_noise_scale: float = 1.0) -> None:
        self.render_mode = render_mode
        if expert_style not in EXPERT_STYLES:
            raise ValueError(f"expert_style: expected one of {EXPERT_STYLES}, got {expert_style!r}")
        if not expert_noise_scale >= 0:
            raise ValueError(f"expert_noise_scale: expected a number >= 0, got {expert_noise_scale!r}")
        self.expert_style = expert_style
        self.expert_noise_scale = float(expert_noise_scale)
        if obs_mode not in ("pointcloud", "state"):
            raise ValueError(f"obs_mode: expected 'pointcloud' or 'state', got {obs_mode!r}")
        if reward_mode not in ("sparse", "dense"):
            raise ValueError(f"reward_mode: expected 'sparse' or 'dense', got {reward_mode!r}")
        if n_points < 64:
            raise ValueError(f"n_points: expected at least 64, got {n_points}")
        self.obs_mode = obs_mode
        self.reward_mode = reward_mode
        self.n_points = n_points
        self.category = DrawerCategory(category_seed, n_train, n_heldout)
        self.split = check_split(split)
        self._allowed = list(instance_ids) if instance_ids is not None else self.category.ids(split)
        for iid in self._allowed:
            self.category[iid]
        self.layout = PointCloudLayout(n_points, N_MASKS, ROBOT_STATE_DIM)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        state_space = spaces.Box(-np.inf, np.inf, (PRIVILEGED_STATE_DIM,), np.float32)
        self.observation_space = self.layout.space() if obs_mode == "pointcloud" else state_space
        self._inst: Optional[DrawerInstance] = None

    # --- the category interface -------------------------------------------------
    def instance_ids(self, split: str) -> list[int]:
        return self.category.ids(split)

    @property
    def current_instance_id(self) -> int:
        return self.instance.instance_id

    @property
    def instance(self) -> DrawerInstance:
        if self._inst is None:
            raise RuntimeError("call reset() first")
        return self._inst

    def make_expert(self) -> FastDrawerExpert:
        if self.expert_style == "per_instance":
            return PerInstanceDrawerExpert(self)
        return FastDrawerExpert(self)

    # --- gym API ----------------------------------------------------------------
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        super().reset(seed=seed)
        iid = instance_from_options(options, self._allowed, self.np_random)
        inst = self.category[iid]
        self._inst = inst
        self._rot = inst.rotation
        self._axis = inst.pull_axis
        self.q = self.q_prev = 0.0
        self.grasped = self.closed = False
        self.grasp_offset = np.zeros(3)
        rng = self.np_random
        start_local = np.array([0.5 * inst.depth + rng.uniform(0.25, 0.45), rng.uniform(-0.25, 0.25), rng.uniform(0.15, 0.9)])
        self.pos = self._rot @ start_local
        self.vel = np.zeros(3)
        seg_a, seg_b = inst.handle_segment_local()
        self._seg_a, self._seg_b = self._rot @ seg_a, self._rot @ seg_b
        if self.obs_mode == "pointcloud":
            cloud = sample_cloud(inst, self.n_points, rng)
            self._cloud_base, self._moves_with_drawer, self._is_gripper, self._rgb, self._mask = cloud
        return self._obs(), self._info(False)

    def step(self, action: np.ndarray):
        inst = self.instance
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(4), -1.0, 1.0)
        dp = MAX_STEP_M * a[:3]
        want_closed = bool(a[3] > 0.0)
        self.q_prev = self.q
        old_pos = self.pos

        if want_closed and not self.closed and not self.grasped:
            point, dist = self.closest_handle_point(self.pos)
            if dist <= GRASP_RADIUS_M:
                self.grasped = True
                self.grasp_offset = point - self._handle_origin()
        if not want_closed:
            self.grasped = False
        self.closed = want_closed

        if self.grasped:
            along = float(dp @ self._axis)
            self.q = float(np.clip(self.q + along, 0.0, inst.travel))
            new_pos = self._handle_origin() + self.grasp_offset
        else:
            new_pos = old_pos + dp
            new_pos[2] = max(new_pos[2], 0.02)
            if self._collides(new_pos):
                new_pos = old_pos
        self.vel = new_pos - old_pos
        self.pos = new_pos

        success = bool(self.q >= 0.9 * inst.travel and abs(self.q - self.q_prev) < 1e-3)
        if self.reward_mode == "sparse":
            reward = float(success)
        else:
            _, dist = self.closest_handle_point(self.pos)
            reward = float(-dist + 2.0 * self.q / inst.travel + 0.5 * self.grasped + 5.0 * success)
        return self._obs(), reward, success, False, self._info(success)

    # --- what an expert may know: these, instance, pos, q, grasped, MAX_STEP_M, GRASP_RADIUS_M ---
    @property
    def pull_axis(self) -> np.ndarray:
        """The direction the target drawer opens along, world frame."""
        return self._axis

    @property
    def rotation(self) -> np.ndarray:
        """Cabinet frame to world frame."""
        return self._rot

    def handle_segment(self) -> tuple[np.ndarray, np.ndarray]:
        """End points of the handle's graspable segment, world frame, at the drawer's current opening."""
        off = self._handle_origin()
        return self._seg_a + off, self._seg_b + off

    def closest_handle_point(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        """The point of the handle's graspable segment nearest ``p``, and its distance."""
        a, b = self.handle_segment()
        ab = b - a
        denom = float(ab @ ab)
        t = 0.0 if denom < 1e-12 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
        point = a + t * ab
        return point, float(np.linalg.norm(p - point))

    # --- kinematics ---------------------------------------------------------------
    def _handle_origin(self) -> np.ndarray:
        return self.q * self._axis

    def _collides(self, p_world: np.ndarray) -> bool:
        inst = self.instance
        p = self._rot.T @ p_world
        half_w = 0.5 * inst.width
        if abs(p[1]) > half_w or p[2] > inst.height:
            return False
        if p[0] <= 0.5 * inst.depth and p[0] >= -0.5 * inst.depth:
            return True
        z0 = inst.target_drawer * inst.drawer_height
        in_drawer_z = z0 <= p[2] <= z0 + inst.drawer_height
        return bool(in_drawer_z and 0.5 * inst.depth < p[0] <= 0.5 * inst.depth + self.q)

    # --- observations ---------------------------------------------------------------
    def _robot_state(self) -> np.ndarray:
        finger = 1.0 if not self.closed else (0.5 if self.grasped else 0.0)
        return np.concatenate([self.pos, self.vel / MAX_STEP_M, [finger]]).astype(np.float32)

    def privileged_state(self) -> np.ndarray:
        """Robot state plus what a state-based policy needs to know of the instance."""
        inst = self.instance
        handle, _ = self.closest_handle_point(self.pos)
        onehot = np.zeros(3)
        onehot[HANDLE_TYPES.index(inst.handle_type)] = 1.0
        return np.concatenate([self._robot_state(), handle - self.pos, self._axis, [self.q / inst.travel, inst.travel, float(self.grasped)],
                               onehot, [inst.handle_length]]).astype(np.float32)

    def _obs(self):
        if self.obs_mode == "state":
            return self.privileged_state()
        xyz = self._cloud_base + self._moves_with_drawer * (self.q * self._axis).astype(np.float32)
        xyz += self._is_gripper * self.pos.astype(np.float32)
        # Fresh arrays every step: callers keep observations around.
        return {XYZ_KEY: xyz, RGB_KEY: self._rgb.copy(), MASK_KEY: self._mask.copy(), STATE_KEY: self._robot_state()}

    def render(self) -> np.ndarray:
        """A 160 x 160 top view: cabinet outline, handle and gripper (a debugging aid)."""
        return top_view(self.instance, self.closest_handle_point(self.pos)[0], self.pos)

    def _info(self, success: bool) -> dict[str, Any]:
        inst = self.instance
        return {"instance_id": inst.instance_id, "success": success, "open_fraction": self.q / inst.travel}
