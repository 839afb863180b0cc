"""Seeded object instances for the SAPIEN task families.

Each instance is a frozen dataclass made by ``generate(instance_id, category_seed)``:
the same pair always gives the same geometry. An instance only describes the
object; :mod:`sb3_gasil.envs.maniskill.builders` turns it into SAPIEN links.

Frames: a cabinet's own frame has ``x`` out of its front face, ``y`` to its left
(seen from the front), ``z`` up, origin at the centre of its footprint on the
floor. Chairs and buckets are centred on their footprint as well.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sb3_gasil.envs.category import InstanceSplit

__all__ = ["BucketInstance", "CabinetInstance", "ChairInstance", "HandleSpec", "InstanceSplit"]

RGB = tuple[int, int, int]
CABINET_HANDLE_TYPES = ("hbar", "vbar", "knob")
DOOR_HANDLE_TYPES = ("vbar",)


def _color(rng: np.random.Generator, lo: int = 30, hi: int = 226) -> RGB:
    r, g, b = (int(c) for c in rng.integers(lo, hi, size=3))
    return (r, g, b)


@dataclass(frozen=True)
class HandleSpec:
    """A handle on a front plate: a bar on two posts, or a knob on a stem.

    ``y``/``z`` place its centre on the plate (plate frame: centre of the outer
    face), ``standoff`` is the distance from the face to the bar's axis. A
    ``round`` handle is a cylinder (door handles, which turn in the hand as the
    door swings), otherwise a square section.
    """

    kind: str
    length: float
    thickness: float
    standoff: float
    y: float
    z: float
    rgb: RGB
    round: bool = False

    @staticmethod
    def generate(rng: np.random.Generator, kinds: Sequence[str], plate_w: float, plate_h: float, round: bool = False) -> HandleSpec:
        kind = kinds[int(rng.integers(len(kinds)))]
        thickness = float(rng.uniform(0.012, 0.02))
        if kind == "hbar":
            length = float(rng.uniform(0.10, max(0.11, min(0.28, 0.7 * plate_w))))
        elif kind == "vbar":
            length = float(rng.uniform(0.08, max(0.09, min(0.25, 0.7 * plate_h))))
        else:
            length = float(rng.uniform(0.025, 0.04))  # the knob's cap
        return HandleSpec(
            kind=kind,
            length=length,
            thickness=thickness,
            standoff=float(rng.uniform(0.05, 0.07)),
            y=0.0,
            z=0.0,
            rgb=_color(rng),
            round=round,
        )


@dataclass(frozen=True)
class CabinetInstance:
    """A cabinet whose target part is a drawer (``kind="drawer"``) or a door (``kind="door"``).

    Drawers are stacked in ``z``; doors sit side by side in ``y``, each hinged
    on its outer edge (``hinge_sides[i]`` is ``+1`` for the left edge seen
    from the front, ``-1`` for the right edge). ``travel`` is a drawer's
    opening range in metres or a door's in radians.
    """

    instance_id: int
    kind: str
    depth: float
    width: float
    height: float
    leg_height: float
    n_parts: int
    target: int
    hinge_sides: tuple[int, ...]
    travel: float
    handle: HandleSpec
    body_rgb: RGB
    part_rgb: RGB

    wall: float = 0.015

    @classmethod
    def generate(cls, instance_id: int, category_seed: int, kind: str) -> CabinetInstance:
        if kind not in ("drawer", "door"):
            raise ValueError(f"kind: expected 'drawer' or 'door', got {kind!r}")
        rng = np.random.default_rng([category_seed, instance_id, 0xCAB1 if kind == "drawer" else 0xD00E])
        depth = float(rng.uniform(0.35, 0.5))
        # a door wider than ~0.5 m swings its handle out of a fixed arm's reach
        width = float(rng.uniform(0.4, 0.75) if kind == "drawer" else rng.uniform(0.35, 0.65))
        height = float(rng.uniform(0.28, 0.38))
        # a cabinet on a stand: its handles sit 0.55-0.9 m up, where a floor-mounted Panda can hold its hand level
        leg_height = float(rng.uniform(0.5, 0.58))
        if kind == "drawer":
            n_parts = int(rng.integers(1, 4))
            target = int(rng.integers(n_parts))
            hinge_sides: tuple[int, ...] = ()
            travel = float(rng.uniform(0.18, min(0.3, 0.7 * depth)))
            plate_w, plate_h = width, height / n_parts
            handle = HandleSpec.generate(rng, CABINET_HANDLE_TYPES, plate_w, plate_h)
            max_y = max(0.0, 0.5 * plate_w - 0.5 * handle.length - 0.04) if handle.kind == "hbar" else 0.3 * plate_w
            max_z = max(0.0, 0.5 * plate_h - 0.5 * handle.length - 0.03) if handle.kind == "vbar" else 0.2 * plate_h
            hy, hz = float(rng.uniform(-max_y, max_y)), float(rng.uniform(-max_z, max_z))
        else:
            n_parts = 2 if width > 0.5 and rng.random() < 0.6 else 1
            target = int(rng.integers(n_parts))
            if n_parts == 2:
                hinge_sides = (-1, +1)  # right door hinges right, left door hinges left
            else:
                hinge_sides = (int(rng.choice([-1, 1])),)
            travel = float(rng.uniform(1.1, 1.4))
            plate_w, plate_h = width / n_parts, height
            handle = HandleSpec.generate(rng, DOOR_HANDLE_TYPES, 0.5 * plate_w, plate_h, round=True)
            # the handle sits near the free edge: opposite the hinge
            half_len_y = 0.5 * handle.length if handle.kind == "hbar" else 0.0
            edge_gap = float(rng.uniform(0.04, 0.07)) + half_len_y
            hy = -hinge_sides[target] * (0.5 * plate_w - edge_gap)
            max_z = max(0.0, 0.5 * plate_h - 0.5 * handle.length - 0.04) if handle.kind == "vbar" else 0.25 * plate_h
            hz = float(rng.uniform(-max_z, max_z))
        handle = HandleSpec(**{**handle.__dict__, "y": hy, "z": hz})
        return cls(
            instance_id=instance_id,
            kind=kind,
            depth=depth,
            width=width,
            height=height,
            leg_height=leg_height,
            n_parts=n_parts,
            target=target,
            hinge_sides=hinge_sides,
            travel=travel,
            handle=handle,
            body_rgb=_color(rng),
            part_rgb=_color(rng),
        )

    def part_box(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Centre and size of front plate ``i`` (cabinet frame, closed)."""
        x = 0.5 * self.depth + 0.5 * self.wall
        if self.kind == "drawer":
            h = self.height / self.n_parts
            centre = np.array([x, 0.0, self.leg_height + (i + 0.5) * h])
            size = np.array([self.wall, self.width - 0.006, h - 0.006])
        else:
            w = self.width / self.n_parts
            centre = np.array([x, 0.5 * self.width - (i + 0.5) * w, self.leg_height + 0.5 * self.height])
            size = np.array([self.wall, w - 0.006, self.height - 0.006])
        return centre, size

    def handle_centre(self) -> np.ndarray:
        """The target handle's grasp centre, cabinet frame, closed."""
        centre, size = self.part_box(self.target)
        return centre + np.array([0.5 * size[0] + self.handle.standoff, self.handle.y, self.handle.z])

    def hinge_point(self) -> np.ndarray:
        """Where the target door's hinge axis meets its plate's mid-height (doors only)."""
        centre, size = self.part_box(self.target)
        side = self.hinge_sides[self.target]
        return centre + np.array([0.5 * size[0], side * 0.5 * size[1], 0.0])


@dataclass(frozen=True)
class ChairInstance:
    """A swivel chair: seat, back, a central column, a star base of legs with caster wheels."""

    instance_id: int
    seat_w: float
    seat_d: float
    seat_h: float
    seat_t: float
    back_h: float
    back_t: float
    back_tilt: float
    n_legs: int
    leg_len: float
    wheel_r: float
    seat_rgb: RGB
    frame_rgb: RGB

    @classmethod
    def generate(cls, instance_id: int, category_seed: int) -> ChairInstance:
        rng = np.random.default_rng([category_seed, instance_id, 0xC4A1])
        return cls(
            instance_id=instance_id,
            seat_w=float(rng.uniform(0.38, 0.5)),
            seat_d=float(rng.uniform(0.36, 0.48)),
            seat_h=float(rng.uniform(0.38, 0.5)),
            seat_t=float(rng.uniform(0.04, 0.08)),
            back_h=float(rng.uniform(0.3, 0.5)),
            back_t=float(rng.uniform(0.03, 0.06)),
            back_tilt=float(rng.uniform(0.0, 0.25)),
            n_legs=int(rng.integers(4, 6)),
            leg_len=float(rng.uniform(0.22, 0.3)),
            wheel_r=float(rng.uniform(0.025, 0.04)),
            seat_rgb=_color(rng),
            frame_rgb=_color(rng, 20, 120),
        )


@dataclass(frozen=True)
class BucketInstance:
    """A bucket: polygonal wall, bottom, a bail handle on two pivots; a ball inside."""

    instance_id: int
    radius: float
    height: float
    wall: float
    n_sides: int
    handle_r: float
    ball_r: float
    body_rgb: RGB
    handle_rgb: RGB

    @classmethod
    def generate(cls, instance_id: int, category_seed: int) -> BucketInstance:
        rng = np.random.default_rng([category_seed, instance_id, 0xB0C7])
        radius = float(rng.uniform(0.08, 0.13))
        return cls(
            instance_id=instance_id,
            radius=radius,
            height=float(rng.uniform(0.12, 0.22)),
            wall=float(rng.uniform(0.008, 0.014)),
            n_sides=int(rng.integers(10, 17)),
            handle_r=float(rng.uniform(0.004, 0.007)),
            ball_r=float(rng.uniform(0.025, min(0.04, 0.35 * radius))),
            body_rgb=_color(rng),
            handle_rgb=_color(rng),
        )
