"""varoffset for MeshLab users: a filter on a ``pymeshlab.MeshSet`` and a script that writes a MeshLab project.

MeshLab's GUI cannot load Python filters, and pymeshlab cannot talk to a
running MeshLab, so the face is a filter function plus ``python -m
meshlab_plugin``, which saves a ``.mlp`` project to open in MeshLab.

>>> from meshlab_plugin import apply_variable_offset

Importing the package makes numba prefer OpenMP threads to TBB (see
``filter.keep_numba_off_pymeshlab_tbb``): pymeshlab ships an older TBB.
"""

from .filter import (LAYER_INNER, LAYER_MEDIAL, LAYER_OFFSET, VariableOffsetRun, apply_variable_offset,
                     keep_numba_off_pymeshlab_tbb, run_variable_offset)

keep_numba_off_pymeshlab_tbb()

__all__ = ["apply_variable_offset", "run_variable_offset", "VariableOffsetRun", "LAYER_OFFSET", "LAYER_INNER",
           "LAYER_MEDIAL"]
