# zoo_configs/opencabinetdrawer_tcp.yml without the joint velocities in the state (robot_velocities: false):
# both changes of docs/pointcloud_sampling.md's "The copycat", so that a policy cannot copy the expert's last
# motion and has to read the scene, where the handle's offset from the hand is in the points themselves.
base: opencabinetdrawer_tcp.yml
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot_velocities: false     # state: qpos (9) + TCP pose (7), no qvel
