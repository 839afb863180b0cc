# zoo_configs/opencabinetdrawer_balanced.yml with the points measured from the gripper (point_origin: tcp,
# docs/pointcloud_sampling.md, "Points from the hand"): each point minus the TCP's position, the world's axes.
base: opencabinetdrawer_balanced.yml
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    point_origin: tcp           # where the handle is from the hand, read off its points
