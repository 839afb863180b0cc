# zoo_configs/opencabinetdrawer.yml with the part-balanced point draw (docs/pointcloud_sampling.md) instead
# of the area draw its committed rows were made with: the same task (GASIL-OpenCabinetDrawer-v0, the fixed
# Panda, 42 train / 10 held-out cabinets), 256 mesh points, networks, cadence and budget, except BC's
# updates (below). Every other setting and its reason: see opencabinetdrawer.yml.
base: ../../../zoo_configs/opencabinetdrawer.yml
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    sampling: balanced          # 171 of the 256 points on the drawer and its handle, each at least 11
  bc:
    n_updates: 10000            # half the area-draw row's 20k (the time it fits in here); set 20000 to compare like for like
