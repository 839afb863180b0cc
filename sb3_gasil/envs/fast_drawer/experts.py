"""FastDrawer's scripted experts: they read only what :class:`~sb3_gasil.envs.fast_drawer.env.FastDrawerEnv` offers one."""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_gasil.envs.fast_drawer.instances import DrawerStrategy


def _limit(delta: np.ndarray, gain: float) -> np.ndarray:
    """``delta`` scaled down to a largest entry of ``gain`` where it is larger."""
    norm = np.max(np.abs(delta))
    return delta * (gain / norm) if norm > gain else delta


class FastDrawerExpert:
    """The per-instance scripted expert of ``FastDrawerEnv``, on privileged state.

    The strategy depends on the instance: a horizontal bar is approached straight
    at its middle, a vertical bar at the height nearest the gripper, a knob slowly
    in a final fine approach; low drawers are approached from above.
    """

    FIRST_PHASE = "approach"

    def __init__(self, env: Any) -> None:
        self.env = env
        self.reset()

    def reset(self) -> None:
        self.phase = self.FIRST_PHASE

    def act(self) -> np.ndarray:
        env = self.env
        inst = env.instance
        axis = env.pull_axis
        pos = env.pos
        if env.grasped:
            self.phase = "pull"
        if self.phase == "pull":
            if not env.grasped:  # lost the handle: start again
                self.phase = "approach"
            else:
                remaining = 0.97 * inst.travel - env.q
                step = np.clip(remaining / env.MAX_STEP_M, 0.0, 1.0)
                return np.concatenate([axis * step, [1.0]]).astype(np.float32)

        handle, _ = env.closest_handle_point(pos)
        if inst.handle_type == "hbar":
            a, b = env.handle_segment()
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
            if np.linalg.norm(handle - pos) < 0.6 * env.GRASP_RADIUS_M:
                return np.array([0.0, 0.0, 0.0, 1.0], np.float32)
        gain = 0.5 if (inst.handle_type == "knob" and self.phase == "insert") else 1.0
        return np.concatenate([_limit((target - pos) / env.MAX_STEP_M, gain), [-1.0]]).astype(np.float32)


class PerInstanceDrawerExpert(FastDrawerExpert):
    """The hard variant's expert: one :class:`DrawerStrategy` per instance, noise from the env's seeded generator.

    Phases: detour waypoint, pre-grasp point on the strategy's side, in to the grasp point, close,
    pull at the strategy's speed, leaning its way. Losing the handle starts it again.
    """

    FIRST_PHASE = "detour"

    def _grasp_point(self, strategy: DrawerStrategy) -> np.ndarray:
        a, b = self.env.handle_segment()
        return a if self.env.instance.handle_type == "knob" else a + strategy.grasp_t * (b - a)

    def act(self) -> np.ndarray:
        env = self.env
        inst = env.instance
        strategy = DrawerStrategy.of(inst, env.category.category_seed)
        rot = env.rotation
        if env.grasped:
            self.phase = "pull"
        if self.phase == "pull" and not env.grasped:
            self.phase = "pre"  # lost the handle: come in again
        if self.phase == "pull":
            remaining = 0.97 * inst.travel - env.q
            along = np.clip(remaining / env.MAX_STEP_M, 0.0, strategy.pull_gain)
            sideways = rot @ np.array([0.0, *strategy.pull_lean])
            motion = env.pull_axis * along + sideways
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
            if np.linalg.norm(grasp - env.pos) < 0.5 * env.GRASP_RADIUS_M:
                return np.array([0.0, 0.0, 0.0, 1.0], np.float32)
        gain = strategy.approach_gain if self.phase != "insert" else min(strategy.approach_gain, 0.5)
        delta = _limit((target - env.pos) / env.MAX_STEP_M, gain)
        # Near the handle, noise would knock the hand off its line: it is damped there.
        return self._with_noise(delta, close=False, strategy=strategy, damp=self.phase == "insert")

    def _with_noise(self, motion: np.ndarray, close: bool, strategy: DrawerStrategy, damp: bool = False) -> np.ndarray:
        sigma = strategy.noise * (0.3 if damp else 1.0) * self.env.expert_noise_scale
        noisy = motion + self.env.np_random.normal(0.0, sigma, size=3)
        return np.concatenate([np.clip(noisy, -1.0, 1.0), [1.0 if close else -1.0]]).astype(np.float32)
