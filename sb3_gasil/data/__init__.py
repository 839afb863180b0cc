"""Demonstrations: the episode and dataset types, HDF5 reading and writing, ManiSkill's trajectory layout, and the
cache of recorded demos.

:mod:`~sb3_gasil.data.demos` holds the types and files, :mod:`~sb3_gasil.data.maniskill` converts ManiSkill's own
``.h5`` trajectories, :mod:`~sb3_gasil.data.native_obs` reads their point clouds, and
:mod:`~sb3_gasil.data.cache` keeps recorded demos between runs.
"""

from sb3_gasil.data.demos import DemoDataset, Trajectory, load_demos, record_expert_demos, save_demos

__all__ = ["DemoDataset", "Trajectory", "load_demos", "record_expert_demos", "save_demos"]
