"""The dense first pass of the sphere union, the reference the label-only transform is tested against.

The core keeps labels only (``lower_envelope.line_spheres``, ``label_transform_axis``); these functions
keep full value and label grids, as the dense pipeline did, so that tests can compare the two on small
random inputs. They reuse the core's envelope kernel (``lower_envelope._envelope``).
"""

import numpy as np
from numba import njit, prange

from varoffset_core.lower_envelope import _envelope, parallel_fill


@njit(cache=True, parallel=True)
def _line_pass(line_a, line_b, pos, val, lab, starts, n, values, labels):
    """The envelope of each line's parabolas (run ``starts[s]:starts[s + 1]`` of the sorted arrays) on its nodes."""
    for s in prange(starts.shape[0] - 1):
        lo = starts[s]
        hi = starts[s + 1]
        m = hi - lo
        out_val = np.empty(n)
        out_lab = np.empty(n, np.int64)
        vtx = np.empty(m, np.int64)
        z = np.empty(m + 1)
        _envelope(pos[lo:hi], val[lo:hi], lab[lo:hi], m, n, out_val, out_lab, vtx, z)
        a = line_a[lo]
        b = line_b[lo]
        for x in range(n):
            values[a, b, x] = out_val[x]
            labels[a, b, x] = out_lab[x]


def parabolas_on_lines(shape, axis: int, line_index, positions, values, labels, dtype=np.float32):
    """First pass for parabolas whose vertices lie on grid lines, between nodes.

    Parameters
    ----------
    shape : (3,) int
        Grid shape.
    axis : {0, 1, 2}
        Direction of the lines.
    line_index : (m, 2) int
        Node indices of each parabola's line along the two other axes, in
        increasing axis order.
    positions : (m,) float
        Vertex positions along ``axis``, in voxel units.
    values : (m,) float
        Vertex heights (for spheres ``-r²`` in voxel units²).
    labels : (m,) int
        Labels carried along.
    dtype : numpy dtype
        Of the returned values.

    Returns
    -------
    values : (nx, ny, nz) C-ordered ndarray of ``dtype``
        ``min_k (x - p_k)² + f_k`` on lines that hold parabolas, ``inf`` elsewhere.
    labels : (nx, ny, nz) C-ordered int32
        Label of the minimising parabola, -1 where none.
    """
    shape = tuple(int(s) for s in shape)
    out_values, out_labels = np.empty(shape, dtype=dtype), np.empty(shape, dtype=np.int32)
    parallel_fill(out_values.reshape(-1), np.inf)
    parallel_fill(out_labels.reshape(-1), np.int32(-1))
    others = [a for a in range(3) if a != axis]
    view_values, view_labels = out_values.transpose(others + [axis]), out_labels.transpose(others + [axis])
    line_index = np.asarray(line_index, dtype=np.int64).reshape(-1, 2)
    if line_index.shape[0]:
        # by line, then by position along it, as ``_envelope`` needs them; each line is one run
        key = line_index[:, 0] * shape[others[1]] + line_index[:, 1]
        order = np.lexsort((np.asarray(positions), key))
        key = key[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1], True])
        _line_pass(line_index[order, 0], line_index[order, 1],
                   np.ascontiguousarray(np.asarray(positions, dtype=np.float64)[order]),
                   np.ascontiguousarray(np.asarray(values, dtype=np.float64)[order]),
                   np.ascontiguousarray(np.asarray(labels, dtype=np.int64)[order]),
                   starts.astype(np.int64), shape[axis], view_values, view_labels)
    return out_values, out_labels


@njit(cache=True, parallel=True)
def minimum_into(values, labels, other_values, other_labels):
    """Where ``other_values < values``, take the other value and label (flat C-ordered arrays, in place)."""
    for f in prange(values.shape[0]):
        if other_values[f] < values[f]:
            values[f] = other_values[f]
            labels[f] = other_labels[f]
