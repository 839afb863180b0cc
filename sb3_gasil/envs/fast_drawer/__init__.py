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

from sb3_gasil.envs.fast_drawer.env import (
    EXPERT_STYLES,
    GRASP_RADIUS_M,
    MAX_STEP_M,
    N_MASKS,
    PRIVILEGED_STATE_DIM,
    PRIVILEGED_STATE_GROUPS,
    ROBOT_STATE_DIM,
    FastDrawerEnv,
)
from sb3_gasil.envs.fast_drawer.experts import FastDrawerExpert, PerInstanceDrawerExpert
from sb3_gasil.envs.fast_drawer.instances import HANDLE_TYPES, DrawerCategory, DrawerInstance, DrawerStrategy

__all__ = ["EXPERT_STYLES", "GRASP_RADIUS_M", "HANDLE_TYPES", "MAX_STEP_M", "N_MASKS", "PRIVILEGED_STATE_DIM",
           "PRIVILEGED_STATE_GROUPS", "ROBOT_STATE_DIM", "DrawerCategory", "DrawerInstance", "DrawerStrategy",
           "FastDrawerEnv", "FastDrawerExpert", "PerInstanceDrawerExpert"]
