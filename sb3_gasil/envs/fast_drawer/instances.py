"""FastDrawer's category: seeded drawer instances, their fixed split, and each instance's expert strategy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_gasil.envs.category import InstanceSplit

HANDLE_TYPES = ("hbar", "vbar", "knob")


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
            instance_id=instance_id, yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)), depth=depth, width=width, height=height,
            n_drawers=n_drawers, target_drawer=target, travel=float(rng.uniform(0.18, 0.7 * depth)), handle_type=handle_type,
            handle_length=length, handle_thickness=float(rng.uniform(0.012, 0.025)),
            handle_standoff=float(rng.uniform(0.03, 0.06)), handle_y=float(rng.uniform(-max_y, max_y)),
            handle_z=float(rng.uniform(-max_z, max_z)), body_rgb=color(), drawer_rgb=color(), handle_rgb=color(),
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
            side=(float(side_y), float(side_z)), standoff=float(rng.uniform(0.08, 0.18)),
            detour=tuple(float(d) for d in detour),  # type: ignore[arg-type]
            grasp_t=float(rng.uniform(0.1, 0.9)), approach_gain=float(rng.uniform(0.45, 1.0)), pull_gain=float(rng.uniform(0.35, 1.0)),
            pull_lean=(float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-0.4, 0.4))), noise=float(rng.uniform(0.03, 0.12)),
        )
