"""``GASIL-FastDrawer-v0``: a fast numpy category of procedurally generated drawers.

No physics engine: a point-mass gripper moves in a kinematic world, closes on a
handle when it is near enough, and drags the drawer along its pull axis. It keeps
what matters for the method - many instances with different geometry, a
terminal success, part masks, per-instance expert strategies - at thousands of
steps per second, so unit tests and learning checks fit on a CPU.

Geometry of an instance (cabinet frame: x out of the front face, z up):
body ``depth x width x height``; 1-3 drawers stacked in z, one of them the target;
a handle on the target drawer's front (horizontal bar, vertical bar or knob) with
its own size and offset; the cabinet turned by a yaw, which sets the pull axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_gasil.envs.category import InstanceSplit, check_split, instance_from_options
from sb3_gasil.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout

HANDLE_TYPES = ("hbar", "vbar", "knob")
EXPERT_STYLES = ("uniform", "per_instance")
MAX_STEP_M = 0.04  # gripper displacement per step at |action| = 1
GRASP_RADIUS_M = 0.035
ROBOT_STATE_DIM = 7  # gripper xyz, gripper velocity, finger opening
PRIVILEGED_STATE_DIM = 20
#: ``[start, stop)`` groups of the privileged state: robot, gripper-to-handle, drawer and handle
#: geometry (for ``Discriminator(flat_token_groups=...)``)
PRIVILEGED_STATE_GROUPS = ((0, 7), (7, 10), (10, 20))
N_MASKS = 2  # target drawer, handle


@dataclass(frozen=True)
class DrawerInstance:
    """One procedurally generated cabinet with a target drawer.

    Lengths in metres, angles in radians. ``handle_y`` and ``handle_z`` are
    offsets from the centre of the target drawer's front face.
    """

    instance_id: int
    yaw: float
    depth: float
    width: float
    height: float
    n_drawers: int
    target_drawer: int
    travel: float
    handle_type: str
    handle_length: float
    handle_thickness: float
    handle_standoff: float
    handle_y: float
    handle_z: float
    body_rgb: tuple[int, int, int]
    drawer_rgb: tuple[int, int, int]
    handle_rgb: tuple[int, int, int]

    @classmethod
    def generate(cls, instance_id: int, category_seed: int) -> DrawerInstance:
        """The instance ``instance_id`` of the category ``category_seed`` (same seed, same instance)."""
        rng = np.random.default_rng([category_seed, instance_id, 0xD7A3])
        depth = float(rng.uniform(0.35, 0.55))
        width = float(rng.uniform(0.40, 0.80))
        height = float(rng.uniform(0.35, 1.00))
        n_drawers = int(rng.integers(1, 4))
        target = int(rng.integers(n_drawers))
        drawer_h = height / n_drawers
        handle_type = HANDLE_TYPES[int(rng.integers(len(HANDLE_TYPES)))]
        if handle_type == "hbar":
            length = float(rng.uniform(0.08, min(0.3, 0.7 * width)))
        elif handle_type == "vbar":
            length = float(rng.uniform(0.05, max(0.06, 0.7 * drawer_h)))
        else:
            length = float(rng.uniform(0.02, 0.04))
        max_y = max(0.0, 0.5 * width - 0.5 * length - 0.03) if handle_type == "hbar" else 0.35 * width
        max_z = max(0.0, 0.5 * drawer_h - 0.5 * length - 0.02) if handle_type == "vbar" else 0.25 * drawer_h

        def color() -> tuple[int, int, int]:
            return tuple(int(c) for c in rng.integers(30, 226, size=3))  # type: ignore[return-value]

        return cls(
            instance_id=instance_id,
            yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)),
            depth=depth,
            width=width,
            height=height,
            n_drawers=n_drawers,
            target_drawer=target,
            travel=float(rng.uniform(0.18, 0.7 * depth)),
            handle_type=handle_type,
            handle_length=length,
            handle_thickness=float(rng.uniform(0.012, 0.025)),
            handle_standoff=float(rng.uniform(0.03, 0.06)),
            handle_y=float(rng.uniform(-max_y, max_y)),
            handle_z=float(rng.uniform(-max_z, max_z)),
            body_rgb=color(),
            drawer_rgb=color(),
            handle_rgb=color(),
        )

    @property
    def drawer_height(self) -> float:
        return self.height / self.n_drawers

    @property
    def drawer_z_center(self) -> float:
        return (self.target_drawer + 0.5) * self.drawer_height

    @property
    def rotation(self) -> np.ndarray:
        """Cabinet frame to world frame (a yaw about z)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def pull_axis(self) -> np.ndarray:
        return self.rotation[:, 0].copy()

    def handle_segment_local(self) -> tuple[np.ndarray, np.ndarray]:
        """End points of the handle's graspable segment, cabinet frame, drawer closed."""
        centre = np.array(
            [0.5 * self.depth + self.handle_standoff, self.handle_y, self.drawer_z_center + self.handle_z]
        )
        half = 0.5 * self.handle_length
        if self.handle_type == "hbar":
            d = np.array([0.0, half, 0.0])
        elif self.handle_type == "vbar":
            d = np.array([0.0, 0.0, half])
        else:
            d = np.zeros(3)
        return centre - d, centre + d


class DrawerCategory(InstanceSplit[DrawerInstance]):
    """The fixed train / held-out split of a drawer category.

    Train ids are ``0 .. n_train - 1``, held-out ids follow. The same
    ``category_seed`` always gives the same instances.
    """

    def __init__(self, category_seed: int = 0, n_train: int = 42, n_heldout: int = 10) -> None:
        if n_train < 1 or n_heldout < 0:
            raise ValueError(f"expected n_train >= 1 and n_heldout >= 0, got {n_train}, {n_heldout}")
        self.category_seed = category_seed
        super().__init__([DrawerInstance.generate(i, category_seed) for i in range(n_train + n_heldout)], n_train, n_heldout)


def _box_surface(rng: np.random.Generator, n: int, lo: np.ndarray, hi: np.ndarray, faces: tuple[int, ...]) -> np.ndarray:
    """``n`` points on the chosen faces of an axis-aligned box (faces 0..5 = -x,+x,-y,+y,-z,+z), area-weighted."""
    size = hi - lo
    areas = []
    for f in faces:
        axis = f // 2
        others = [a for a in range(3) if a != axis]
        areas.append(size[others[0]] * size[others[1]])
    p = np.asarray(areas) / np.sum(areas)
    which = rng.choice(len(faces), size=n, p=p)
    pts = lo + rng.random((n, 3)) * size
    for i, f in enumerate(faces):
        sel = which == i
        axis = f // 2
        pts[sel, axis] = hi[axis] if f % 2 else lo[axis]
    return pts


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
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        obs_mode: str = "pointcloud",
        split: str = "train",
        n_points: int = 1200,
        category_seed: int = 0,
        n_train: int = 42,
        n_heldout: int = 10,
        reward_mode: str = "sparse",
        instance_ids: Optional[list[int]] = None,
        render_mode: Optional[str] = None,
        expert_style: str = "uniform",
    ) -> None:
        self.render_mode = render_mode
        if expert_style not in EXPERT_STYLES:
            raise ValueError(f"expert_style: expected one of {EXPERT_STYLES}, got {expert_style!r}")
        self.expert_style = expert_style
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
        if obs_mode == "pointcloud":
            self.observation_space = self.layout.space()
        else:
            self.observation_space = spaces.Box(-np.inf, np.inf, (PRIVILEGED_STATE_DIM,), np.float32)
        self._inst: Optional[DrawerInstance] = None

    # --- the category interface -------------------------------------------------
    def instance_ids(self, split: str) -> list[int]:
        return self.category.ids(split)

    @property
    def current_instance_id(self) -> int:
        if self._inst is None:
            raise RuntimeError("call reset() first")
        return self._inst.instance_id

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
        self.q = 0.0
        self.q_prev = 0.0
        self.grasped = False
        self.closed = False
        self.grasp_offset = np.zeros(3)
        start_local = np.array(
            [
                0.5 * inst.depth + self.np_random.uniform(0.25, 0.45),
                self.np_random.uniform(-0.25, 0.25),
                self.np_random.uniform(0.15, 0.9),
            ]
        )
        self.pos = self._rot @ start_local
        self.vel = np.zeros(3)
        seg_a, seg_b = inst.handle_segment_local()
        self._seg_a = self._rot @ seg_a
        self._seg_b = self._rot @ seg_b
        if self.obs_mode == "pointcloud":
            self._build_cloud(inst)
        return self._obs(), self._info(False)

    def step(self, action: np.ndarray):
        inst = self.instance
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(4), -1.0, 1.0)
        dp = MAX_STEP_M * a[:3]
        want_closed = bool(a[3] > 0.0)
        self.q_prev = self.q
        old_pos = self.pos

        if want_closed and not self.closed and not self.grasped:
            point, dist = self._closest_handle_point(self.pos)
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
            _, dist = self._closest_handle_point(self.pos)
            reward = float(-dist + 2.0 * self.q / inst.travel + 0.5 * self.grasped + 5.0 * success)
        return self._obs(), reward, success, False, self._info(success)

    # --- kinematics ---------------------------------------------------------------
    def _handle_origin(self) -> np.ndarray:
        return self.q * self._axis

    def _closest_handle_point(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        off = self._handle_origin()
        a, b = self._seg_a + off, self._seg_b + off
        ab = b - a
        denom = float(ab @ ab)
        t = 0.0 if denom < 1e-12 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
        point = a + t * ab
        return point, float(np.linalg.norm(p - point))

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
    def _build_cloud(self, inst: DrawerInstance) -> None:
        rng = self.np_random
        n = self.n_points
        n_handle = max(16, n // 10)
        n_drawer = n // 4
        n_grip = max(8, n // 25)
        n_body = n - n_handle - n_drawer - n_grip
        d, w, h = inst.depth, inst.width, inst.height
        body = _box_surface(rng, n_body, np.array([-d / 2, -w / 2, 0.0]), np.array([d / 2, w / 2, h]), (0, 2, 3, 5, 1))
        z0 = inst.target_drawer * inst.drawer_height
        # Body points on the target drawer's front belong to the drawer, so drop them.
        on_front = (body[:, 0] >= d / 2 - 1e-9) & (body[:, 2] >= z0) & (body[:, 2] <= z0 + inst.drawer_height)
        body[on_front, 0] = d / 2 - 0.5 * inst.travel  # they become the drawer cavity's back wall
        drawer = _box_surface(
            rng, n_drawer, np.array([d / 2 - inst.travel, -w / 2 + 0.01, z0 + 0.01]),
            np.array([d / 2, w / 2 - 0.01, z0 + inst.drawer_height - 0.01]), (1, 2, 3, 4),
        )
        seg_a, seg_b = inst.handle_segment_local()
        t = inst.handle_thickness
        handle = _box_surface(rng, n_handle, np.minimum(seg_a, seg_b) - t, np.maximum(seg_a, seg_b) + t, (0, 1, 2, 3, 4, 5))
        grip = _box_surface(rng, n_grip, np.array([-0.015, -0.03, -0.015]), np.array([0.015, 0.03, 0.015]), (0, 1, 2, 3, 4, 5))

        local = np.concatenate([body, drawer, handle])
        world_static = local @ self._rot.T
        part = np.concatenate([np.zeros(n_body, int), np.ones(n_drawer, int), np.full(n_handle, 2), np.full(n_grip, 3)])
        order = rng.permutation(n)
        part = part[order]
        base = np.concatenate([world_static, grip @ self._rot.T])[order]
        self._cloud_base = base.astype(np.float32)
        self._moves_with_drawer = ((part == 1) | (part == 2)).astype(np.float32)[:, None]
        self._is_gripper = (part == 3).astype(np.float32)[:, None]
        colors = np.array([inst.body_rgb, inst.drawer_rgb, inst.handle_rgb, (200, 200, 200)], dtype=np.int16)
        noise = rng.integers(-8, 9, size=(n, 3))
        self._rgb = np.clip(colors[part] + noise, 0, 255).astype(np.uint8)
        mask = np.zeros((n, N_MASKS), np.uint8)
        mask[part == 1, 0] = 1
        mask[part == 2, 1] = 1
        self._mask = mask

    def _robot_state(self) -> np.ndarray:
        finger = 1.0 if not self.closed else (0.5 if self.grasped else 0.0)
        return np.concatenate([self.pos, self.vel / MAX_STEP_M, [finger]]).astype(np.float32)

    def privileged_state(self) -> np.ndarray:
        """Robot state plus what a state-based policy needs to know of the instance."""
        inst = self.instance
        handle, _ = self._closest_handle_point(self.pos)
        onehot = np.zeros(3)
        onehot[HANDLE_TYPES.index(inst.handle_type)] = 1.0
        return np.concatenate(
            [
                self._robot_state(),
                handle - self.pos,
                self._axis,
                [self.q / inst.travel, inst.travel, float(self.grasped)],
                onehot,
                [inst.handle_length],
            ]
        ).astype(np.float32)

    def _obs(self):
        if self.obs_mode == "state":
            return self.privileged_state()
        xyz = self._cloud_base + self._moves_with_drawer * (self.q * self._axis).astype(np.float32)
        xyz += self._is_gripper * self.pos.astype(np.float32)
        # Fresh arrays every step: callers keep observations around.
        return {XYZ_KEY: xyz, RGB_KEY: self._rgb.copy(), MASK_KEY: self._mask.copy(), STATE_KEY: self._robot_state()}

    def render(self) -> np.ndarray:
        """A 160 x 160 top view: cabinet outline, handle and gripper (a debugging aid)."""
        inst = self.instance
        img = np.full((160, 160, 3), 255, np.uint8)

        def pix(p: np.ndarray) -> tuple[int, int]:
            return int(80 + p[0] * 100), int(80 - p[1] * 100)

        for u in np.linspace(-0.5, 0.5, 60):
            for v in (-0.5, 0.5):
                for corner in (np.array([u * inst.depth, v * inst.width, 0]), np.array([v * inst.depth, u * inst.width, 0])):
                    x, y = pix(self._rot @ corner)
                    if 0 <= x < 160 and 0 <= y < 160:
                        img[y, x] = inst.body_rgb
        for p, color in ((self._closest_handle_point(self.pos)[0], inst.handle_rgb), (self.pos, (0, 0, 0))):
            x, y = pix(p)
            img[max(0, y - 2) : y + 3, max(0, x - 2) : x + 3] = color
        return img

    def _info(self, success: bool) -> dict[str, Any]:
        inst = self.instance
        return {"instance_id": inst.instance_id, "success": success, "open_fraction": self.q / inst.travel}


class FastDrawerExpert:
    """The per-instance scripted expert of ``FastDrawerEnv``, on privileged state.

    The strategy depends on the instance: a horizontal bar is approached straight
    at its middle, a vertical bar at the height nearest the gripper, a knob slowly
    in a final fine approach; low drawers are approached from above.
    """

    def __init__(self, env: FastDrawerEnv) -> None:
        self.env = env
        self.phase = "approach"

    def reset(self) -> None:
        self.phase = "approach"

    def act(self) -> np.ndarray:
        env = self.env
        inst = env.instance
        axis = env._axis
        pos = env.pos
        if env.grasped:
            self.phase = "pull"
        if self.phase == "pull":
            if not env.grasped:  # lost the handle: start again
                self.phase = "approach"
            else:
                remaining = 0.97 * inst.travel - env.q
                step = np.clip(remaining / MAX_STEP_M, 0.0, 1.0)
                return np.concatenate([axis * step, [1.0]]).astype(np.float32)

        handle, _ = env._closest_handle_point(pos)
        if inst.handle_type == "hbar":
            a, b = env._seg_a + env._handle_origin(), env._seg_b + env._handle_origin()
            handle = 0.5 * (a + b)
        pre = handle + 0.12 * axis
        if inst.drawer_z_center < 0.3:
            pre = pre + np.array([0.0, 0.0, 0.05])  # come down onto low drawers from above
        if self.phase == "approach":
            target = pre
            if np.linalg.norm(pre - pos) < 0.02:
                self.phase = "insert"
        if self.phase == "insert":
            target = handle
            if np.linalg.norm(handle - pos) < 0.6 * GRASP_RADIUS_M:
                return np.array([0.0, 0.0, 0.0, 1.0], np.float32)
        gain = 0.5 if (inst.handle_type == "knob" and self.phase == "insert") else 1.0
        delta = (target - pos) / MAX_STEP_M
        norm = np.max(np.abs(delta))
        if norm > gain:
            delta = delta * (gain / norm)
        return np.concatenate([delta, [-1.0]]).astype(np.float32)


@dataclass(frozen=True)
class DrawerStrategy:
    """How the per-instance expert of one instance opens its drawer (cabinet frame, metres).

    :param side: the pre-grasp point's offset across the front (y, z), from which the hand comes in
    :param standoff: the pre-grasp point's distance out from the handle along the pull axis
    :param detour: a waypoint's offset from the pre-grasp point, visited first
    :param grasp_t: where along a bar the hand grasps (0 and 1 are its ends)
    :param approach_gain: largest action magnitude while approaching
    :param pull_gain: largest action magnitude along the pull axis while pulling
    :param pull_lean: the pull's sideways action (y, z), which moves nothing (the hand follows
        the drawer) but differs between instances, as separate experts' pull paths would
    :param noise: standard deviation of the Gaussian noise on the motion actions
    """

    side: tuple[float, float]
    standoff: float
    detour: tuple[float, float, float]
    grasp_t: float
    approach_gain: float
    pull_gain: float
    pull_lean: tuple[float, float]
    noise: float

    @classmethod
    def of(cls, instance: DrawerInstance, category_seed: int) -> DrawerStrategy:
        """The strategy of ``instance`` (same instance and category seed, same strategy)."""
        rng = np.random.default_rng([category_seed, instance.instance_id, 0x5EED])
        side_y, side_z = rng.choice([-1.0, 1.0]) * rng.uniform(0.04, 0.12), rng.uniform(-0.06, 0.10)
        if instance.drawer_z_center < 0.3:
            side_z = abs(side_z) + 0.04  # low drawers: come from above, as the uniform expert does
        detour = (rng.uniform(0.05, 0.20), rng.uniform(-0.15, 0.15), rng.uniform(-0.05, 0.15))
        return cls(
            side=(float(side_y), float(side_z)),
            standoff=float(rng.uniform(0.08, 0.18)),
            detour=tuple(float(d) for d in detour),  # type: ignore[arg-type]
            grasp_t=float(rng.uniform(0.1, 0.9)),
            approach_gain=float(rng.uniform(0.45, 1.0)),
            pull_gain=float(rng.uniform(0.35, 1.0)),
            pull_lean=(float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-0.4, 0.4))),
            noise=float(rng.uniform(0.03, 0.12)),
        )


class PerInstanceDrawerExpert(FastDrawerExpert):
    """The hard variant's expert: one :class:`DrawerStrategy` per instance, noise from the env's seeded generator.

    Phases: detour waypoint, pre-grasp point on the strategy's side, in to the grasp point, close,
    pull at the strategy's speed, leaning its way. Losing the handle starts it again.
    """

    def __init__(self, env: FastDrawerEnv) -> None:
        super().__init__(env)
        self.phase = "detour"

    def reset(self) -> None:
        self.phase = "detour"

    def _grasp_point(self, strategy: DrawerStrategy) -> np.ndarray:
        env = self.env
        if env.instance.handle_type == "knob":
            return env._seg_a + env._handle_origin()
        a, b = env._seg_a + env._handle_origin(), env._seg_b + env._handle_origin()
        return a + strategy.grasp_t * (b - a)

    def act(self) -> np.ndarray:
        env = self.env
        inst = env.instance
        strategy = DrawerStrategy.of(inst, env.category.category_seed)
        rot = env._rot
        if env.grasped:
            self.phase = "pull"
        if self.phase == "pull" and not env.grasped:
            self.phase = "pre"  # lost the handle: come in again
        if self.phase == "pull":
            remaining = 0.97 * inst.travel - env.q
            along = np.clip(remaining / MAX_STEP_M, 0.0, strategy.pull_gain)
            sideways = rot @ np.array([0.0, *strategy.pull_lean])
            motion = env._axis * along + sideways
            return self._with_noise(motion, close=True, strategy=strategy)

        grasp = self._grasp_point(strategy)
        pre = grasp + rot @ np.array([strategy.standoff, strategy.side[0], strategy.side[1]])
        pre[2] = max(pre[2], 0.05)
        if self.phase == "detour":
            target = pre + rot @ np.asarray(strategy.detour)
            target[2] = max(target[2], 0.05)
            if np.linalg.norm(target - env.pos) < 0.04:
                self.phase = "pre"
        if self.phase == "pre":
            target = pre
            if np.linalg.norm(pre - env.pos) < 0.025:
                self.phase = "insert"
        if self.phase == "insert":
            target = grasp
            if np.linalg.norm(grasp - env.pos) < 0.5 * GRASP_RADIUS_M:
                return np.array([0.0, 0.0, 0.0, 1.0], np.float32)
        gain = strategy.approach_gain if self.phase != "insert" else min(strategy.approach_gain, 0.5)
        delta = (target - env.pos) / MAX_STEP_M
        norm = np.max(np.abs(delta))
        if norm > gain:
            delta = delta * (gain / norm)
        # Near the handle, noise would knock the hand off its line: it is damped there.
        return self._with_noise(delta, close=False, strategy=strategy, damp=self.phase == "insert")

    def _with_noise(self, motion: np.ndarray, close: bool, strategy: DrawerStrategy, damp: bool = False) -> np.ndarray:
        sigma = strategy.noise * (0.3 if damp else 1.0)
        noisy = motion + self.env.np_random.normal(0.0, sigma, size=3)
        return np.concatenate([np.clip(noisy, -1.0, 1.0), [1.0 if close else -1.0]]).astype(np.float32)
