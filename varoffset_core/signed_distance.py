"""Signed distance of the part on the voxel grid (negative inside, mm).

Three steps:

1. **Narrow band**: the exact distance to the triangles at every node closer
   than ``band`` voxels, with its closest point, by a compiled scan of each
   triangle's slab of nodes, row by row within its grown footprint (``_band_scan``).
2. **Sign**: in the band, the side of the closest feature's angle-weighted
   pseudonormal (Bærentzen & Aanæs, IEEE TVCG 11(3), 2005), exact on closed,
   consistently oriented surfaces. Where that does not hold — the closest
   feature is a boundary or non-manifold edge, or the node may lie inside
   another, overlapping body — the generalized winding number decides, with
   ``|w| >= 0.5`` as inside. Nodes outside the band take the sign of their
   connected region of the grid (6-connected, the band removed), voted by the
   band nodes around it; a region whose votes disagree (it leaks through a hole
   wider than the band) is split by winding numbers at its rim.
3. **Propagation**: outside the band, the distance to the closest point of the
   nearest band node, found by an exact Euclidean distance transform of the
   band, then refined by three sweeps in which each node takes the closest of its
   26 neighbours' triangles (Danielsson-style vector propagation; after the first
   sweep a node tries only the triangles its neighbours took in the last one, which
   gives the same result), so
   the distance is accurate to a small fraction of a voxel far from the part
   too — the Laplacian of the medial axis stage needs that.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import get_num_threads, njit, parallel_chunksize, prange

from .bvh import closest_point_feature
from .grid import VoxelGrid
from .lower_envelope import nearest_seed, nearest_seed_label, parallel_fill
from .mesh_edges import pseudonormals
from .mesh_input import PartMesh
from .progress import report
from .regions import label_regions
from .winding_number import build_winding_tree, winding_numbers

BAND_VOXELS = 1.5
REFINE_SWEEPS = 3


class SignedDistance(NamedTuple):
    """Signed distance of the part and what the later stages reuse.

    Attributes
    ----------
    sdf : (nx, ny, nz) float32, mm
        Negative inside the part.
    band_index : (k,) int64
        Flat indices of the nodes within the exact band.
    band_closest : (k, 3) float64, mm
        Their closest points on the part.
    """

    sdf: np.ndarray
    band_index: np.ndarray
    band_closest: np.ndarray


def _chunk_triangles(tri_min_x, tri_max_x, grid: VoxelGrid, band: float, n_chunks: int):
    """The triangles whose x-range grown by ``band`` reaches each of ``n_chunks`` x-slabs of the grid.

    A triangle that reaches several slabs is listed in each. ``_band_scan`` runs the slabs in parallel and
    clips every triangle's scan to its slab, so no two threads write the same node.

    Returns
    -------
    tri_list : (k,) int64
        Triangle indices, slab by slab.
    starts : (n_chunks + 1,) int64
        Slab c's triangles are ``tri_list[starts[c]:starts[c + 1]]``.
    edges : (n_chunks + 1,) int64
        Slab c holds the node columns ``edges[c]`` to ``edges[c + 1] - 1`` along x.
    """
    nx = grid.shape[0]
    edges = np.linspace(0, nx, n_chunks + 1).round().astype(np.int64)
    lo = np.floor((tri_min_x - band - grid.origin[0]) / grid.voxel_size).astype(np.int64)
    hi = np.floor((tri_max_x + band - grid.origin[0]) / grid.voxel_size).astype(np.int64)
    first = np.clip(np.searchsorted(edges, lo, side="right") - 1, 0, n_chunks - 1)
    last = np.clip(np.searchsorted(edges, hi, side="right") - 1, 0, n_chunks - 1)
    counts = last - first + 1
    tri_ids = np.repeat(np.arange(tri_min_x.size), counts)
    chunk_ids = np.repeat(first, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    order = np.argsort(chunk_ids, kind="stable")
    starts = np.searchsorted(chunk_ids[order], np.arange(n_chunks + 1))
    return tri_ids[order], starts.astype(np.int64), edges


@njit(cache=True, inline="always")
def _footprint_span(tri, u, v, pu, band, twice_area, v_lo, v_hi):
    """Part of [v_lo, v_hi] (mm) on the line u = pu inside the triangle's (u, v) projection grown by ``band``.

    Each side's line is moved outward by ``band`` (plus a rounding margin), a
    triangle that holds the projection's ``band``-neighbourhood; a node within
    ``band`` of the triangle projects into it, since projection shortens
    distances. Returns an empty span (lo > hi) where the line misses it.
    """
    if twice_area == 0.0:
        return v_lo, v_hi
    orient = 1.0 if twice_area > 0.0 else -1.0
    for i in range(3):
        j = (i + 1) % 3
        eu = tri[j, u] - tri[i, u]
        ev = tri[j, v] - tri[i, v]
        length = np.sqrt(eu * eu + ev * ev)
        if length == 0.0:
            continue
        # (nu, nv): the side's outward unit normal in the projection, whatever the triangle's orientation
        nu = -ev * orient / length
        nv = eu * orient / length
        # the half-plane nu * (pu - u_i) + nv * (pv - v_i) <= band, solved for pv on this line
        reach = -(band * (1.0 + 1e-9) + 1e-12) - nu * (pu - tri[i, u])
        if nv > 0.0:
            v_lo = max(v_lo, tri[i, v] + reach / nv)
        elif nv < 0.0:
            v_hi = min(v_hi, tri[i, v] + reach / nv)
        elif reach > 0.0:
            # a side parallel to the line, with the line beyond it: nothing of the line is inside
            return v_hi + 1.0, v_lo - 1.0
    return v_lo, v_hi


@njit(cache=True, parallel=True)
def _band_scan(tris, normals, tri_list, chunk_start, chunk_edges, origin, h, shape, band, dist2, tri_of):
    """Squared distance to the closest triangle at every node within ``band`` (mm) of one, in place.

    ``dist2`` ((n,) float32, mm², at band² on entry) and ``tri_of`` ((n,) int32, -1 on entry) take the
    smaller distance and its triangle wherever a triangle comes closer than what they hold. Each triangle
    scans only the nodes of its bounding box grown by ``band`` that lie within ``band`` of its plane
    (a slab) and, row by row, inside its grown footprint (``_footprint_span``).
    """
    n_chunks = chunk_start.shape[0] - 1
    ny = shape[1]
    nz = shape[2]
    for c in prange(n_chunks):
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        idx = np.empty(3, np.int64)
        for k in range(chunk_start[c], chunk_start[c + 1]):
            t = tri_list[k]
            tri = tris[t]
            nrm = normals[t]
            for a in range(3):
                mn = min(tri[0, a], tri[1, a], tri[2, a])
                mx = max(tri[0, a], tri[1, a], tri[2, a])
                lo[a] = max(int(np.ceil((mn - band - origin[a]) / h)), 0)
                hi[a] = min(int(np.floor((mx + band - origin[a]) / h)), shape[a] - 1)
            # only this chunk's x-slab: the threads write disjoint nodes of dist2 and tri_of
            lo[0] = max(lo[0], chunk_edges[c])
            hi[0] = min(hi[0], chunk_edges[c + 1] - 1)
            if lo[0] > hi[0] or lo[1] > hi[1] or lo[2] > hi[2]:
                continue
            # w: the axis closest to the normal. Rows run along w, and on each (u, v) row the nodes within
            # band of the plane form one interval of w, 2 * band / |nw| long, at most 2 * band * sqrt(3).
            w = 0
            for a in range(1, 3):
                if abs(nrm[a]) > abs(nrm[w]):
                    w = a
            u = (w + 1) % 3
            v = (w + 2) % 3
            nw = nrm[w]
            twice_area = ((tri[1, u] - tri[0, u]) * (tri[2, v] - tri[0, v])
                          - (tri[2, u] - tri[0, u]) * (tri[1, v] - tri[0, v]))
            for iu in range(lo[u], hi[u] + 1):
                pu = origin[u] + h * iu
                # the span starts a voxel beyond the box on each side, so that only the footprint cuts it
                # (the box clips it again below)
                v_lo, v_hi = _footprint_span(tri, u, v, pu, band, twice_area,
                                             origin[v] + h * (lo[v] - 1), origin[v] + h * (hi[v] + 1))
                iv_lo = max(lo[v], int(np.ceil((v_lo - origin[v]) / h)))
                iv_hi = min(hi[v], int(np.floor((v_hi - origin[v]) / h)))
                for iv in range(iv_lo, iv_hi + 1):
                    pv = origin[v] + h * iv
                    # the plane's signed distance is s + nw * (pw - w_0); it lies in [-band, band] for
                    # pw between w0 and w1
                    s = nrm[u] * (pu - tri[0, u]) + nrm[v] * (pv - tri[0, v])
                    w0 = tri[0, w] + (-s - band) / nw
                    w1 = tri[0, w] + (-s + band) / nw
                    if w0 > w1:
                        w0, w1 = w1, w0
                    iw0 = max(lo[w], int(np.ceil((w0 - origin[w]) / h)))
                    iw1 = min(hi[w], int(np.floor((w1 - origin[w]) / h)))
                    for iw in range(iw0, iw1 + 1):
                        idx[u] = iu
                        idx[v] = iv
                        idx[w] = iw
                        flat = (idx[0] * ny + idx[1]) * nz + idx[2]
                        px = origin[0] + h * idx[0]
                        py = origin[1] + h * idx[1]
                        pz = origin[2] + h * idx[2]
                        plane = nrm[0] * (px - tri[0, 0]) + nrm[1] * (py - tri[0, 1]) + nrm[2] * (pz - tri[0, 2])
                        # the distance to the plane bounds that to the triangle from below: skip the
                        # closest-point test when it cannot beat what the node holds
                        if plane * plane >= dist2[flat]:
                            continue
                        cx, cy, cz, _ = closest_point_feature(px, py, pz, tris, t)
                        d = (cx - px) ** 2 + (cy - py) ** 2 + (cz - pz) ** 2
                        if d < dist2[flat]:
                            dist2[flat] = d
                            tri_of[flat] = t


@njit(cache=True, parallel=True)
def _band_features(flat, tri_of_band, tris, origin, h, shape):
    """Closest point (k, 3) mm and feature code (k,) int8 of every band node on its own triangle.

    Computed once per node after the scan, rather than kept for every triangle tried there.
    """
    n = flat.shape[0]
    closest = np.empty((n, 3))
    feature = np.empty(n, np.int8)
    ny = shape[1]
    nz = shape[2]
    for q in prange(n):
        f = flat[q]
        i = f // (ny * nz)
        j = (f // nz) % ny
        k = f % nz
        cx, cy, cz, code = closest_point_feature(origin[0] + h * i, origin[1] + h * j, origin[2] + h * k,
                                                 tris, tri_of_band[q])
        closest[q, 0] = cx
        closest[q, 1] = cy
        closest[q, 2] = cz
        feature[q] = code
    return closest, feature


def _band_signs(part, grid, flat, tri_of_band, closest, feature, tree_cache):
    """+1 outside, -1 inside for the band nodes."""
    pn = pseudonormals(part.vertices, part.faces, part.face_normals)
    edge_irregular = pn.edge_irregular
    normal, irregular = pn.at(part.faces, tri_of_band, feature)

    positions = grid.node_positions(flat)
    offset = positions - closest
    side = np.einsum("ij,ij->i", offset, normal)
    # a node on the surface (side 0) counts as outside
    sign = np.where(side < 0.0, -1, 1).astype(np.int8)

    body = part.body_of_face[tri_of_band]
    # The closest feature only tells the side of its own body: a node outside it but within another
    # body's bounds may be inside that other body (overlapping bodies), and goes to winding numbers.
    if part.n_bodies > 1:
        for b, (bmin, bmax) in enumerate(part.body_bounds):
            irregular |= (sign > 0) & (body != b) & np.all((positions >= bmin) & (positions <= bmax), axis=1)
    open_bodies = np.unique(part.body_of_face[edge_irregular.any(axis=1)])
    if open_bodies.size:
        _check_open_bodies(open_bodies, body, sign, irregular, positions, offset, grid, tree_cache)
    if irregular.any():
        w = winding_numbers(tree_cache(), positions[irregular])
        sign[irregular] = np.where(np.abs(w) >= 0.5, -1, 1)
    return sign


def _check_open_bodies(open_bodies, body, sign, irregular, positions, offset, grid, tree_cache,
                       n_checks=400, agreement=0.98):
    """Mark every band node of an open body for winding numbers unless its pseudonormals prove reliable.

    A body with boundary edges (cracks, holes) may still enclose a volume; its
    pseudonormal signs are then right away from the boundary. Winding numbers at
    up to ``n_checks`` of its band nodes that lie at least a quarter voxel off
    the surface test that; below ``agreement`` the whole body's band is left to
    winding numbers (open sheets, triangle soups).
    """
    rng = np.random.default_rng(0)
    off_surface = np.einsum("ij,ij->i", offset, offset) > (0.25 * grid.voxel_size) ** 2
    for b in open_bodies:
        members = np.flatnonzero((body == b) & ~irregular & off_surface)
        if members.size == 0:
            irregular |= body == b
            continue
        probe = rng.choice(members, size=min(n_checks, members.size), replace=False)
        w = winding_numbers(tree_cache(), positions[probe])
        agree = np.mean(np.where(np.abs(w) >= 0.5, -1, 1) == sign[probe])
        if agree < agreement:
            irregular |= body == b


@njit(cache=True)
def _region_votes(flat, sign_band, band_mask, regions, shape, n_regions):
    """Inside and outside votes of band nodes for each 6-connected region around them.

    Every (band node, non-band face-neighbour) pair is one vote, inside when
    the band node's sign is negative, for the neighbour's region.
    """
    inside = np.zeros(n_regions + 1, np.int64)
    outside = np.zeros(n_regions + 1, np.int64)
    nx, ny, nz = shape[0], shape[1], shape[2]
    for q in range(flat.shape[0]):
        f = flat[q]
        i = f // (ny * nz)
        j = (f // nz) % ny
        k = f % nz
        for di, dj, dk in ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)):
            a, b, c = i + di, j + dj, k + dk
            if a < 0 or b < 0 or c < 0 or a >= nx or b >= ny or c >= nz:
                continue
            g = (a * ny + b) * nz + c
            if band_mask[g]:
                continue
            if sign_band[q] < 0:
                inside[regions[g]] += 1
            elif sign_band[q] > 0:
                outside[regions[g]] += 1
    return inside, outside


def _rim_nodes(band_mask, region_mask):
    """Nodes of ``region_mask`` with a 6-neighbour in the band."""
    rim = np.zeros_like(region_mask)
    for axis in range(3):
        n = band_mask.shape[axis]
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        for sa, sb in ((slice(0, n - 1), slice(1, n)), (slice(1, n), slice(0, n - 1))):
            a[axis] = sa
            b[axis] = sb
            rim[tuple(b)] |= band_mask[tuple(a)] & region_mask[tuple(b)]
    return rim


def part_signed_distance(part: PartMesh, grid: VoxelGrid, band_voxels: float = BAND_VOXELS,
                         refine_limit: float = np.inf, progress=None) -> SignedDistance:
    """Signed distance of the part at every grid node.

    Parameters
    ----------
    part : PartMesh
        The oriented input mesh.
    grid : VoxelGrid
    band_voxels : float
        Width of the exact band, in voxels.
    refine_limit : float, mm
        Distances up to this are refined to a small fraction of a voxel;
        beyond it they may be off by up to a voxel (the pipeline passes the
        largest offset radius plus a few voxels).
    progress : callable, optional
        ``progress(stage, fraction)``.

    Returns
    -------
    SignedDistance
        ``sdf`` is (nx, ny, nz) float32 in mm, negative inside.

    Examples
    --------
    >>> import trimesh
    >>> from varoffset_core.mesh_input import prepare_part
    >>> part = prepare_part(trimesh.creation.box((10, 10, 10)))
    >>> grid = VoxelGrid(origin=(-8, -8, -8), voxel_size=1.0, shape=(17, 17, 17))
    >>> float(part_signed_distance(part, grid).sdf[8, 8, 8])
    -5.0
    """
    h = grid.voxel_size
    band = band_voxels * h
    shape = np.asarray(grid.shape, dtype=np.int64)
    tris = part.triangles
    # before any grid is allocated: the refine sweeps keep flags in the triangle ids' top bits
    if len(tris) > TRIANGLE_BITS:
        raise ValueError(f"the part has {len(tris)} triangles, more than the {TRIANGLE_BITS} the refine sweeps can "
                         "label")
    stage = "signed_distance"
    report(progress, stage, 0.0)
    n_chunks = 8
    tri_list, chunk_start, edges = _chunk_triangles(tris[:, :, 0].min(axis=1), tris[:, :, 0].max(axis=1),
                                                    grid, band, n_chunks)
    # starting at band², the scan keeps only the nodes closer than the band: tri_of >= 0 marks the band
    dist2 = np.empty(grid.num_voxels, dtype=np.float32)
    tri_of = np.empty(grid.num_voxels, dtype=np.int32)
    parallel_fill(dist2, np.float32(band * band))
    parallel_fill(tri_of, np.int32(-1))
    _band_scan(tris, part.face_normals, tri_list, chunk_start, edges, grid.origin_array, h, shape,
               band, dist2, tri_of)
    report(progress, stage, 0.35)
    band_mask = tri_of >= 0
    flat = np.flatnonzero(band_mask)
    if flat.size == 0:
        raise RuntimeError("no grid node lies within the band around the part; the grid does not cover it")
    band_distance = np.sqrt(dist2[flat])
    del dist2
    tri_of_band = tri_of[flat].astype(np.int64)
    closest, feature = _band_features(flat, tri_of_band, tris, grid.origin_array, h, shape)

    tree = []

    def tree_cache():
        if not tree:
            tree.append(build_winding_tree(tris))
        return tree[0]

    sign_band = _band_signs(part, grid, flat, tri_of_band, closest, feature, tree_cache)
    report(progress, stage, 0.5)

    band_mask = band_mask.reshape(grid.shape)
    # Every node takes the triangle of its nearest band node (an exact distance transform of the band),
    # a good guess at its closest triangle that the sweeps below correct where two triangles compete.
    tri_grid, work = nearest_seed_label(tri_of.reshape(grid.shape), overwrite=True, return_work=True)
    tri_grid = tri_grid.ravel()
    del tri_of
    sdf = work.ravel()
    _distance_to_labels(tri_grid, tris, grid.origin_array, h, shape, sdf)
    del work
    active_rows = np.ones(grid.shape[:2], bool)
    changed_rows = np.empty_like(active_rows)
    for sweep in range(REFINE_SWEEPS):
        # the first sweep tries every neighbour's triangle, the later ones only those the sweep before changed
        # (and all at nodes with a near tie): the same result, bit for bit
        refine_sweep(tri_grid, sdf, tris, grid.origin_array, h, shape, float(refine_limit), active_rows,
                     changed_rows, every_neighbour=sweep == 0)
        # a change reaches only the rows next to it in one sweep
        active_rows = grow_rows(changed_rows)
        if not active_rows.any():
            break
    report(progress, stage, 0.8)

    del tri_grid
    # region 0 is the band itself, which keeps the signs found above
    regions, n_regions = label_regions(~band_mask)
    inside, outside = _region_votes(flat, sign_band, band_mask.reshape(-1), regions.reshape(-1), shape, n_regions)
    region_sign = np.where(inside > outside, -1, 1).astype(np.int8)
    region_sign[0] = 0
    mixed = np.flatnonzero((np.minimum(inside, outside) > 0))
    mixed = mixed[mixed > 0]
    override_nodes, override_sign = np.empty(0, np.int64), np.empty(0, np.int8)
    if mixed.size:
        region_sign, override_nodes, override_sign = _resolve_mixed_regions(
            grid, band_mask, regions, region_sign, mixed, tree_cache)
    sdf[flat] = band_distance
    _apply_region_sign(sdf, regions.reshape(-1), region_sign)
    del regions
    sdf[override_nodes] = np.abs(sdf[override_nodes]) * override_sign
    sdf[flat] *= sign_band
    report(progress, stage, 1.0)
    return SignedDistance(sdf.reshape(grid.shape), flat, closest)


def grow_rows(rows: np.ndarray) -> np.ndarray:
    """Dilation of an (nx, ny) bool mask by the 3 x 3 square (as ``ndimage.binary_dilation``), in two passes.

    Examples
    --------
    >>> rows = np.zeros((4, 4), bool); rows[0, 0] = True
    >>> grow_rows(rows).astype(int).tolist()
    [[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
    """
    # the square is the product of two segments, so one pass along each axis
    along = rows.copy()
    along[1:] |= rows[:-1]
    along[:-1] |= rows[1:]
    grown = along.copy()
    grown[:, 1:] |= along[:, :-1]
    grown[:, :-1] |= along[:, 1:]
    return grown


def _resolve_mixed_regions(grid, band_mask, regions, region_sign, mixed, tree_cache):
    """Signs of regions whose band votes disagree, from winding numbers at their rims.

    Returns the updated region signs and, for regions whose rim is itself split
    (they leak through a hole), per-node signs taken from the nearest rim node.
    """
    region_mask = np.isin(regions, mixed)
    rim = _rim_nodes(band_mask, region_mask)
    rim_flat = np.flatnonzero(rim)
    w = winding_numbers(tree_cache(), grid.node_positions(rim_flat))
    rim_inside = np.abs(w) >= 0.5
    rim_region = regions.ravel()[rim_flat]
    n_in = np.bincount(rim_region[rim_inside], minlength=region_sign.size)
    n_out = np.bincount(rim_region[~rim_inside], minlength=region_sign.size)
    region_sign = region_sign.copy()
    region_sign[mixed] = np.where(n_in[mixed] > n_out[mixed], -1, 1)
    leaky = mixed[np.minimum(n_in[mixed], n_out[mixed]) > 0]
    if leaky.size:
        seeds = np.zeros(grid.num_voxels, bool)
        seeds[rim_flat] = np.isin(rim_region, leaky)
        seed_sign = np.zeros(grid.num_voxels, np.int8)
        seed_sign[rim_flat] = np.where(rim_inside, -1, 1)
        nearest = nearest_seed(seeds.reshape(grid.shape)).ravel()
        leaky_nodes = np.flatnonzero(np.isin(regions.ravel(), leaky))
        return region_sign, leaky_nodes, seed_sign[nearest[leaky_nodes]]
    return region_sign, np.empty(0, np.int64), np.empty(0, np.int8)


@njit(cache=True, parallel=True)
def _apply_region_sign(sdf, regions, region_sign):
    """Give every node its region's sign (band nodes, region 0, keep theirs for now)."""
    for f in prange(sdf.shape[0]):
        r = regions[f]
        if r > 0:
            sdf[f] *= region_sign[r]


@njit(cache=True, inline="always")
def _triangle_distance_sq(px, py, pz, tris, t):
    cx, cy, cz, _ = closest_point_feature(px, py, pz, tris, t)
    return (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2


@njit(cache=True, parallel=True)
def _distance_to_labels(tri_grid, tris, origin, h, shape, out):
    """Distance from every node to the triangle it is labelled with, into ``out`` ((n,) float32, mm)."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    # loops over i, j, k rather than one over the flat index: three integer divisions a node cost about
    # as much as the distance itself
    for i in prange(nx):
        px = origin[0] + h * i
        for j in range(ny):
            py = origin[1] + h * j
            row = (i * ny + j) * nz
            for k in range(nz):
                out[row + k] = np.sqrt(_triangle_distance_sq(px, py, origin[2] + h * k, tris, tri_grid[row + k]))


@njit(cache=True, inline="always")
def _plane_row(which, below, here, above, start, nz):
    """Row ``start:start + nz`` of plane ``which`` (-1 below, 0 here, 1 above)."""
    if which < 0:
        return below[start:start + nz]
    if which > 0:
        return above[start:start + nz]
    return here[start:start + nz]


NEAR_TIE_MARGIN = 1e-6
"""Relative margin on a squared distance within which a candidate counts as a near tie: the float32 rounding of
the stored distance (at most 2.4e-7 of its square) could let it win a later sweep."""
CHANGED_FLAG = np.int32(-(2 ** 31))
"""Set on a node's triangle id (the sign bit of int32) when the node took another triangle in the last sweep."""
NEAR_TIE_BIT = 30
NEAR_TIE_FLAG = np.int32(1 << NEAR_TIE_BIT)
"""Set on a node's triangle id when a triangle it tried came within ``NEAR_TIE_MARGIN`` of its own."""
TRIANGLE_BITS = np.int32(NEAR_TIE_FLAG - 1)
"""Mask of a triangle id without the flags (so a part has fewer than 2**30 triangles)."""


@njit(cache=True)
def _refine_plane(dist, tris, origin, h, shape, limit, i, below, here, above, active_rows, changed_rows,
                  tri_out, dist_out, every_neighbour):
    """One Jacobi sweep's new values of plane ``i`` into ``tri_out`` and ``dist_out`` ((ny * nz,) each).

    ``below``, ``here`` and ``above`` ((ny * nz,) int32) are the triangles of planes i - 1, i and i + 1 as
    the previous sweep left them (any array where a plane is outside the grid), with its flags;
    ``dist`` ((n,) float32, mm) holds plane i's previous distances at their flat indices. A node takes a
    neighbour's triangle (26-neighbourhood) when that one is closer than its stored distance, squared.
    With ``every_neighbour`` false, a node tries only the neighbours flagged ``CHANGED_FLAG``, unless it
    is itself flagged ``NEAR_TIE_FLAG`` (and its own triangle, where a neighbour carries it, once another
    has taken its place): every other neighbour's triangle it tried in the previous sweep and found
    farther than its own by more than the rounding of the stored distance, so none of them can win now,
    and the sweep gives what trying them all would, bit for bit. Nodes farther than ``limit``
    (mm) keep theirs, and so do the (i, j) rows not marked in ``active_rows`` ((nx, ny) bool: rows next to
    a change of the previous sweep, where nothing else can change; their output rows are left unwritten).
    ``changed_rows[i, j]`` is set where a node of the row took another triangle. Within a row, the nodes
    with a neighbour to try are found first, by whole-row comparisons (xor of triangle ids, which
    vectorises); only those compute distances, once per distinct neighbouring triangle.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    px = origin[0] + h * i
    differs = np.empty(nz, here.dtype)
    own = np.empty(nz, here.dtype)
    own_tries_all = np.empty(nz, here.dtype)
    seen = np.empty(27, here.dtype)
    # the up to nine neighbouring rows (own row included) of the current row, copied once per row: the node
    # loop below reads them without taking a view of a plane per neighbouring row and node, which numba
    # counts references for
    neighbour_rows = np.empty((9, nz), here.dtype)
    which = np.empty(9, np.int64)
    starts = np.empty(9, np.int64)
    # a changed id has its sign bit set (x >> 31 is -1); or-ed with -1, every neighbour counts
    try_all = here.dtype.type(-1 if every_neighbour else 0)
    for j in range(ny):
        changed_rows[i, j] = False
        if not active_rows[i, j]:
            continue
        n_rows = 0
        for di in range(-1, 2):
            if i + di < 0 or i + di >= nx:
                continue
            for dj in range(-1, 2):
                if j + dj < 0 or j + dj >= ny:
                    continue
                which[n_rows] = di
                starts[n_rows] = (j + dj) * nz
                n_rows += 1
        out = j * nz
        row = i * ny * nz + out
        differs[:] = 0
        own_flagged = here[out:out + nz]
        for k in range(nz):
            own[k] = own_flagged[k] & TRIANGLE_BITS
            # -1 where the node had a near tie (or every neighbour is tried), else 0
            own_tries_all[k] = -((own_flagged[k] >> NEAR_TIE_BIT) & 1) | try_all
        # differs[k] != 0 where some 26-neighbour of node k to be tried carries another triangle (own row
        # included); three shifted whole-row passes, which vectorise, instead of 26 tests per node
        for r in range(n_rows):
            other = _plane_row(which[r], below, here, above, starts[r], nz)
            for k in range(nz - 1):
                x = other[k + 1]
                differs[k] |= ((x & TRIANGLE_BITS) ^ own[k]) & ((x >> 31) | own_tries_all[k])
            for k in range(nz):
                x = other[k]
                neighbour_rows[r, k] = x
                differs[k] |= ((x & TRIANGLE_BITS) ^ own[k]) & ((x >> 31) | own_tries_all[k])
            for k in range(1, nz):
                x = other[k - 1]
                differs[k] |= ((x & TRIANGLE_BITS) ^ own[k]) & ((x >> 31) | own_tries_all[k])
        py = origin[1] + h * j
        for k in range(nz):
            best_tri = own[k]
            best = dist[row + k]
            near_tie = False
            if differs[k] != 0 and best <= limit:
                pz = origin[2] + h * k
                best_sq = best * best
                # the nearest of the triangles tried (the node's own first) that did not end up as its best
                runner_up = np.inf
                tries_all = own_tries_all[k] != 0
                n_seen = 0
                for r in range(n_rows):
                    for kk in range(max(k - 1, 0), min(k + 2, nz)):
                        cand = neighbour_rows[r, kk] & TRIANGLE_BITS
                        if cand == best_tri:
                            continue
                        # an unchanged neighbour's triangle cannot win, but the node's own one can come
                        # back once another took its place (its exact distance is below the stored one)
                        if neighbour_rows[r, kk] >= 0 and not tries_all and cand != own[k]:
                            continue
                        # each distinct triangle once: neighbours mostly share a few
                        repeat = False
                        for t in range(n_seen):
                            if seen[t] == cand:
                                repeat = True
                                break
                        if repeat:
                            continue
                        seen[n_seen] = cand
                        n_seen += 1
                        d = _triangle_distance_sq(px, py, pz, tris, cand)
                        if d < best_sq:
                            runner_up = best_sq
                            best_sq = d
                            best_tri = cand
                        elif d < runner_up:
                            runner_up = d
                best = np.sqrt(best_sq)
                near_tie = runner_up <= (1.0 + NEAR_TIE_MARGIN) * best_sq
            flags = NEAR_TIE_FLAG if near_tie else 0
            if best_tri != own[k]:
                changed_rows[i, j] = True
                flags |= CHANGED_FLAG
            tri_out[out + k] = best_tri | flags
            dist_out[out + k] = best


@njit(cache=True, inline="always")
def _commit_plane(tri_grid, dist, i, ny, nz, active_rows, tri_out, dist_out):
    """Copy plane ``i``'s new values (its active rows) into the grids."""
    for j in range(ny):
        if not active_rows[i, j]:
            continue
        row = (i * ny + j) * nz
        for k in range(nz):
            tri_grid[row + k] = tri_out[j * nz + k]
            dist[row + k] = dist_out[j * nz + k]


@njit(cache=True, parallel=True)
def _refine_slabs(tri_grid, dist, tris, origin, h, shape, limit, active_rows, changed_rows, bounds,
                  every_neighbour):
    """``refine_sweep`` over the slabs of planes ``bounds[s]:bounds[s + 1]``, one slab per parallel task."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    plane = ny * nz
    n_slabs = bounds.size - 1
    # a slab's first plane reads the plane before it, which the previous slab may already have overwritten,
    # and its last plane the one after it: both are copied before any slab starts
    halo_below = np.empty((n_slabs, plane), tri_grid.dtype)
    halo_above = np.empty((n_slabs, plane), tri_grid.dtype)
    for s in range(n_slabs):
        if bounds[s] > 0:
            halo_below[s] = tri_grid[(bounds[s] - 1) * plane:bounds[s] * plane]
        if bounds[s + 1] < nx:
            halo_above[s] = tri_grid[bounds[s + 1] * plane:(bounds[s + 1] + 1) * plane]
    for s in prange(n_slabs):
        ring_tri = np.empty((2, plane), tri_grid.dtype)
        ring_dist = np.empty((2, plane), dist.dtype)
        first, end = bounds[s], bounds[s + 1]
        for i in range(first, end):
            here = tri_grid[i * plane:(i + 1) * plane]
            below = halo_below[s] if i == first else tri_grid[(i - 1) * plane:i * plane]
            above = halo_above[s] if i == end - 1 else tri_grid[(i + 1) * plane:(i + 2) * plane]
            active = False
            for j in range(ny):
                active |= active_rows[i, j]
            if active:
                _refine_plane(dist, tris, origin, h, shape, limit, i, below, here, above, active_rows,
                              changed_rows, ring_tri[i % 2], ring_dist[i % 2], every_neighbour)
            else:
                changed_rows[i, :] = False
            # plane i - 1 is read by no later plane of this slab now: its new values go in
            if i > first:
                _commit_plane(tri_grid, dist, i - 1, ny, nz, active_rows, ring_tri[(i - 1) % 2],
                              ring_dist[(i - 1) % 2])
        if end > first:
            _commit_plane(tri_grid, dist, end - 1, ny, nz, active_rows, ring_tri[(end - 1) % 2],
                          ring_dist[(end - 1) % 2])


SLABS_PER_THREAD = 4
"""Slabs of planes per numba thread in a refine sweep, handed out one at a time: a thread that a busy
machine slows down takes fewer of them."""
MIN_SLAB_PLANES = 4
"""Planes a slab has at least: each slab holds copies of two bordering planes, so this bounds the copies to
half a plane (2 bytes) per node on a machine with many threads."""


def refine_sweep(tri_grid, dist, tris, origin, h, shape, limit, active_rows, changed_rows, every_neighbour=False):
    """One Jacobi sweep of ``_refine_plane`` over the grid, in place.

    Every node reads the previous sweep's values. The planes are cut into slabs swept in parallel; within
    a slab, plane i's new values wait in a ring of two planes until plane i + 1 has been computed from the
    old plane i, then overwrite it, and the planes bordering the slab are read from copies taken before the
    sweep. So the sweep needs two planes a slab, not a second grid, and one parallel region, not one a plane
    (a region a plane waits on the slowest thread nx times, which on a shared machine costs more than the
    work).

    Parameters
    ----------
    tri_grid : (nx * ny * nz,) int32
        Triangle of every node, with the previous sweep's ``CHANGED_FLAG`` and ``NEAR_TIE_FLAG``; updated.
    dist : (nx * ny * nz,) float32, mm
        Its distance; updated.
    tris : (m, 3, 3) float64, mm
    origin : (3,) float64, mm
    h : float, mm
    shape : (3,) int64
    limit : float, mm
        Nodes farther than this keep their triangle.
    active_rows : (nx, ny) bool
        Rows that may change.
    changed_rows : (nx, ny) bool
        Set to the rows where a node took another triangle.
    every_neighbour : bool
        Try every neighbour's triangle (the first sweep), not only those flagged as changed.
    """
    nx = int(shape[0])
    n_slabs = max(1, min(nx // MIN_SLAB_PLANES, SLABS_PER_THREAD * get_num_threads()))
    bounds = np.linspace(0, nx, n_slabs + 1).round().astype(np.int64)
    with parallel_chunksize(1):
        _refine_slabs(tri_grid, dist, tris, origin, h, shape, float(limit), active_rows, changed_rows, bounds,
                      bool(every_neighbour))
