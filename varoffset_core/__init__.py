"""varoffset: variable offset computation space around injection-molded parts.

The offset follows the part's local wall thickness and is cut along the outer
medial axis, after Stappen et al., "Variable Offset Computation Space for
Automatic Cooling Dimensioning" (2022). Lengths are millimetres throughout.

>>> from varoffset_core import OffsetParams, compute_offset
"""

import os as _os

if not any(name.startswith("NUMBA_THREADING_LAYER") for name in _os.environ):
    # pymeshlab bundles an older TBB than numba wants; prefer OpenMP so that the
    # compiled kernels run the same whether or not pymeshlab was imported first.
    import numba as _numba

    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

from .errors import (Cancelled, GeometryCheckError, InputError, MemoryBudgetError, ParameterError,
                     VarOffsetError)
from .grid import VoxelGrid
from .params import OffsetParams
from .pipeline import OffsetResult, compute_offset

__all__ = ["OffsetParams", "OffsetResult", "compute_offset", "VoxelGrid", "VarOffsetError", "InputError",
           "ParameterError", "MemoryBudgetError", "GeometryCheckError", "Cancelled"]
__version__ = "0.1.0"
