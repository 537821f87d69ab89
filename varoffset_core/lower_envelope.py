"""Separable lower envelopes of parabolas (Felzenszwalb & Huttenlocher).

For values ``f`` given at positions ``p`` on a line, the transform is
``g(x) = min_k (x - p_k)² + f_k`` at every integer node ``x``, together with
the label of the minimising parabola. Applied along x, y and z in turn it
gives exact Euclidean distance transforms (``f = 0`` at seeds) and exact power
transforms ``min_i |x - c_i|² - r_i²`` of sphere sets, in O(nodes) whatever
the radii (Felzenszwalb & Huttenlocher, "Distance transforms of sampled
functions", Theory of Computing 8, 2012, doi:10.4086/toc.2012.v008a019).

Positions need not be integers: a first pass may take parabolas with real
vertices, which is how sphere centres that lie on grid lines but between nodes
enter exactly. All quantities here are in voxel units.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _envelope(pos, val, lab, m, n, out_val, out_lab, vtx, z):
    """Lower envelope of ``m`` parabolas (sorted ``pos``) sampled at nodes 0..n-1 (see ``_envelope_span``)."""
    _envelope_span(pos, val, lab, m, 0, n, out_val, out_lab, vtx, z)


@njit(cache=True)
def _envelope_span(pos, val, lab, m, first, n, out_val, out_lab, vtx, z):
    """Lower envelope of ``m`` parabolas (sorted ``pos``) sampled at nodes first..first + n - 1.

    Felzenszwalb & Huttenlocher's stack: ``vtx[0..k]`` are the parabolas of the envelope so far, left to
    right, and parabola ``vtx[j]`` is lowest between ``z[j]`` and ``z[j + 1]``. Writes ``out_val`` and
    ``out_lab`` (n,), node ``first + t`` at ``t``; inf and -1 everywhere if ``m`` is 0.
    """
    k = -1
    for q in range(m):
        # the intersection of parabolas q and v is at ((f_q + p_q²) - (f_v + p_v²)) / (2 (p_q - p_v))
        fq = val[q] + pos[q] * pos[q]
        placed = False
        while k >= 0:
            v = vtx[k]
            # two vertices at the same position (real positions may repeat): the formula would divide by
            # zero; the lower parabola hides the other everywhere
            if pos[q] == pos[v]:
                if val[q] >= val[v]:
                    placed = True
                    break
                k -= 1
                continue
            s = (fq - (val[v] + pos[v] * pos[v])) / (2.0 * (pos[q] - pos[v]))
            # q is lower than v all over v's interval: v leaves the envelope
            if s <= z[k]:
                k -= 1
                continue
            k += 1
            vtx[k] = q
            z[k] = s
            z[k + 1] = np.inf
            placed = True
            break
        # the stack emptied: q is lowest from -inf (the algorithm's start, folded into the loop)
        if not placed:
            k = 0
            vtx[0] = q
            z[0] = -np.inf
            z[1] = np.inf
    if k < 0:
        for t in range(n):
            out_val[t] = np.inf
            out_lab[t] = -1
        return
    # one sweep over the nodes: intervals and nodes both increase
    j = 0
    for t in range(n):
        x = first + t
        while z[j + 1] < x:
            j += 1
        v = vtx[j]
        d = x - pos[v]
        out_val[t] = d * d + val[v]
        out_lab[t] = lab[v]


LINE_BLOCK = 16
"""Lines a pass gathers at once: along x and y a line's nodes lie a plane or a row apart, while neighbouring
lines' nodes lie side by side, so 16 lines read and write whole cache lines (64 bytes of int32 or float32)
where one line alone would use 4 bytes of each."""


@njit(cache=True, parallel=True)
def _grid_pass(values, labels, lines_contiguous):
    """Transform along the last axis of (a, b, n) arrays, in place.

    Lines (i, j .. j + LINE_BLOCK - 1, :) are gathered into a block and transformed there. With
    ``lines_contiguous`` (the last axis has unit stride) a block is read line by line, otherwise node by
    node across its lines (then the second axis has unit stride, and each node of the block is one run).
    """
    na, nb, n = values.shape
    n_blocks = (nb + LINE_BLOCK - 1) // LINE_BLOCK
    for task in prange(na * n_blocks):
        i = task // n_blocks
        j0 = (task % n_blocks) * LINE_BLOCK
        lines = min(LINE_BLOCK, nb - j0)
        block_val = np.empty((LINE_BLOCK, n))
        block_lab = np.empty((LINE_BLOCK, n), np.int64)
        pos = np.empty(n)
        val = np.empty(n)
        lab = np.empty(n, np.int64)
        vtx = np.empty(n, np.int64)
        z = np.empty(n + 1)
        if lines_contiguous:
            for b in range(lines):
                for x in range(n):
                    block_val[b, x] = values[i, j0 + b, x]
                    block_lab[b, x] = labels[i, j0 + b, x]
        else:
            for x in range(n):
                for b in range(lines):
                    block_val[b, x] = values[i, j0 + b, x]
                    block_lab[b, x] = labels[i, j0 + b, x]
        for b in range(lines):
            # only the nodes that carry a parabola enter the stack; a line with none keeps its inf
            m = 0
            for x in range(n):
                f = block_val[b, x]
                if f < np.inf:
                    pos[m] = x
                    val[m] = f
                    lab[m] = block_lab[b, x]
                    m += 1
            if m > 0:
                _envelope(pos, val, lab, m, n, block_val[b], block_lab[b], vtx, z)
        if lines_contiguous:
            for b in range(lines):
                for x in range(n):
                    values[i, j0 + b, x] = block_val[b, x]
                    labels[i, j0 + b, x] = block_lab[b, x]
        else:
            for x in range(n):
                for b in range(lines):
                    values[i, j0 + b, x] = block_val[b, x]
                    labels[i, j0 + b, x] = block_lab[b, x]


def transform_axis(values: np.ndarray, labels: np.ndarray, axis: int) -> None:
    """One separable pass along ``axis``, in place.

    Parameters
    ----------
    values : (nx, ny, nz) float32 or float64
        ``f`` at the nodes, ``inf`` where no parabola starts; overwritten by ``g``.
    labels : (nx, ny, nz) int32 or int64
        Label of the parabola each value came from; overwritten likewise.
    axis : {0, 1, 2}
    """
    # a view with ``axis`` last, which ``_grid_pass`` transforms along; no copy
    order = [a for a in range(3) if a != axis] + [axis]
    view_values, view_labels = values.transpose(order), labels.transpose(order)
    _grid_pass(view_values, view_labels, view_values.strides[2] == view_values.itemsize)


@njit(cache=True, parallel=True)
def parallel_fill(array, value):
    """``array[:] = value`` on all threads (a flat array, in place).

    For new arrays: writing their pages the first time (the kernel's page faults) is most of the cost
    of ``np.full``, and one thread alone takes them in turn.
    """
    for f in prange(array.shape[0]):
        array[f] = value


@njit(cache=True, parallel=True)
def _seed_arrays(labels, values):
    for f in prange(labels.shape[0]):
        values[f] = 0.0 if labels[f] >= 0 else np.inf


def nearest_seed_label(seed_labels: np.ndarray, overwrite: bool = False, return_work: bool = False):
    """The label of the nearest seed (Euclidean, voxel metric) for every node.

    Parameters
    ----------
    seed_labels : (nx, ny, nz) int32
        A label at the seeds, -1 elsewhere; at least one seed.
    overwrite : bool
        Transform ``seed_labels`` itself (C-ordered int32) instead of a copy.
    return_work : bool
        Also return the (nx, ny, nz) float32 work array (squared distances in
        voxel units²), for the caller to reuse as a buffer.

    Returns
    -------
    (nx, ny, nz) int32, or (labels, work) with ``return_work``

    Examples
    --------
    >>> s = np.full((3, 1, 1), -1, np.int32); s[0] = 7
    >>> nearest_seed_label(s).ravel()
    array([7, 7, 7], dtype=int32)
    """
    usable = overwrite and seed_labels.dtype == np.int32 and seed_labels.flags.c_contiguous
    labels = seed_labels if usable else np.array(seed_labels, dtype=np.int32, copy=True)
    values = np.empty(labels.shape, np.float32)
    _seed_arrays(labels.ravel(), values.ravel())
    for axis in (2, 1, 0):
        transform_axis(values, labels, axis)
    return (labels, values) if return_work else labels


def nearest_seed(seeds: np.ndarray) -> np.ndarray:
    """Flat index of the nearest seed node (Euclidean, voxel metric) for every node.

    Parameters
    ----------
    seeds : (nx, ny, nz) bool
        At least one True.

    Returns
    -------
    (nx, ny, nz) int32
        C-order flat index of the nearest seed.

    Examples
    --------
    >>> s = np.zeros((3, 1, 1), bool); s[0] = True
    >>> nearest_seed(s).ravel()
    array([0, 0, 0], dtype=int32)
    """
    values = np.where(seeds, np.float32(0), np.float32(np.inf))
    labels = np.where(seeds, np.arange(seeds.size, dtype=np.int32).reshape(seeds.shape), np.int32(-1))
    for axis in (2, 1, 0):
        transform_axis(values, labels, axis)
    return labels


# --- label-only transforms of sphere sets ---------------------------------------------------------------------
#
# For spheres, the value a transform carries at a node is always the power of the sphere it labels there,
# |n - c|² + f with c the sphere's centre and f = -r² (voxel units): a label at a node came from a parabola
# whose centre shares the node's coordinates along every axis not transformed yet. So the value can be
# recomputed from the label when it is needed and only the labels (4 bytes a node) are stored.


@njit(cache=True, inline="always")
def _power_at(centres, heights, lab, a, b, c):
    """Power of sphere ``lab`` at the node (a, b, c) (voxel units)."""
    da = a - centres[lab, 0]
    db = b - centres[lab, 1]
    dc = c - centres[lab, 2]
    return da * da + db * db + dc * dc + heights[lab]


@njit(cache=True, parallel=True)
def _label_grid_pass(labels, centres, heights, axes, shift, by_line):
    """Transform along the last axis of (a, b, n) labels, in place, the values recomputed from the labels.

    ``labels`` is a view of the grid's labels with the axes ``axes`` (3,) in this order; its node
    (i, j, x) is the grid node whose index along ``axes[0]`` is i + ``shift[axes[0]]``, and so on (the
    centres are in the grid's axes). Lines are taken LINE_BLOCK at a time and gathered as in ``_grid_pass``
    (``by_line`` as its ``lines_contiguous``). The gather and scatter loops are written out in both: numba
    helpers for them, inlined or not, made ``_grid_pass`` a quarter slower.
    """
    na, nb, n = labels.shape
    n_blocks = (nb + LINE_BLOCK - 1) // LINE_BLOCK
    for task in prange(na * n_blocks):
        i = task // n_blocks
        j0 = (task % n_blocks) * LINE_BLOCK
        lines = min(LINE_BLOCK, nb - j0)
        node = np.empty(3, np.int64)
        node[axes[0]] = i + shift[axes[0]]
        block = np.empty((LINE_BLOCK, n), np.int64)
        pos = np.empty(n)
        val = np.empty(n)
        lab = np.empty(n, np.int64)
        out_val = np.empty(n)
        vtx = np.empty(n, np.int64)
        z = np.empty(n + 1)
        if by_line:
            for b in range(lines):
                for x in range(n):
                    block[b, x] = labels[i, j0 + b, x]
        else:
            for x in range(n):
                for b in range(lines):
                    block[b, x] = labels[i, j0 + b, x]
        for b in range(lines):
            node[axes[1]] = j0 + b + shift[axes[1]]
            m = 0
            for x in range(n):
                k = block[b, x]
                if k >= 0:
                    node[axes[2]] = x + shift[axes[2]]
                    pos[m] = x
                    val[m] = _power_at(centres, heights, k, node[0], node[1], node[2])
                    lab[m] = k
                    m += 1
            if m > 0:
                _envelope(pos, val, lab, m, n, out_val, block[b], vtx, z)
        if by_line:
            for b in range(lines):
                for x in range(n):
                    labels[i, j0 + b, x] = block[b, x]
        else:
            for x in range(n):
                for b in range(lines):
                    labels[i, j0 + b, x] = block[b, x]


def label_transform_axis(labels: np.ndarray, centres: np.ndarray, heights: np.ndarray, axis: int,
                         shift=(0, 0, 0)) -> None:
    """One separable pass of a sphere set's power transform along ``axis``, on labels alone, in place.

    Parameters
    ----------
    labels : (nx, ny, nz) int32
        The sphere of least power found so far at each node, -1 where none;
        overwritten by the pass's.
    centres : (N, 3) float64
        Sphere centres in voxel units (node indices, fractional along the axis of the sample's line).
    heights : (N,) float64
        ``-r²`` in voxel units².
    axis : {0, 1, 2}
    shift : (3,) int
        Node indices of ``labels[0, 0, 0]`` in the grid of ``centres`` (for a slab of it).

    Examples
    --------
    >>> labels = np.full((5, 1, 1), -1, np.int32); labels[1, 0, 0] = 0; labels[4, 0, 0] = 1
    >>> label_transform_axis(labels, np.array([[1.0, 0, 0], [4.0, 0, 0]]), np.array([-4.0, -1.0]), 0)
    >>> labels.ravel()
    array([0, 0, 0, 0, 1], dtype=int32)
    """
    # a view with ``axis`` last and, of the other two, the one of highest index next to it, as
    # ``transform_axis`` takes it
    axes = [a for a in range(3) if a != axis] + [int(axis)]
    view = labels.transpose(axes)
    _label_grid_pass(view, np.ascontiguousarray(centres, dtype=np.float64),
                     np.ascontiguousarray(heights, dtype=np.float64), np.asarray(axes, dtype=np.int64),
                     np.asarray(shift, dtype=np.int64), view.strides[2] == view.itemsize)


@njit(cache=True, parallel=True)
def _line_labels(line_a, line_b, pos, val, lab, starts, first, n, labels):
    """The labels of the envelope of each line's parabolas (run ``starts[s]:starts[s + 1]`` of the sorted
    arrays) on nodes first..first + n - 1 of its line."""
    for s in prange(starts.shape[0] - 1):
        lo = starts[s]
        hi = starts[s + 1]
        m = hi - lo
        out_val = np.empty(n)
        out_lab = np.empty(n, np.int64)
        vtx = np.empty(m, np.int64)
        z = np.empty(m + 1)
        _envelope_span(pos[lo:hi], val[lo:hi], lab[lo:hi], m, first, n, out_val, out_lab, vtx, z)
        a = line_a[lo]
        b = line_b[lo]
        for x in range(n):
            labels[a, b, x] = out_lab[x]


class LineSpheres(NamedTuple):
    """Spheres whose centres lie on grid lines along ``axis``, sorted by line, then along it.

    Attributes
    ----------
    axis : int
    line : (m, 2) int64
        Node indices of each sphere's line along the two other axes, in increasing axis order.
    centres : (m,) float64
        Centre positions along ``axis``, voxel units.
    heights : (m,) float64
        ``-r²``, voxel units².
    labels : (m,) int64
        The spheres' labels (rows of the ``centres`` array the later passes take).
    """

    axis: int
    line: np.ndarray
    centres: np.ndarray
    heights: np.ndarray
    labels: np.ndarray


def line_spheres(axis: int, line_index, centres, heights, labels) -> LineSpheres:
    """The spheres on lines along ``axis`` (arguments as ``LineSpheres``' attributes), sorted once."""
    line_index = np.asarray(line_index, dtype=np.int64).reshape(-1, 2)
    # by line, then by position along it, as ``_envelope`` needs them; each line is one run
    order = np.lexsort((np.asarray(centres), line_index[:, 1], line_index[:, 0]))
    return LineSpheres(int(axis), np.ascontiguousarray(line_index[order]),
                       np.ascontiguousarray(np.asarray(centres, dtype=np.float64)[order]),
                       np.ascontiguousarray(np.asarray(heights, dtype=np.float64)[order]),
                       np.ascontiguousarray(np.asarray(labels, dtype=np.int64)[order]))


def fill_sphere_labels(spheres: LineSpheres, out: np.ndarray, corner=(0, 0, 0)) -> np.ndarray:
    """First pass, labels only, of ``spheres`` into ``out``, which holds the nodes from ``corner`` on.

    Parameters
    ----------
    spheres : LineSpheres
    out : (ax, ay, az) C-ordered int32
        Overwritten: the sphere of least power on lines that hold spheres, -1 elsewhere.
    corner : (3,) int
        Node indices in the whole grid of ``out[0, 0, 0]`` (a slab of the grid); spheres on lines
        outside ``out`` are left out.

    Returns
    -------
    out
    """
    if not (out.flags.c_contiguous and out.ndim == 3 and out.dtype == np.int32):
        raise ValueError("out must be a C-ordered 3-d int32 array")
    axis = spheres.axis
    others = [a for a in range(3) if a != axis]
    parallel_fill(out.reshape(-1), np.int32(-1))
    line = spheres.line - np.array([corner[others[0]], corner[others[1]]], dtype=np.int64)
    within = ((line[:, 0] >= 0) & (line[:, 0] < out.shape[others[0]])
              & (line[:, 1] >= 0) & (line[:, 1] < out.shape[others[1]]))
    if not within.any():
        return out
    if not within.all():
        line = line[within]
        centres, heights, labels = spheres.centres[within], spheres.heights[within], spheres.labels[within]
    else:
        centres, heights, labels = spheres.centres, spheres.heights, spheres.labels
    key = line[:, 0] * out.shape[others[1]] + line[:, 1]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1], True])
    _line_labels(np.ascontiguousarray(line[:, 0]), np.ascontiguousarray(line[:, 1]), centres, heights, labels,
                 starts.astype(np.int64), int(corner[axis]), out.shape[axis], out.transpose(others + [axis]))
    return out


@njit(cache=True, parallel=True)
def _merge_labels(labels, other, centres, heights, shift):
    nx, ny, nz = labels.shape
    for i in prange(nx):
        gi = i + shift[0]
        for j in range(ny):
            gj = j + shift[1]
            for k in range(nz):
                b = other[i, j, k]
                if b < 0:
                    continue
                a = labels[i, j, k]
                gk = k + shift[2]
                if a < 0 or _power_at(centres, heights, b, gi, gj, gk) < _power_at(centres, heights, a, gi, gj, gk):
                    labels[i, j, k] = b


def minimum_label_into(labels: np.ndarray, other: np.ndarray, centres: np.ndarray, heights: np.ndarray,
                       shift=(0, 0, 0)) -> None:
    """Where sphere ``other`` has less power than sphere ``labels`` at a node, take it (in place).

    Parameters
    ----------
    labels, other : (nx, ny, nz) int32
        -1 where no sphere; ``labels`` may be a view (a slab of a larger grid).
    centres : (N, 3) float64, voxel units
    heights : (N,) float64, voxel units²
    shift : (3,) int
        Node indices of ``labels[0, 0, 0]`` in the grid of ``centres``.
    """
    _merge_labels(labels, other, np.ascontiguousarray(centres, dtype=np.float64),
                  np.ascontiguousarray(heights, dtype=np.float64), np.asarray(shift, dtype=np.int64))
