"""The ids of the project's envs (importing this loads no simulator)."""

FAST_DRAWER_ID = "GASIL-FastDrawer-v0"
MANISKILL_TASK_IDS = ("GASIL-OpenCabinetDrawer-v0", "GASIL-OpenCabinetDoor-v0", "GASIL-PushChair-v0", "GASIL-MoveBucket-v0")
