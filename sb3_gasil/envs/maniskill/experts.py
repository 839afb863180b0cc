"""Scripted experts for the SAPIEN tasks, reading privileged state.

They drive each Panda's TCP with end-effector delta actions (a displacement
of up to 10 cm a step, for the cabinets also a rotation of up to 0.1 rad,
then the gripper command: +1 open, -1 closed) through a short sequence of
waypoints chosen from the instance:

- cabinets: the hand turns to face the target plate, its fingers across the
  handle (vertical for a horizontal bar or a knob, horizontal for a vertical
  bar), comes in front of the handle, closes on it, then follows the handle
  outwards (a drawer) or round the hinge (a door, the hand turning with it)
  until the part is open, and holds still; on Fetch (``robot="fetch"``) the
  base first drives to a stand-off pose in front of the handle, then follows
  the part as it opens (:class:`MobileCabinetExpert`);
- chairs: both arms press on the back and push the chair towards the goal,
  steering by pushing harder on the side away from the goal's bearing;
- buckets: both arms pinch the rim at opposite sides, lift, carry the bucket
  over the platform and set it down;
- on the two Pandas' mobile base (``robot="mobile_dual_panda"``) the base
  first drives (arms held) to a pose from which the fixed-base expert's
  waypoints are in reach: behind the chair facing its goal, which it then
  follows while the arms push (:class:`MobileChairExpert`), or the fixed
  robots' place, where it holds while the arms carry the bucket
  (:class:`MobileBucketExpert`).

Only single-scene envs (``num_envs=1``) are driven; the expert returns numpy
actions for the flattened action space.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from sb3_gasil.envs.maniskill.instances import CabinetInstance

STEP_M = 0.1  # metres per unit of a pd_ee_delta_pos(e) action
STEP_RAD = 0.1  # radians per unit of a pd_ee_delta_pose rotation
OPEN, CLOSED = 1.0, -1.0


def _np(x: Any) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=np.float64)


def move_action(tcp: np.ndarray, target: np.ndarray, max_step: float = 0.05) -> np.ndarray:
    """A displacement action towards ``target``, at most ``max_step`` metres."""
    delta = target - tcp
    n = np.linalg.norm(delta)
    if n > max_step:
        delta = delta * (max_step / n)
    return np.clip(delta / STEP_M, -1.0, 1.0)


def rotation_action(current: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """A ``pd_ee_delta_pose`` rotation action turning ``current`` towards ``desired`` (3x3, base frame).

    ManiSkill scales the rotation part by ``rot_lower = -0.1``, hence the sign.
    """
    rotvec = Rotation.from_matrix(desired @ current.T).as_rotvec()
    return np.clip(-rotvec / STEP_RAD, -1.0, 1.0)


def _quat_matrix(q: Any) -> np.ndarray:
    w, x, y, z = _np(q)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


class _Waypoints:
    """A phase machine: ``phase`` names the current step, ``t`` counts steps spent in it."""

    def __init__(self, phase: str = "align") -> None:
        self.phase = phase
        self.t = 0

    def goto(self, phase: str) -> None:
        self.phase, self.t = phase, 0


class _Expert:
    """An expert of ``env``: a :class:`_Waypoints` machine, at ``FIRST_PHASE`` after each reset."""

    FIRST_PHASE = "align"

    def __init__(self, env: Any) -> None:
        self.env = env
        self.reset()

    def reset(self) -> None:
        self.state = _Waypoints(self.FIRST_PHASE)

    @property
    def phase(self) -> str:
        """The step of the episode's plan the expert is at (``"align"``, ``"approach"``, ...)."""
        return self.state.phase


class CabinetExpert(_Expert):
    """Opens the target drawer or door of a :class:`~sb3_gasil.envs.maniskill.cabinet._CabinetEnv`.

    Targets are worked out in the world frame and turned into the arm controller's root frame (the
    fixed Panda's base, which is the world's; Fetch's torso), so the same waypoints serve either robot.
    """

    #: on Fetch, how far (the cosine between the fingers' axes) the other grasp must be nearer before the hand turns to it
    GRASP_FLIP = 0.5

    def _inst(self) -> CabinetInstance:
        return self.env.instances[0]

    def _tcp(self) -> tuple[np.ndarray, np.ndarray]:
        pose = self.env.agent.tcp.pose
        return _np(pose.p[0]), _quat_matrix(pose.q[0])

    def _root_rotation(self) -> np.ndarray:
        """World rotation of the frame the arm's end-effector deltas are read in."""
        return _quat_matrix(self.env.agent.controller.controllers["arm"].root_link.pose.q[0])

    def _handle_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The handle's grasp centre and its outward normal (horizontal), world frame."""
        m = _np(self.env.cabinets[0].target_handle.pose.to_transformation_matrix()[0])
        n = m[:3, 0].copy()
        n[2] = 0.0
        return _np(self.env.handle_grasp_point()[0]), n / np.linalg.norm(n)

    def _fraction(self) -> float:
        return float(_np(self.env.open_fraction())[0])

    def _desired_rotation(self, n: np.ndarray) -> np.ndarray:
        """The hand's approach into the plate (along ``-n``), its fingers' travel across the handle.

        The Panda's TCP approaches along its z axis, Fetch's gripper along its x axis; both close along y.
        """
        approach = -n
        if self._inst().handle.kind == "vbar":
            y = np.cross(np.array([0.0, 0.0, 1.0]), n)
            y /= np.linalg.norm(y)
        else:
            y = np.array([0.0, 0.0, 1.0])
        if self.env.mobile:
            # The gripper is symmetric, so the hand may grasp with its fingers either way round: it turns to the
            # other grasp only when that one is clearly nearer. Fetch's fingers rest closing across, exactly
            # between the two grasps of a horizontal handle or a knob; taking whichever is nearer there would
            # split those episodes by the arm's start noise into two opposite rolls, labels that behaviour
            # cloning averages into no roll at all.
            if np.dot(y, self._tcp()[1][:, 1]) < -self.GRASP_FLIP:
                y = -y
            return np.stack([approach, y, np.cross(approach, y)], axis=1)
        return np.stack([np.cross(y, approach), y, approach], axis=1)

    def _command(self, target: np.ndarray, n: np.ndarray, grip: float, max_step: float = 0.05) -> np.ndarray:
        tcp, rot = self._tcp()
        root = self._root_rotation()
        move = root.T @ move_action(tcp, target, max_step)
        turn = rotation_action(root.T @ rot, root.T @ self._desired_rotation(n))
        return np.r_[move, turn, grip]

    def act(self) -> np.ndarray:
        s = self.state
        handle, n = self._handle_frame()
        tcp, rot = self._tcp()
        inst = self._inst()
        s.t += 1
        if s.phase == "align":
            # turn the hand first, a safe 12 cm in front of the handle
            target = handle + 0.12 * n
            err = np.degrees(Rotation.from_matrix(self._desired_rotation(n) @ rot.T).magnitude())
            if (err < 4 and np.linalg.norm(target - tcp) < 0.03) or s.t > 25:
                s.goto("approach")
            return self._command(target, n, OPEN)
        if s.phase == "approach":
            if np.linalg.norm(handle - tcp) < 0.008 or s.t > 20:
                s.goto("grip")
            return self._command(handle, n, OPEN, 0.03)
        if s.phase == "grip":
            if s.t > 5:
                s.goto("open")
            return self._command(handle, n, CLOSED, 0.01)
        if self._fraction() >= 0.97 or s.phase == "hold":
            s.goto("hold")
            return np.r_[np.zeros(6), CLOSED]
        if np.linalg.norm(handle - tcp) > 0.03:
            # the handle slipped out of the fingers: open and grasp it again
            s.goto("align")
            return np.r_[np.zeros(6), OPEN]
        speed = 0.02 if s.t < 6 else 0.04  # start gently, the grip is still settling
        if inst.kind == "drawer":
            return self._command(handle + 0.05 * n, n, CLOSED, speed)
        hinge = self._hinge_world()
        r = handle - hinge
        r[2] = 0.0
        tangent = np.cross(np.array([0.0, 0.0, 1.0]), r) * float(inst.hinge_sides[inst.target])
        tangent /= np.linalg.norm(tangent) + 1e-9
        # a door's handle is round: it turns between the fingers while the hand catches up with the door
        return self._command(handle + 0.05 * tangent, n, CLOSED, speed)

    def _hinge_world(self) -> np.ndarray:
        m = _np(self.env.cabinet.pose.to_transformation_matrix()[0])
        return m[:3, :3] @ self._inst().hinge_point() + m[:3, 3]


def _wrap(angle: float) -> float:
    return float(np.angle(np.exp(1j * angle)))


class MobileCabinetExpert(CabinetExpert):
    """:class:`CabinetExpert` on Fetch: drives the base to a pose in front of the handle, then opens the part.

    While the base drives (towards the stand-off pose, forwards or backing up, turning on the spot when
    facing well away, then turning to face the handle) the arm holds its hand ready ahead of the torso,
    at the handle's height and turned as it will grasp. Then the arm does what the fixed Panda's does
    while the base follows the part: it backs away from a drawer as it comes out, and turns after a
    door's handle as it swings round. The action is Fetch's ``pd_ee_delta_pose`` one: arm (6, in the
    torso's frame), gripper, body (3, held still), base (forward speed, turn rate).
    """

    FIRST_PHASE = "drive"
    STANDOFF = 0.8  # from the base's centre to a drawer's handle, before the grasp
    DOOR_STANDOFF, DOOR_SIDE = 0.9, 0.1  # from the base's centre to a door's handle, and towards its hinge
    DOOR_NEAR = 0.6  # the base backs away from a door's handle nearer than this
    READY = 0.64  # the hand's distance ahead of the base's centre while driving
    FOLLOW_GAIN = 2.0  # turn rate (rad/s) per radian of a door handle's bearing off the base's heading
    MAX_SKEW = 0.3  # the most the base's way in to a drawer is turned from the handle's normal (rad)
    MAX_SPEED, MAX_TURN = 1.0, 3.14  # m/s and rad/s of a unit base action (Fetch's controller limits)
    # The drive ends this near the stand-off point (the arm reaches the rest): a tighter end makes a base that
    # stops a little off the point turn on the spot, drive a few centimetres and turn back, a move no demo shows.
    DRIVE_TOLERANCE = 0.10
    DRIVE_TURN_GAIN = 4.0  # turn rate (rad/s) per radian of the heading's error from the point, while driving

    def reset(self) -> None:
        super().reset()
        self._goal_pose: np.ndarray | None = None

    def _base(self) -> np.ndarray:
        """The base's ``(x, y, yaw)``, world frame."""
        return _np(self.env.agent.robot.get_qpos()[0, :3])

    def _goal(self, handle: np.ndarray, n: np.ndarray) -> np.ndarray:
        """The base's stand-off pose ``(x, y, yaw)`` before the grasp, fixed on the first call of an episode.

        It faces the (closed) handle from ``STANDOFF`` away (a door's from ``DOOR_STANDOFF``, shifted by
        ``DOOR_SIDE`` towards the hinge), on the way from the handle to the base's start turned to within
        ``MAX_SKEW`` of the handle's normal, so the base drives mostly straight in.
        """
        if self._goal_pose is None:
            inst = self._inst()
            start = self._base()[:2] - handle[:2]
            normal = np.arctan2(n[1], n[0])
            bearing = normal + np.clip(_wrap(np.arctan2(start[1], start[0]) - normal), -self.MAX_SKEW, self.MAX_SKEW)
            out = np.array([np.cos(bearing), np.sin(bearing)])
            if inst.kind == "drawer":
                xy = handle[:2] + self.STANDOFF * out
            else:
                left = np.array([-n[1], n[0]])  # the cabinet's own +y, where a hinge side of +1 lies
                xy = handle[:2] + self.DOOR_STANDOFF * out + self.DOOR_SIDE * float(inst.hinge_sides[inst.target]) * left
            self._goal_pose = np.r_[xy, _wrap(bearing + np.pi)]
        return self._goal_pose

    def _drive(self, forward: float, turn: float) -> np.ndarray:
        """Body held, base at ``forward`` m/s and ``turn`` rad/s."""
        return np.r_[np.zeros(3), np.clip(forward / self.MAX_SPEED, -1, 1), np.clip(turn / self.MAX_TURN, -1, 1)]

    def _ready(self, handle: np.ndarray, base: np.ndarray) -> np.ndarray:
        """The arm's action while driving: hand ahead of the base at the handle's height, turned to grasp."""
        ahead = np.array([np.cos(base[2]), np.sin(base[2]), 0.0])
        target = np.r_[base[:2] + self.READY * ahead[:2], handle[2]]
        return self._command(target, -ahead, OPEN)

    def act(self) -> np.ndarray:
        s = self.state
        if s.phase not in ("drive", "face"):
            arm = super().act()
            if s.phase == "open":
                return np.r_[arm, self._follow()]
            return np.r_[arm, self._drive(0.0, 0.0)]
        s.t += 1
        handle, n = self._handle_frame()
        base = self._base()
        goal = self._goal(handle, n)
        arm = self._ready(handle, base)
        if s.phase == "drive":
            forward, turn, dist = self._steer(base, goal)
            if dist > self.DRIVE_TOLERANCE and s.t <= 40:
                return np.r_[arm, self._drive(forward, turn)]
            s.goto("face")
        err = _wrap(goal[2] - base[2])
        qvel = _np(self.env.agent.robot.get_qvel()[0, :3])
        if (abs(err) < 0.03 and np.linalg.norm(qvel) < 0.05) or s.t > 20:
            s.goto("align")
        return np.r_[arm, self._drive(0.0, 8.0 * err)]

    def _steer(self, base: np.ndarray, goal: np.ndarray) -> tuple[float, float, float]:
        """Towards a point: forward speed and turn rate (turning on the spot while facing well away), distance to go.

        With the point behind, the base backs up to it.
        """
        delta = goal[:2] - base[:2]
        dist = float(np.linalg.norm(delta))
        err, sign = _wrap(np.arctan2(delta[1], delta[0]) - base[2]), 1.0
        if abs(err) > np.pi / 2:
            err, sign = _wrap(err - np.pi), -1.0
        return sign * min(0.8, 3.0 * dist) * max(0.0, np.cos(2 * err)) ** 2, self.DRIVE_TURN_GAIN * err, dist

    def _follow(self) -> np.ndarray:
        """The base's action while the part opens.

        It backs away from a drawer's handle nearer than ``STANDOFF``; it turns after a door's handle as
        it swings towards the hinge (the arm's shoulder pan would run out of range), and backs away,
        slowly, from one nearer than ``DOOR_NEAR`` (the elbow would run out of range).
        """
        handle, _ = self._handle_frame()
        base = self._base()
        to_handle = handle[:2] - base[:2]
        ahead = float(np.dot(to_handle, [np.cos(base[2]), np.sin(base[2])]))
        if self._inst().kind == "door":
            back = max(-0.15, min(0.0, 2.0 * (ahead - self.DOOR_NEAR)))
            return self._drive(back, self.FOLLOW_GAIN * _wrap(np.arctan2(to_handle[1], to_handle[0]) - base[2]))
        return self._drive(min(0.0, 4.0 * (ahead - self.STANDOFF)), 0.0)


class ChairExpert(_Expert):
    """Pushes the chair's back with both fists towards the goal (see the module docstring)."""

    FIRST_PHASE = "behind"
    PUSH_Y = 0.12  # contact points either side of the back's centre line

    def _contacts(self) -> np.ndarray:
        """``(2, 3)``: points just behind the back's rear face, for arm 0 (-y) then arm 1 (+y)."""
        inst = self.env.instances[0]
        m = _np(self.env.chairs[0].back.pose.to_transformation_matrix()[0])
        local = np.array([[-0.5 * inst.back_t - 0.01, -self.PUSH_Y, 0.04], [-0.5 * inst.back_t - 0.01, self.PUSH_Y, 0.04]])
        return local @ m[:3, :3].T + m[:3, 3]

    def act(self) -> np.ndarray:
        s = self.state
        s.t += 1
        tcps = _np(self.env.tcp_positions()[0])
        contacts = self._contacts()
        chair = _np(self.env.chair_xy()[0])
        goal = _np(self.env.goal[0, :2])
        to_goal = np.r_[goal - chair, 0.0]
        dist = np.linalg.norm(to_goal)
        direction = to_goal / (dist + 1e-9)
        out = []
        if s.phase in ("behind", "reach"):
            # first well behind the back (so the arms never sweep through the chair), then against it
            back_off, lift, next_phase = (0.12, 0.05, "reach") if s.phase == "behind" else (0.03, 0.0, "push")
            wp = contacts - back_off * direction + np.array([0.0, 0.0, lift])
            if np.all(np.linalg.norm(wp - tcps, axis=1) < 0.02) or s.t > 30:
                s.goto(next_phase)
            for k in range(2):
                out += [*move_action(tcps[k], wp[k], 0.04), CLOSED]
            return np.asarray(out, np.float32)
        # push both contacts along the direction to the goal; the arm on the far side of the bearing pushes harder
        forward = np.r_[self.env.chairs[0].seat.pose.to_transformation_matrix()[0, :3, 0].cpu().numpy()[:2], 0.0]
        turn = np.cross(forward, direction)[2]
        for k in range(2):
            gain = 1.0 + (0.8 * turn if k == 0 else -0.8 * turn)
            step = min(0.04, dist) * gain
            out += [*move_action(tcps[k], contacts[k] + step * direction), CLOSED]
        return np.asarray(out, np.float32)


class BucketExpert(_Expert):
    """Pinches the bucket's rim with both hands, lifts, carries and sets it on the env's platform (``PLATFORM_X``, ``PLATFORM_HALF``)."""

    FIRST_PHASE = "above"

    def reset(self) -> None:
        super().reset()
        self._hold: np.ndarray | None = None

    def _rim(self) -> np.ndarray:
        """``(2, 3)``: grasp points on the rim, mid-segment of the wall sides that face -y (arm 0) and +y (arm 1).

        The wall is a polygon: pinching it at a corner slips, so each hand takes the flat side nearest its way.
        """
        inst = self.env.instances[0]
        m = _np(self.env.bucket.pose.to_transformation_matrix()[0])
        yaw = np.arctan2(m[1, 0], m[0, 0])
        angles = yaw + 2 * np.pi * (np.arange(inst.n_sides) + 0.5) / inst.n_sides
        z = m[2, 3] + inst.height - 0.015
        points = []
        for want in (-np.pi / 2, np.pi / 2):
            a = angles[np.argmin(np.abs(np.angle(np.exp(1j * (angles - want)))))]
            points.append([m[0, 3] + inst.radius * np.cos(a), m[1, 3] + inst.radius * np.sin(a), z])
        return np.array(points)

    def act(self) -> np.ndarray:
        s = self.state
        s.t += 1
        tcps = _np(self.env.tcp_positions()[0])
        rim = self._rim()
        grip = OPEN
        if s.phase == "above":
            targets = rim + np.array([0, 0, 0.08])
            if np.all(np.linalg.norm(targets - tcps, axis=1) < 0.015) or s.t > 30:
                s.goto("down")
        elif s.phase == "down":
            targets = rim
            if np.all(np.linalg.norm(targets - tcps, axis=1) < 0.01) or s.t > 20:
                s.goto("close")
        elif s.phase == "close":
            targets, grip = rim, CLOSED
            if s.t > 6:
                s.goto("lift")
                self._hold = tcps.copy()
                self._start_x = float(_np(self.env.bucket.pose.p[0])[0])
        else:
            assert self._hold is not None
            grip = CLOSED
            lift = 2 * self.env.PLATFORM_HALF[2] + 0.06
            dx = self.env.PLATFORM_X - self._start_x
            if s.phase == "lift":
                targets = self._hold + np.array([0, 0, lift])
                if np.all(np.abs(targets[:, 2] - tcps[:, 2]) < 0.015) or s.t > 25:
                    s.goto("carry")
            elif s.phase == "carry":
                targets = self._hold + np.array([dx, 0, lift])
                if np.all(np.linalg.norm(targets - tcps, axis=1) < 0.015) or s.t > 30:
                    s.goto("lower")
            elif s.phase == "lower":
                targets = self._hold + np.array([dx, 0, 2 * self.env.PLATFORM_HALF[2] + 0.005])
                if np.all(np.abs(targets[:, 2] - tcps[:, 2]) < 0.01) or s.t > 25:
                    s.goto("release")
            elif s.phase == "release":
                targets, grip = tcps, OPEN
                if s.t > 5:
                    s.goto("retreat")
            else:
                targets, grip = tcps + np.array([0, 0, 0.05]), OPEN
        out = []
        for k in range(2):
            out += [*move_action(tcps[k], targets[k], 0.04), grip]
        return np.asarray(out, np.float32)


class _MobileTwoArm:
    """Mixin of the mobile two-arm experts: the fixed-base expert's world-frame arm actions turned into the arms'
    frames, after a ``drive`` phase that takes the base to :meth:`_base_goal`, with a base command appended.

    The base command is ManiSkill's ``PDBaseVelController``'s: forward and leftward speed (1 m/s a unit) and turn
    rate (3.14 rad/s a unit), in the base's frame.
    """

    MAX_SPEED, MAX_TURN = 1.0, 3.14
    DRIVE_SPEED = 0.8  # m/s, at most, while driving

    env: Any  # the task, set by the expert class this is mixed into

    def reset(self) -> None:
        # reset() and act() are the expert class's this is mixed into
        super().reset()  # type: ignore[misc]
        self.driving = _Waypoints("drive")

    def _base(self) -> np.ndarray:
        return _np(self.env.base_pose()[0])

    def _base_goal(self) -> np.ndarray:
        raise NotImplementedError

    def _base_command(self, goal: np.ndarray, speed: float) -> np.ndarray:
        """A base action towards ``goal`` ``(x, y, yaw)``, at most ``speed`` m/s."""
        base = self._base()
        c, s = np.cos(base[2]), np.sin(base[2])
        delta = goal[:2] - base[:2]
        v = np.array([c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]]) * 4.0
        n = np.linalg.norm(v)
        if n > speed:
            v *= speed / n
        return np.r_[v / self.MAX_SPEED, np.clip(6.0 * _wrap(goal[2] - base[2]) / self.MAX_TURN, -1, 1)]

    def _to_arm_frames(self, action: np.ndarray) -> np.ndarray:
        """``[move0, grip0, move1, grip1]`` with world-frame moves -> the same in the arms' (the base's) frame."""
        yaw = self._base()[2]
        c, s = np.cos(yaw), np.sin(yaw)
        out = np.array(action, dtype=np.float32)
        for k in (0, 4):
            x, y = out[k], out[k + 1]
            out[k], out[k + 1] = c * x + s * y, -s * x + c * y
        return out

    def act(self) -> np.ndarray:
        d = self.driving
        if d.phase == "drive":
            d.t += 1
            goal = self._base_goal()
            base = self._base()
            near = np.linalg.norm(goal[:2] - base[:2]) < 0.02 and abs(_wrap(goal[2] - base[2])) < 0.03
            if not (near or d.t > 60):
                return np.r_[0, 0, 0, CLOSED, 0, 0, 0, CLOSED, self._base_command(goal, self.DRIVE_SPEED)].astype(np.float32)
            d.goto("work")
        arms = self._to_arm_frames(super().act())  # type: ignore[misc]
        return np.r_[arms, self._base_command(self._base_goal(), self.DRIVE_SPEED)].astype(np.float32)


class MobileChairExpert(_MobileTwoArm, ChairExpert):
    """:class:`ChairExpert` on the mobile base: drives behind the chair, facing the goal, then follows the push.

    The base keeps its arms' feet ``REACH`` behind the back's contact points, heading from the chair to the goal.
    """

    REACH = 0.5  # from the base's centre to the back's contact points (the tucked TCPs are 0.38 m ahead)

    def _base_goal(self) -> np.ndarray:
        chair = _np(self.env.chair_xy()[0])
        to_goal = _np(self.env.goal[0, :2]) - chair
        heading = np.arctan2(to_goal[1], to_goal[0])
        mid = self._contacts().mean(axis=0)[:2]
        return np.r_[mid - self.REACH * np.array([np.cos(heading), np.sin(heading)]), heading]


class MobileBucketExpert(_MobileTwoArm, BucketExpert):
    """:class:`BucketExpert` on the mobile base: drives to the fixed robots' place (the origin, facing +x) and holds there."""

    def _base_goal(self) -> np.ndarray:
        return np.zeros(3)
