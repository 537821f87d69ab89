"""The outer medial axis of the part on the voxel grid (paper Section 5.2).

1. The discrete Laplacian (unit spacing) of the outside distance in voxel
   units. On a ridge between parallel walls or on the bisector of a 90°
   concave corner it reads about -2 (-1 on each of two voxels when the ridge
   falls between them); smooth concave curvature of radius ρ reads only about
   ``-h/ρ``, so bores and gentle fillets are left alone by the default
   threshold of -0.5 (Xia et al., after the paper's reference [39]). A voxel
   below the threshold counts, and so does a voxel below half of it next to
   one that is (``ridge_voxels``), so a ridge drifting across the grid stays
   one unbroken sheet.
2. Three dilations, then three erosions (6-connected), to close small holes.
3. The clamp: only voxels at least ``min_distance`` from the part are kept
   (paper Figure 10d).
4. *Stair-connect* (paper Figure 13): wherever two medial voxels touch only
   along an edge, the step between them is filled, once for each pair of axes,
   rising and falling (six directions), and likewise for corner-only contacts,
   until no medial voxel is only edge- or corner-connected. Of the two voxels
   that can fill a step, the one farther from the part is taken; a fill may
   reach one voxel below the clamp, no nearer, and a step that cannot be
   filled is cut instead (its voxel nearer the part is dropped). This runs after the clamp
   (the paper clamps last) because the clamp's own edge would otherwise leave
   new edge-only steps, and those open tunnels through the cut.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


def outside_laplacian(sdf: np.ndarray, voxel_size: float) -> np.ndarray:
    """Seven-point Laplacian of the signed distance in voxel units.

    Parameters
    ----------
    sdf : (nx, ny, nz) float, mm
    voxel_size : float, mm

    Returns
    -------
    (nx, ny, nz) float32
        0 on the grid border.

    Examples
    --------
    >>> x = np.abs(np.arange(-3, 4, dtype=float))[:, None, None] * np.ones((1, 3, 3))
    >>> float(outside_laplacian(-x + 3, 1.0)[3, 1, 1])
    -2.0
    """
    d = np.asarray(sdf, dtype=np.float32) / np.float32(voxel_size)
    lap = np.zeros_like(d)
    core = (slice(1, -1),) * 3
    centre = d[core]
    for axis in range(3):
        lo = [slice(1, -1)] * 3
        hi = [slice(1, -1)] * 3
        lo[axis] = slice(0, -2)
        hi[axis] = slice(2, None)
        lap[core] += d[tuple(lo)] + d[tuple(hi)]
    lap[core] -= 6.0 * centre
    return lap


def ridge_voxels(lap: np.ndarray, threshold: float) -> np.ndarray:
    """Voxels on a ridge of the distance: below the threshold, or below half of it beside one that is.

    A ridge that falls between two voxel centres splits its Laplacian between
    them; where it drifts across the grid (a curved medial sheet) the share of
    the weaker voxel alternates, and a plain threshold leaves every other voxel
    out — a perforated sheet, and a tunnel through the cut at every hole. So a
    voxel also counts when it reads below half the threshold and a
    face-neighbour reads below the threshold (one step of hysteresis).
    Isolated weak readings (smooth concave curvature) stay out.

    Parameters
    ----------
    lap : (nx, ny, nz) float32
        Laplacian in voxel units.
    threshold : float
        Negative.

    Returns
    -------
    (nx, ny, nz) bool

    Examples
    --------
    >>> lap = np.zeros((5, 1, 1), np.float32); lap[1:4, 0, 0] = (-1.0, -0.3, -0.2)
    >>> ridge_voxels(lap, -0.5).ravel()
    array([False,  True,  True, False, False])
    """
    strong = lap < threshold
    beside = np.zeros_like(strong)
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        beside[tuple(lo)] |= strong[tuple(hi)]
        beside[tuple(hi)] |= strong[tuple(lo)]
    return strong | (beside & (lap < 0.5 * threshold))


@njit(cache=True, inline="always")
def _laplacian_at(d, i, j, k, h):
    """The seven-point Laplacian of ``d / h`` at an interior node, in float32 like ``outside_laplacian``."""
    # each term divided by h, as outside_laplacian divides the grid before summing: the same float32
    # roundings, so the one-pass kernel picks exactly the voxels the grid version would
    total = np.float32(0.0)
    total += d[i - 1, j, k] / h + d[i + 1, j, k] / h
    total += d[i, j - 1, k] / h + d[i, j + 1, k] / h
    total += d[i, j, k - 1] / h + d[i, j, k + 1] / h
    return total - np.float32(6.0) * (d[i, j, k] / h)


@njit(cache=True, parallel=True)
def _ridge_outside(sdf, h, threshold, out):
    """``ridge_voxels(outside_laplacian(sdf)) & (sdf > 0)`` in one pass, without the Laplacian grid."""
    nx, ny, nz = sdf.shape
    half = np.float32(0.5) * threshold
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                out[i, j, k] = False
                if i == 0 or j == 0 or k == 0 or i == nx - 1 or j == ny - 1 or k == nz - 1:
                    continue
                # the outer medial axis: voxels outside the part only
                if not sdf[i, j, k] > 0:
                    continue
                lap = _laplacian_at(sdf, i, j, k, h)
                if lap < threshold:
                    out[i, j, k] = True
                    continue
                if not lap < half:
                    continue
                found = False
                # a weak voxel counts beside a strong one (the hysteresis of ridge_voxels); the border
                # reads 0 in outside_laplacian, never strong, whatever sdf does there
                for di, dj, dk in ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)):
                    a, b, c = i + di, j + dj, k + dk
                    if a == 0 or b == 0 or c == 0 or a == nx - 1 or b == ny - 1 or c == nz - 1:
                        continue
                    if _laplacian_at(sdf, a, b, c, h) < threshold:
                        found = True
                        break
                out[i, j, k] = found


@njit(cache=True, inline="always")
def _combine_row(out, row, erode):
    """``out`` |= ``row`` (a dilation) or ``out`` &= ``row`` (an erosion), over uint8 rows."""
    if erode:
        for k in range(out.shape[0]):
            out[k] &= row[k]
    else:
        for k in range(out.shape[0]):
            out[k] |= row[k]


@njit(cache=True, parallel=True)
def _grow6(src, dst, erode):
    """One step of 6-connected dilation (or, with ``erode``, erosion with everything beyond the border set).

    ``src`` and ``dst`` are (nx, ny, nz) uint8 of 0 and 1. Each row of ``dst`` is the or (the and) of the
    row and its six neighbours' rows, whole rows at a time, which vectorises. Beyond the border counts as
    unset for a dilation and as set for an erosion (ndimage's border_value=1), so neighbours there are
    left out: an erosion never eats in from the border.
    """
    nx, ny, nz = src.shape
    for i in prange(nx):
        for j in range(ny):
            out = dst[i, j]
            row = src[i, j]
            out[:] = row
            if nz > 1:
                _combine_row(out[1:], row[:-1], erode)
                _combine_row(out[:-1], row[1:], erode)
            if i > 0:
                _combine_row(out, src[i - 1, j], erode)
            if i < nx - 1:
                _combine_row(out, src[i + 1, j], erode)
            if j > 0:
                _combine_row(out, src[i, j - 1], erode)
            if j < ny - 1:
                _combine_row(out, src[i, j + 1], erode)


def close_cross(mask: np.ndarray, iterations: int) -> np.ndarray:
    """Morphological closing with the 6-connected cross: ``iterations`` dilations, then as many erosions.

    The same as ``ndimage.binary_erosion(ndimage.binary_dilation(mask, cross, iterations), cross,
    iterations, border_value=1)``, in parallel passes.

    Parameters
    ----------
    mask : (nx, ny, nz) bool
    iterations : int

    Returns
    -------
    (nx, ny, nz) bool

    Examples
    --------
    >>> m = np.zeros((7, 7, 1), bool); m[1:6, 1:6] = True; m[3, 3] = False
    >>> bool(close_cross(m, 1)[3, 3, 0])
    True
    """
    src = np.ascontiguousarray(mask, dtype=bool).copy().view(np.uint8)
    dst = np.empty_like(src)
    for erode in (False, True):
        for _ in range(iterations):
            _grow6(src, dst, erode)
            src, dst = dst, src
    return src.view(bool)


def _bounding_slices(mask: np.ndarray, margin: int):
    """Slices of the bounding box of ``mask``'s True voxels grown by ``margin`` (clipped), or None if empty."""
    slices = []
    for axis in range(3):
        others = tuple(a for a in range(3) if a != axis)
        present = np.flatnonzero(mask.any(axis=others))
        if present.size == 0:
            return None
        slices.append(slice(max(int(present[0]) - margin, 0), min(int(present[-1]) + margin + 1, mask.shape[axis])))
    return tuple(slices)


STAIR_BLOCK = 32


@njit(cache=True, inline="always")
def _set_voxel(mask, block_count, i, j, k):
    """Set voxel (i, j, k) of ``mask`` (unset before) and count it in its block."""
    mask[i, j, k] = True
    block_count[i, j, k // STAIR_BLOCK] += 1


@njit(cache=True, inline="always")
def _clear_voxel(mask, block_count, i, j, k):
    """Clear voxel (i, j, k) of ``mask`` (set before) and uncount it from its block."""
    mask[i, j, k] = False
    block_count[i, j, k // STAIR_BLOCK] -= 1


@njit(cache=True, inline="always")
def _drop_nearer(mask, block_count, sdf, i, j, k, qi, qj, qk):
    """Cut the step between voxels p = (i, j, k) and q by dropping whichever of them is nearer the part."""
    if sdf[qi, qj, qk] < sdf[i, j, k]:
        _clear_voxel(mask, block_count, qi, qj, qk)
    else:
        _clear_voxel(mask, block_count, i, j, k)


@njit(cache=True)
def _stair_connect(mask, sdf, min_fill, max_passes, block_count):
    """The passes of ``stair_connect``, in place; returns the steps resolved.

    Every contact is examined from one of its two voxels: edge contacts as q = p + e_a + s·e_b (a < b,
    s = ±1), corner contacts as q = p + (1, ±1, ±1). Passes repeat while they change something, since a
    fill can leave a new step beside it. ``block_count`` (nx, ny, ceil(nz / STAIR_BLOCK)) uint8 holds the
    voxels set in each block of ``STAIR_BLOCK`` along z and is kept up to date, so that the blocks with
    none (most of a sparse mask's) are skipped; a block's count is read when the scan reaches it and its
    voxels are read as they are then, so the same voxels are visited in the same order as by a scan of
    them all.
    """
    nx, ny, nz = mask.shape
    n_blocks = block_count.shape[2]
    unit = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    total = 0
    for _ in range(max_passes):
        added = 0
        for i in range(nx):
            for j in range(ny):
                for block in range(n_blocks):
                    if block_count[i, j, block] == 0:
                        continue
                    for k in range(block * STAIR_BLOCK, min((block + 1) * STAIR_BLOCK, nz)):
                        if not mask[i, j, k]:
                            continue
                        for a in range(3):
                            for b in range(a + 1, 3):
                                for s in (1, -1):
                                    qi = i + unit[a, 0] + s * unit[b, 0]
                                    qj = j + unit[a, 1] + s * unit[b, 1]
                                    qk = k + unit[a, 2] + s * unit[b, 2]
                                    if qi < 0 or qj < 0 or qk < 0 or qi >= nx or qj >= ny or qk >= nz:
                                        continue
                                    if not mask[qi, qj, qk]:
                                        continue
                                    # u and v are the two voxels that would join p and q by faces; with
                                    # either set there is no step
                                    ui, uj, uk = i + unit[a, 0], j + unit[a, 1], k + unit[a, 2]
                                    vi, vj, vk = i + s * unit[b, 0], j + s * unit[b, 1], k + s * unit[b, 2]
                                    if mask[ui, uj, uk] or mask[vi, vj, vk]:
                                        continue
                                    if sdf[ui, uj, uk] >= sdf[vi, vj, vk]:
                                        fi, fj, fk = ui, uj, uk
                                    else:
                                        fi, fj, fk = vi, vj, vk
                                    # fill with the voxel farther from the part; if even that is too near,
                                    # cut the step by dropping whichever of p and q is nearer the part
                                    if sdf[fi, fj, fk] >= min_fill:
                                        _set_voxel(mask, block_count, fi, fj, fk)
                                    else:
                                        _drop_nearer(mask, block_count, sdf, i, j, k, qi, qj, qk)
                                    added += 1
                                    # p was dropped: its other contacts no longer matter
                                    if not mask[i, j, k]:
                                        break
                                if not mask[i, j, k]:
                                    break
                            if not mask[i, j, k]:
                                break
                        if not mask[i, j, k]:
                            continue
                        for sy in (1, -1):
                            for sz in (1, -1):
                                qi, qj, qk = i + 1, j + sy, k + sz
                                if qi >= nx or qj < 0 or qk < 0 or qj >= ny or qk >= nz:
                                    continue
                                if not mask[qi, qj, qk]:
                                    continue
                                # a corner-only contact: none of the six voxels of the cube between p and q
                                # is set (any one would connect them by an edge or a face)
                                if (mask[i + 1, j, k] or mask[i, j + sy, k] or mask[i, j, k + sz]
                                        or mask[i + 1, j + sy, k] or mask[i + 1, j, k + sz]
                                        or mask[i, j + sy, k + sz]):
                                    continue
                                # filled by a face-connected path of two voxels (x first, or y first), else cut
                                if sdf[i + 1, j, k] >= min_fill and sdf[i + 1, j + sy, k] >= min_fill:
                                    _set_voxel(mask, block_count, i + 1, j, k)
                                    _set_voxel(mask, block_count, i + 1, j + sy, k)
                                elif sdf[i, j + sy, k] >= min_fill and sdf[i, j + sy, k + sz] >= min_fill:
                                    _set_voxel(mask, block_count, i, j + sy, k)
                                    _set_voxel(mask, block_count, i, j + sy, k + sz)
                                else:
                                    _drop_nearer(mask, block_count, sdf, i, j, k, qi, qj, qk)
                                added += 1
                                if not mask[i, j, k]:
                                    break
                            if not mask[i, j, k]:
                                break
        total += added
        if added == 0:
            break
    return total


@njit(cache=True, parallel=True)
def stair_block_counts(mask):
    """Voxels set in each block of ``STAIR_BLOCK`` along z of ``mask`` (nx, ny, nz) bool: (nx, ny, nb) uint8."""
    nx, ny, nz = mask.shape
    counts = np.zeros((nx, ny, (nz + STAIR_BLOCK - 1) // STAIR_BLOCK), np.uint8)
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                if mask[i, j, k]:
                    counts[i, j, k // STAIR_BLOCK] += 1
    return counts


def stair_connect(mask: np.ndarray, sdf: np.ndarray, min_fill: float, max_passes: int = 8) -> int:
    """Fill the steps of edge- and corner-only connected medial voxels, in place.

    Parameters
    ----------
    mask : (nx, ny, nz) bool
        Medial voxels; modified in place.
    sdf : (nx, ny, nz) float, mm
        Signed distance of the part; decides which voxel fills a step.
    min_fill : float, mm
        Voxels nearer the part than this are never added.
    max_passes : int

    Returns
    -------
    int
        Steps resolved (voxels added or dropped).

    Examples
    --------
    >>> m = np.zeros((3, 3, 1), bool); m[0, 0, 0] = m[1, 1, 0] = True
    >>> stair_connect(m, np.ones((3, 3, 1)), 0.0)
    1
    """
    return int(_stair_connect(mask, np.asarray(sdf, dtype=np.float32), np.float32(min_fill), max_passes,
                              stair_block_counts(mask)))


def outer_medial_axis(sdf: np.ndarray, voxel_size: float, threshold: float = -0.5, min_distance: float = 2.0,
                      closing_iterations: int = 3, connect_stairs: bool = True) -> np.ndarray:
    """Voxels of the outer medial axis, clamped away from the part.

    Parameters
    ----------
    sdf : (nx, ny, nz) float32, mm
        Signed distance of the part, negative inside.
    voxel_size : float, mm
    threshold : float
        Laplacian threshold in voxel units (negative).
    min_distance : float, mm
        Clamp distance (already raised to 2 voxels by the caller if wanted).
    closing_iterations : int
        Dilations, then as many erosions.
    connect_stairs : bool
        Apply stair-connect.

    Returns
    -------
    (nx, ny, nz) bool
    """
    sdf = np.ascontiguousarray(sdf, dtype=np.float32)
    mask = np.empty(sdf.shape, bool)
    _ridge_outside(sdf, np.float32(voxel_size), np.float32(threshold), mask)
    # The closing grows the mask by at most ``closing_iterations`` voxels, so within this box it is the
    # closing of the whole grid: the dilation never reaches the box's border, where the erosion would
    # read the border value.
    box = _bounding_slices(mask, closing_iterations + 1) if closing_iterations > 0 else None
    if box is not None:
        mask[box] = close_cross(mask[box], closing_iterations)
    mask &= sdf >= min_distance
    # a fill lies between the two voxels it joins, inside the mask's bounding box, so this box (a voxel to
    # spare) holds all of stair-connect's work; a fill may reach one voxel below the clamp
    box = _bounding_slices(mask, 1)
    if connect_stairs and box is not None:
        stair_connect(mask[box], sdf[box], min_distance - voxel_size)
    return mask
