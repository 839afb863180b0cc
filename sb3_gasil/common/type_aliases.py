"""Type aliases shared by the project's modules."""

from typing import Union

import numpy as np
import torch as th

#: an observation batch as numpy: one array, or a dict of arrays (point clouds)
NpObs = Union[np.ndarray, dict[str, np.ndarray]]
#: the same as tensors
TensorObs = Union[th.Tensor, dict[str, th.Tensor]]
