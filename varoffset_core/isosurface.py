"""Combining the offset field with the medial-axis cut, and marching cubes.

The cut (paper Section 5.3, last paragraph): every medial voxel inside the
offset is set outside, to ``+h/2``. Slit pieces that do not reach the outside,
and any other pocket of outside not connected to the grid border, are filled
back in, so the result is a single shell with no internal voids.

Marching cubes joins the two sides of a cell face (or of a cell) whose inside
corners touch only diagonally; across a slit that is a tunnel through the cut.
Stair-connect removes such steps inside the medial layer; where the slit meets
the rest of the outside (its mouth, its ends) they can still occur, so every
cell touching a slit is made *well-composed* (Latecki, "3D well-composed
pictures", 1997): a diagonal-only pair of inside corners gets one of them
turned into slit (the one farther from the part, never nearer than the clamp
minus a voxel, and only next to the cut as it came from the medial-axis
stage, so repairs never spread) or, where that is not allowed, the slit
corners of that cell are given back to the steel.

Finally the inside face-neighbours of slit voxels are raised to no less than
``-1.4 h``, so that along every grid edge marching cubes puts the slit wall
about ``h/4`` from the slit voxel: the two walls of a slit lie half a voxel
apart.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .grid import VoxelGrid
from .marching_cubes import marching_cubes

SLIT_VALUE_VOXELS = 0.5
SLIT_NEIGHBOUR_VOXELS = -1.4
WELL_COMPOSE_PASSES = 16
"""Most passes of the well-composedness repair; its visit stamps are int8, so at most 127."""
NODE_SNAP_VOXELS = 0.02
assert WELL_COMPOSE_PASSES <= np.iinfo(np.int8).max, "the repair's visit stamps are int8"


class CutField(NamedTuple):
    """The field handed to marching cubes.

    Attributes
    ----------
    field : (nx, ny, nz) float32, mm
        Negative inside the offset.
    slit : (nx, ny, nz) bool
        Voxels set outside by the cut (after the fill-back).
    filled_voxels : int
        Outside voxels not connected to the grid border that were filled back.
    inside_regions : int
        6-connected regions of the inside; with no cavities left, marching cubes
        makes at most this many shells.
    """

    field: np.ndarray
    slit: np.ndarray
    filled_voxels: int
    inside_regions: int


@njit(cache=True)
def _flood_clear(member, shape, starts):
    """Clear ``member`` ((n,) bool, flat C-order) over its 6-connected regions that hold ``starts``.

    A scanline fill: a popped seed still set grows to its whole run along z (contiguous in memory),
    which is cleared, and each run of set nodes beside it in the four neighbouring z-rows gets one
    seed. ``member`` is its own visited mark; the stack holds seeds (it doubles when full). Returns
    the nodes cleared.
    """
    ny, nz = shape[1], shape[2]
    nx = shape[0]
    capacity = max(1024, 2 * starts.shape[0])
    stack = np.empty(capacity, np.int64)
    size = 0
    for s in range(starts.shape[0]):
        stack[size] = starts[s]
        size += 1
    cleared = 0
    while size > 0:
        size -= 1
        f = stack[size]
        if not member[f]:
            continue
        row = f // nz
        base = row * nz
        lo = f - base
        hi = lo
        while lo > 0 and member[base + lo - 1]:
            lo -= 1
        while hi < nz - 1 and member[base + hi + 1]:
            hi += 1
        for q in range(lo, hi + 1):
            member[base + q] = False
        cleared += hi - lo + 1
        i = row // ny
        j = row - i * ny
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            a, b = i + di, j + dj
            if a < 0 or b < 0 or a >= nx or b >= ny:
                continue
            other = (a * ny + b) * nz
            q = lo
            while q <= hi:
                if not member[other + q]:
                    q += 1
                    continue
                if size == capacity:
                    grown = np.empty(2 * capacity, np.int64)
                    grown[:size] = stack[:size]
                    stack = grown
                    capacity *= 2
                stack[size] = other + q
                size += 1
                # one seed per run: the rest of it is found from the seed
                while q <= hi and member[other + q]:
                    q += 1
    return cleared


@njit(cache=True)
def _border_nodes(member, shape):
    """Flat indices of the nodes of ``member`` on the grid's border."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    found = np.empty(2 * (nx * ny + ny * nz + nx * nz), np.int64)
    n = 0
    for i in range(nx):
        for j in range(ny):
            # a whole row on the x or y border, else its two ends
            if i == 0 or j == 0 or i == nx - 1 or j == ny - 1:
                for k in range(nz):
                    f = (i * ny + j) * nz + k
                    if member[f]:
                        found[n] = f
                        n += 1
            else:
                for k in (0, nz - 1):
                    f = (i * ny + j) * nz + k
                    if member[f]:
                        found[n] = f
                        n += 1
    return found[:n]


@njit(cache=True)
def _count_floods(member, shape):
    """Number of 6-connected regions of ``member`` ((n,) bool, flat), clearing it."""
    count = 0
    one = np.empty(1, np.int64)
    for f in range(member.shape[0]):
        if member[f]:
            one[0] = f
            _flood_clear(member, shape, one)
            count += 1
    return count


def trapped_mask(outside: np.ndarray, overwrite: bool = False) -> np.ndarray | None:
    """Outside nodes not 6-connected to the grid border, or None when there are none.

    A flood from the border (a scanline fill) clears the nodes it reaches;
    what stays set is trapped. It needs no label grid (1 byte a node, the
    mask itself).

    Parameters
    ----------
    outside : (nx, ny, nz) bool
    overwrite : bool
        Flood ``outside`` itself (C-ordered bool) instead of a copy.

    Returns
    -------
    (nx, ny, nz) bool or None
        None in the common case of one outside region that touches the border.

    Examples
    --------
    >>> box = np.ones((5, 5, 5), bool); box[1:4, 1:4, 1:4] = False; box[2, 2, 2] = True
    >>> int(trapped_mask(box).sum()), trapped_mask(np.ones((3, 3, 3), bool))
    (1, None)
    """
    own = overwrite and outside.dtype == bool and outside.flags.c_contiguous
    member = outside if own else np.array(outside, dtype=bool, order="C")
    shape = np.asarray(member.shape, dtype=np.int64)
    flat = member.reshape(-1)
    _flood_clear(flat, shape, _border_nodes(flat, shape))
    return member if flat.any() else None


def count_regions(mask: np.ndarray, overwrite: bool = False) -> int:
    """Number of 6-connected regions of ``mask`` (with ``overwrite``, ``mask`` itself is cleared)."""
    own = overwrite and mask.dtype == bool and mask.flags.c_contiguous
    member = mask if own else np.array(mask, dtype=bool, order="C")
    return int(_count_floods(member.reshape(-1), np.asarray(member.shape, dtype=np.int64)))


@njit(cache=True)
def _raise_slit_neighbours(field, slit, floor):
    """Raise the inside face-neighbours of slit voxels to at least ``floor`` (mm, negative), in place.

    Between a slit voxel at +h/2 and a neighbour at -1.4 h, marching cubes' linear interpolation puts the
    wall 0.5 / 1.9 of a voxel (about h/4) from the slit voxel; a deeper neighbour would pull the wall
    onto the slit voxel and the two walls of a slit together.
    """
    nx, ny, nz = field.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not slit[i, j, k]:
                    continue
                for di, dj, dk in ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)):
                    a, b, c = i + di, j + dj, k + dk
                    if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz and not slit[a, b, c] and field[a, b, c] < 0:
                        if field[a, b, c] < floor:
                            field[a, b, c] = floor


# Corner q of a cell is at offset (q >> 2 & 1, q >> 1 & 1, q & 1): the corner opposite q across the cell is
# 7 - q, and q ^ 4 is q's neighbour along x. _FACES lists each face's four corners in cyclic order, so that
# corners 0 and 2 of a row, and 1 and 3, are the face's diagonals.
_CORNERS = np.array([[dx, dy, dz] for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)], dtype=np.int64)
_FACES = np.array([[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]],
                  dtype=np.int64)


@njit(cache=True, inline="always")
def _offset_at(field, keys, stored, i, j, k):
    """The offset before the cut at node (i, j, k): kept in ``stored`` for the nodes in ``keys``.

    Only nodes of ``keys`` (the cut and its face-neighbours) are ever changed by the cut, so elsewhere the
    field still holds the offset.
    """
    nx, ny, nz = field.shape
    flat = (i * ny + j) * nz + k
    p = np.searchsorted(keys, flat)
    if p < keys.shape[0] and keys[p] == flat:
        return stored[p]
    return field[i, j, k]


@njit(cache=True, inline="always")
def _in_keys(keys, flat):
    p = np.searchsorted(keys, flat)
    return p < keys.shape[0] and keys[p] == flat


@njit(cache=True)
def _well_compose(field, slit, keys, stored, sdf, min_fill, slit_value, near_cut_keys, slit_steps):
    """Repair the cells at the slits whose inside corners touch only diagonally; returns the repairs made.

    In place on ``field`` (mm) and ``slit``. ``keys`` and ``stored`` hold the offset before the cut at
    the nodes the cut may change (``_offset_at``); ``near_cut_keys`` are the sorted flat indices of the
    cut as it came from the medial-axis stage and of their face-neighbours. Each pass visits every cell
    with a slit corner; passes repeat, up to ``WELL_COMPOSE_PASSES``, while they change something, since a
    repair can make a neighbouring cell critical.
    """
    nx, ny, nz = field.shape
    # one byte a node: the stamps are the pass numbers, which int8 holds up to 127
    seen = np.zeros(field.shape, np.int8)
    cube_in = np.empty(8, np.bool_)
    ci = np.empty(8, np.int64)
    cj = np.empty(8, np.int64)
    ck = np.empty(8, np.int64)
    changes = 0
    for stamp in range(1, WELL_COMPOSE_PASSES + 1):
        todo = np.argwhere(slit)
        changed = 0
        for t in range(todo.shape[0]):
            for c in range(8):
                i = todo[t, 0] - _CORNERS[c, 0]
                j = todo[t, 1] - _CORNERS[c, 1]
                k = todo[t, 2] - _CORNERS[c, 2]
                if i < 0 or j < 0 or k < 0 or i + 1 >= nx or j + 1 >= ny or k + 1 >= nz:
                    continue
                # a cell has up to eight slit corners: examine it once per pass (stamps need no clearing)
                if seen[i, j, k] == stamp:
                    continue
                seen[i, j, k] = stamp
                n_in = 0
                any_slit = False
                for q in range(8):
                    ci[q] = i + _CORNERS[q, 0]
                    cj[q] = j + _CORNERS[q, 1]
                    ck[q] = k + _CORNERS[q, 2]
                    cube_in[q] = field[ci[q], cj[q], ck[q]] < 0
                    if cube_in[q]:
                        n_in += 1
                    if slit[ci[q], cj[q], ck[q]]:
                        any_slit = True
                if not any_slit or n_in == 0 or n_in == 8:
                    continue
                grow = -1
                critical = False
                # A face whose inside corners are one diagonal and outside corners the other: marching
                # cubes joins across it. Repaired where an outside corner of it is slit (both, only with
                # slit_steps), by turning the inside corner farther from the part into slit.
                for f in range(6):
                    a, b, c2, d = _FACES[f, 0], _FACES[f, 1], _FACES[f, 2], _FACES[f, 3]
                    if cube_in[a] == cube_in[c2] and cube_in[b] == cube_in[d] and cube_in[a] != cube_in[b]:
                        p, q = (a, c2) if cube_in[a] else (b, d)
                        o1, o2 = (b, d) if cube_in[a] else (a, c2)
                        s1 = slit[ci[o1], cj[o1], ck[o1]]
                        s2 = slit[ci[o2], cj[o2], ck[o2]]
                        if not (s1 or s2) or (s1 and s2 and not slit_steps):
                            continue
                        critical = True
                        grow = p if sdf[ci[p], cj[p], ck[p]] >= sdf[ci[q], cj[q], ck[q]] else q
                        break
                # Otherwise two corners opposite across the cell, alone on their side (two inside, or two
                # outside among six inside), touch only at the cell's centre.
                if not critical and (n_in == 2 or n_in == 6):
                    n_slit = 0
                    for q in range(8):
                        if not cube_in[q] and slit[ci[q], cj[q], ck[q]]:
                            n_slit += 1
                    if n_slit > 0 and (slit_steps or n_slit < 8 - n_in):
                        for q in range(4):
                            if cube_in[q] == cube_in[7 - q] and cube_in[q] == (n_in == 2):
                                critical = True
                                if n_in == 2:
                                    far = sdf[ci[q], cj[q], ck[q]] >= sdf[ci[7 - q], cj[7 - q], ck[7 - q]]
                                    grow = q if far else 7 - q
                                else:
                                    # an inside corner next to the outside corner q becomes slit
                                    grow = q ^ 4
                                break
                if not critical:
                    continue
                # The corner may become slit only in or next to the cut as the medial-axis stage made it
                # (so repairs never spread) and no nearer the part than min_fill; else the cell's slit
                # corners go back to the steel, at least half a voxel inside.
                g = grow
                gi, gj, gk = ci[g], cj[g], ck[g]
                near_cut = _in_keys(near_cut_keys, (gi * ny + gj) * nz + gk)
                if (near_cut and sdf[gi, gj, gk] >= min_fill
                        and _offset_at(field, keys, stored, gi, gj, gk) < slit_value):
                    field[ci[g], cj[g], ck[g]] = slit_value
                    slit[ci[g], cj[g], ck[g]] = True
                else:
                    for q in range(8):
                        if slit[ci[q], cj[q], ck[q]]:
                            slit[ci[q], cj[q], ck[q]] = False
                            field[ci[q], cj[q], ck[q]] = min(_offset_at(field, keys, stored, ci[q], cj[q], ck[q]),
                                                             -slit_value)
                changed += 1
        changes += changed
        if changed == 0:
            break
    return changes


def face_neighbourhood(flat: np.ndarray, shape) -> np.ndarray:
    """Sorted flat indices of the nodes ``flat`` and of their face-neighbours inside the grid.

    Parameters
    ----------
    flat : (k,) int64
        C-order flat indices.
    shape : (3,) int

    Returns
    -------
    (k',) int64, sorted, unique

    Examples
    --------
    >>> face_neighbourhood(np.array([0]), (3, 3, 3)).tolist()
    [0, 1, 3, 9]
    """
    flat = np.asarray(flat, dtype=np.int64)
    shape = tuple(int(s) for s in shape)
    ijk = np.unravel_index(flat, shape)
    strides = (shape[1] * shape[2], shape[2], 1)
    found = [flat]
    for axis in range(3):
        found.append(flat[ijk[axis] > 0] - strides[axis])
        found.append(flat[ijk[axis] < shape[axis] - 1] + strides[axis])
    # sorted ``flat`` (np.flatnonzero's) makes these seven sorted runs, which the stable sort (timsort)
    # merges instead of sorting; np.unique's hashing was the slower by far on millions of nodes
    every = np.sort(np.concatenate(found), kind="stable")
    first = np.ones(every.size, bool)
    np.not_equal(every[1:], every[:-1], out=first[1:])
    return every[first]


def _fill_trapped(field, slit, trapped, keys, stored, slit_value) -> int:
    """Fill trapped outside nodes back with the offset (at most ``-slit_value``), in place; their count."""
    where = np.flatnonzero(trapped.reshape(-1))
    flat_field = field.reshape(-1)
    original = flat_field[where]
    # a trapped node the cut changed takes its offset back from the store
    p = np.minimum(np.searchsorted(keys, where), max(keys.size - 1, 0))
    hit = keys[p] == where if keys.size else np.zeros(where.size, bool)
    original[hit] = stored[p[hit]]
    flat_field[where] = np.minimum(original, -slit_value)
    slit.reshape(-1)[where] = False
    return int(where.size)


@njit(cache=True, parallel=True)
def _keep_below(mask, field, value):
    """``mask &= field < value`` on all threads, in place (flat arrays, without numpy's temporary mask)."""
    for f in prange(mask.shape[0]):
        if mask[f] and not field[f] < value:
            mask[f] = False


@njit(cache=True, parallel=True)
def _sign_mask(field, below):
    """``field < 0`` (``below``) or ``field > 0`` of a flat float32 ``field``, on all threads: (n,) bool."""
    out = np.empty(field.shape[0], np.bool_)
    for f in prange(field.shape[0]):
        out[f] = field[f] < 0 if below else field[f] > 0
    return out


def _signs(field, inside: bool):
    """``field < 0`` (``inside``) or ``field > 0`` of an (nx, ny, nz) C-ordered float32 field: (nx, ny, nz) bool."""
    return _sign_mask(field.reshape(-1), inside).reshape(field.shape)


def cut_offset_field(offset: np.ndarray, medial: np.ndarray | None, voxel_size: float,
                     part_sdf: np.ndarray | None = None, min_fill: float = 0.0,
                     slit_steps: bool = True, overwrite: bool = False) -> CutField:
    """Apply the medial-axis slits, make the cells at the slits well-composed, and fill internal voids.

    Parameters
    ----------
    offset : (nx, ny, nz) float32, mm
        Signed offset field (union of spheres and part), negative inside.
    medial : (nx, ny, nz) bool or None
        Medial voxels; None for no cut.
    voxel_size : float, mm
    part_sdf : (nx, ny, nz) float32, mm, optional
        Signed distance of the part: decides which voxel a repair turns into
        slit (the farther one); required with ``medial``.
    min_fill : float, mm
        No voxel nearer the part than this is turned into slit.
    slit_steps : bool
        Also repair cells whose outside corners are all slit (steps inside
        the medial layer, which stair-connect otherwise leaves none of);
        False together with stair-connect off leaves them, for experiments.
    overwrite : bool
        Cut ``offset`` itself (C-ordered float32) and make ``medial`` (C-ordered bool) the slit, instead
        of copies: the returned ``field`` and ``slit`` are then those arrays.

    Returns
    -------
    CutField
    """
    h = np.float32(voxel_size)
    slit_value = h * np.float32(SLIT_VALUE_VOXELS)
    usable = overwrite and isinstance(offset, np.ndarray) and offset.dtype == np.float32 \
        and offset.flags.c_contiguous
    field = offset if usable else np.array(offset, dtype=np.float32, order="C")
    del offset
    if medial is None:
        slit = np.zeros(field.shape, bool)
    else:
        own = overwrite and isinstance(medial, np.ndarray) and medial.dtype == bool and medial.flags.c_contiguous
        slit = medial if own else np.array(medial, dtype=bool, order="C")
        # only medial voxels inside the offset, or less than half a voxel outside it, are cut
        _keep_below(slit.reshape(-1), field.reshape(-1), slit_value)
    # The cut changes the field only at the slit and its face-neighbours (a repair turns a corner next to
    # the cut into slit, or gives slit corners back): their offset is kept here, not a copy of the grid.
    keys = face_neighbourhood(np.flatnonzero(slit.reshape(-1)), field.shape)
    stored = field.reshape(-1)[keys]
    field[slit] = slit_value
    filled = 0
    trapped = trapped_mask(_signs(field, inside=False), overwrite=True)
    if trapped is not None:
        filled = _fill_trapped(field, slit, trapped, keys, stored, slit_value)
    del trapped
    if slit.any():
        near_cut = face_neighbourhood(np.flatnonzero(slit.reshape(-1)), field.shape)
        _well_compose(field, slit, keys, stored, np.asarray(part_sdf, dtype=np.float32), np.float32(min_fill),
                      slit_value, near_cut, bool(slit_steps))
        # a repair can close a slit piece off from the outside: fill those back too
        trapped = trapped_mask(_signs(field, inside=False), overwrite=True)
        if trapped is not None:
            filled += _fill_trapped(field, slit, trapped, keys, stored, slit_value)
        del trapped
        _raise_slit_neighbours(field, slit, h * np.float32(SLIT_NEIGHBOUR_VOXELS))
    return CutField(field, slit, filled, count_regions(_signs(field, inside=True), overwrite=True))


@njit(cache=True, parallel=True)
def _snap_near_zero(field, snap, out):
    """Copy ``field`` (flat) into ``out`` with values within ``snap`` of zero set to ``snap``; count inside nodes."""
    inside = 0
    for f in prange(field.shape[0]):
        v = field[f]
        if abs(v) < snap:
            v = snap
        out[f] = v
        if v < 0:
            inside += 1
    return inside


def marching_cubes_mesh(field: np.ndarray, grid: VoxelGrid, overwrite: bool = False):
    """Zero level set of a field as an outward-oriented mesh in world millimetres.

    Parameters
    ----------
    field : (nx, ny, nz) float32, mm
        Negative inside; positive on the grid border. Values within 0.02
        voxel of zero are read as that much outside, so no vertex falls on
        (or numerically next to) a node, where marching cubes would make
        degenerate, non-manifold triangles and slivers.
    grid : VoxelGrid
    overwrite : bool
        Snap ``field`` itself (when C-ordered float32) instead of a copy.

    Returns
    -------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
        Counter-clockwise seen from outside.

    Raises
    ------
    RuntimeError
        When the field has no zero crossing.
    """
    h = grid.voxel_size
    snap = np.float32(NODE_SNAP_VOXELS * h)
    field = np.asarray(field, dtype=np.float32)
    snapped = field if overwrite and field.flags.c_contiguous else np.empty(field.shape, np.float32)
    inside = _snap_near_zero(field.reshape(-1), snap, snapped.reshape(-1))
    if inside == 0 or inside == field.size:
        raise RuntimeError("No surface found: the offset field does not change sign on the grid")
    vertices, faces = marching_cubes(snapped, grid.origin_array, h)
    del snapped
    return vertices, faces
