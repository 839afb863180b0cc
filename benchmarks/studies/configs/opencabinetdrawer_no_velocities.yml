# zoo_configs/opencabinetdrawer_balanced.yml without the joint velocities in the point-cloud observation's
# state (robot_velocities: false; docs/pointcloud_sampling.md, "The copycat"): joint positions and the TCP
# pose only, so that a policy cannot copy the expert's last motion from them and has to read the scene.
base: opencabinetdrawer_balanced.yml
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot_velocities: false     # state: qpos (9) + TCP pose (7), no qvel
