"""Quadric edge-collapse decimation with a bounded error.

Garland & Heckbert's quadric error metric ("Surface simplification using
quadric error metrics", SIGGRAPH 1997, doi:10.1145/258734.258849) with a
priority queue, area-weighted plane quadrics and three guards per collapse:

* topology: the link condition (the two end vertices share exactly the two
  opposite vertices of the edge's faces) and no vertex of valence below 3, so
  a closed two-manifold stays one;
* shape: no face around the edge turns by more than about 78° or degenerates
  (quality below 0.02); a sliver (quality below 0.1), whose normal means
  little, is compared with the mean normal of the faces around the edge instead,
  and a collapse that would leave a face below a quality of 0.3 (4√3·area /
  Σ edge², 1 for equilateral) and worse than before is postponed, its cost
  raised in proportion (as MeshLab's quality threshold does) — Comsol meshes
  long slivers badly;
  and where the new fan folds (two of its faces facing apart, as round the end
  of a slit) none of its faces crosses another or a face of the ring around it;
* error: the area-weighted RMS distance from the new vertex to the planes of
  all original faces merged into it stays below ``max_error`` (mm), and so
  does its distance to the plane of every face around the edge now (the RMS
  alone lets a vertex slide off small, sharply turned faces such as the end
  of a slit).

A collapse refused for its shape goes back into the queue at four times its
cost, up to twice (``MAX_TRIES``), so that refusals among the irregular
triangles of marching cubes are tried again once neighbouring collapses have
changed them.

The libraries on PyPI do not offer this combination: fast-simplification
(Fast-Quadric-Mesh-Simplification) has neither an error bound nor the link
condition, MeshLab's filter is not to be imported by the core, and Open3D's
does not keep a manifold manifold. Slit walls lie half a voxel apart; with the
error below a quarter voxel they never fold through each other.

The collapse loop (``_decimate``) is one numba kernel made of inlined steps:
``_queue_edges``, then per queue entry ``_queue_pop``, ``_entry_current``,
``_placement``, ``_collect_ring`` (for each end), ``_link_condition``,
``_candidate_position`` and ``_fan_check`` for up to four positions,
``_collapse`` and ``_requeue_around``; ``_compact_mesh`` renumbers what is
left.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import os

import numpy as np
from numba import njit

from .mesh_checks import corners_cross, corner_normal

FLIP_COS = 0.2
FOLD_COS = -0.5
MIN_QUALITY = 0.3
DEGENERATE_QUALITY = 0.02
SLIVER_QUALITY = 0.1
OFF_PLANE_FACTOR = 2.0
QUALITY_PENALTY = 0.1
MAX_TRIES = 2
RETRY_FACTOR = 4.0
MAX_VALENCE = 256
# one collapse pushes at most an edge per vertex of the two rings (fewer than 2 * MAX_VALENCE) and one retry
QUEUE_MARGIN = 2 * MAX_VALENCE + 8
SPLIT_FACES = 200_000

# Queue entries pack an edge and its state into two int64 each:
#   key = (lo << VERTEX_BITS) | hi          the edge's end vertices, lo < hi (so one edge has one key);
#   tag = (version[lo] + version[hi]) << TRIES_BITS | tries
# The low TRIES_BITS bits of the tag count the times the collapse was refused and requeued (0 to MAX_TRIES);
# the rest is the sum of the ends' versions when the entry was pushed. A collapse bumps the version of both
# its ends and versions only grow, so an entry whose sum no longer matches is stale (an end moved or died):
# the queue is never searched or updated in place, stale entries are skipped when popped. Those two words
# and a link per entry keep the queue in one (3, capacity) array (see ``_new_queue``).
VERTEX_BITS = 32
VERTEX_MASK = (1 << VERTEX_BITS) - 1
TRIES_BITS = 2
TRIES_MASK = (1 << TRIES_BITS) - 1
assert MAX_TRIES <= TRIES_MASK, "the retry count must fit in the tag's low bits"

# Slots of the counters ``_decimate`` returns (``stats``, (N_STATS,) int64), to see where a mesh's collapses
# go; the pipeline does not read them. Slots 6 to 9 count the shape checks that failed, per candidate position
# (up to four per entry), so their sum can exceed STAT_SHAPE_REFUSALS.
STAT_POPS = 0               # queue entries popped, stale ones included
STAT_COLLAPSES = 1          # collapses made
STAT_LINK_REFUSALS = 2      # refused by the link condition or a valence below 3
STAT_SHAPE_REFUSALS = 3     # refused: no candidate position passed ``_fan_check``
STAT_QUALITY_POSTPONED = 4  # requeued at a raised cost: a new face below MIN_QUALITY
STAT_QUEUE_LEFT = 5         # entries still queued at the end
STAT_DEGENERATE = 6         # a face would vanish or fall below DEGENERATE_QUALITY
STAT_OFF_PLANE = 7          # the new vertex lies farther than OFF_PLANE_FACTOR * max_error off a face's plane
STAT_FLIPPED = 8            # a face would turn by more than acos(FLIP_COS)
STAT_CROSSING = 9           # the folded fan crosses itself or the ring around it
N_STATS = 10


@njit(cache=True, inline="always")
def _quadric_error(q, x, y, z):
    return (q[0] * x * x + 2.0 * q[1] * x * y + 2.0 * q[2] * x * z + 2.0 * q[3] * x
            + q[4] * y * y + 2.0 * q[5] * y * z + 2.0 * q[6] * y
            + q[7] * z * z + 2.0 * q[8] * z + q[9])


@njit(cache=True, inline="always")
def _edge_quadric(Q, u, v):
    """The summed quadric of vertices u and v of ``Q`` (n, 10), as a 10-tuple.

    A tuple and not a scratch array: numba counts a reference for every array bound to a parameter of an
    inlined helper, at a cost (an atomic add and subtract) that the millions of pushes and pops would pay.
    """
    return (Q[u, 0] + Q[v, 0], Q[u, 1] + Q[v, 1], Q[u, 2] + Q[v, 2], Q[u, 3] + Q[v, 3], Q[u, 4] + Q[v, 4],
            Q[u, 5] + Q[v, 5], Q[u, 6] + Q[v, 6], Q[u, 7] + Q[v, 7], Q[u, 8] + Q[v, 8], Q[u, 9] + Q[v, 9])


@njit(cache=True, inline="always")
def _placement(q, V, a, b):
    """Position minimising the quadric ``q`` (a 10-tuple) near the edge (a, b) of ``V`` (n, 3), and its error."""
    a00, a01, a02, a11, a12, a22 = q[0], q[1], q[2], q[4], q[5], q[7]
    det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    scale = (a00 + a11 + a22) / 3.0
    ax, ay, az = V[a, 0], V[a, 1], V[a, 2]
    bx, by, bz = V[b, 0], V[b, 1], V[b, 2]
    mx = 0.5 * (ax + bx)
    my = 0.5 * (ay + by)
    mz = 0.5 * (az + bz)
    ex = ax - bx
    ey = ay - by
    ez = az - bz
    length2 = ex * ex + ey * ey + ez * ez
    best_x, best_y, best_z = mx, my, mz
    best = _quadric_error(q, mx, my, mz)
    # The 3x3 system is solved by its adjugate only when it is well conditioned relative to its own scale
    # (det has the units of scale³): on flat or cylindrical stretches it is singular or nearly so, and its
    # solution would run off along the free direction.
    if scale > 0.0 and abs(det) > 1e-6 * scale * scale * scale:
        b0, b1, b2 = -q[3], -q[6], -q[8]
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        x = (c00 * b0 + c01 * b1 + c02 * b2) / det
        y = (c01 * b0 + c11 * b1 + c12 * b2) / det
        z = (c02 * b0 + c12 * b1 + c22 * b2) / det
        # and kept only within half the edge's length of its midpoint, so that a nearly singular quadric
        # cannot move the vertex far from the edge it replaces
        if (x - mx) ** 2 + (y - my) ** 2 + (z - mz) ** 2 <= 0.25 * length2:
            e = _quadric_error(q, x, y, z)
            if e < best:
                best, best_x, best_y, best_z = e, x, y, z
    # the two ends compete with the midpoint and the optimum
    for t in (0.0, 1.0):
        x = bx + t * ex
        y = by + t * ey
        z = bz + t * ez
        e = _quadric_error(q, x, y, z)
        if e < best:
            best, best_x, best_y, best_z = e, x, y, z
    return best_x, best_y, best_z, max(best, 0.0)


BUCKETS_PER_OCTAVE = 8
N_BUCKETS = 1024


@njit(cache=True, inline="always")
def _bucket(c, floor):
    """Bucket of a cost: 1/8-octave bins of log2(cost), bin 0 for costs at or below ``floor``.

    Buckets instead of a heap: push and pop in constant time, at the price of taking costs within a
    ninth of each other (2^(1/8)) as equal; 1024 bins span 128 octaves above the floor.
    """
    if c <= floor:
        return 0
    k = int((np.log2(c) - np.log2(floor)) * BUCKETS_PER_OCTAVE) + 1
    return min(k, N_BUCKETS - 1)


@njit(cache=True, inline="always")
def _edge_key(lo, hi):
    """Queue key of the edge (lo, hi), lo < hi (layout above ``VERTEX_BITS``)."""
    return (lo << VERTEX_BITS) | hi


@njit(cache=True, inline="always")
def _key_ends(k):
    """The end vertices (lo, hi) of queue key k."""
    return k >> VERTEX_BITS, k & VERTEX_MASK


@njit(cache=True, inline="always")
def _edge_tag(version, lo, hi, tries):
    """Queue tag of edge (lo, hi) at the current versions of its ends, refused ``tries`` times so far."""
    return ((version[lo] + version[hi]) << TRIES_BITS) | tries


@njit(cache=True, inline="always")
def _entry_current(k, t, version):
    """Whether queue entry (key k, tag t) still stands for a live edge at its current versions.

    The versions alone tell: a collapse bumps both of its ends' versions (so every entry pushed before it at
    the vertex that dies is stale from then on) and a dead vertex is in no live face, so in no ring, and is
    never pushed again.
    """
    lo, hi = _key_ends(k)
    return (t >> TRIES_BITS) == version[lo] + version[hi]


# columns of the (n, 2) face-reference spans: vertex v's faces are ref_face[span[v, START]:][:span[v, COUNT]]
START, COUNT = 0, 1

KEY, TAG, NEXT = 0, 1, 2
FREE = NEXT  # an entry is in a bucket's list or in the free list, never in both, so one link serves both
USED, FREE_TOP, LOWEST, QUEUED = N_BUCKETS, N_BUCKETS + 1, N_BUCKETS + 2, N_BUCKETS + 3


@njit(cache=True)
def _new_queue(capacity):
    """An empty bucket queue: ``queue`` (3, capacity) int64 and ``head`` (N_BUCKETS + 4,) int64.

    ``queue`` holds per entry its edge key, its tag and the next entry of its
    bucket or, once popped, of the free list (rows KEY, TAG, NEXT = FREE); ``head`` the first entry of
    every bucket, then the entries used, the top of the free list, the lowest
    non-empty bucket and the entries queued (at USED, FREE_TOP, LOWEST,
    QUEUED). Two arrays instead of six, because numba counts references to
    every array argument of every helper call in the collapse loop.
    """
    head = -np.ones(N_BUCKETS + 4, np.int64)
    head[USED], head[FREE_TOP], head[LOWEST], head[QUEUED] = 0, -1, N_BUCKETS, 0
    return np.empty((3, capacity), np.int64), head


@njit(cache=True)
def _compact_queue(queue, head, version):
    """Drop the stale entries of the queue in place (those whose versions are out of date).

    Every edge has at most two entries that are not stale (``_requeue_around`` can push an edge from both
    rings), so with room for three entries per face (two per edge of a closed mesh) the queue never needs
    to grow; its arrays are never replaced, which keeps the hot loop free of
    reference counting. (Should a mesh that is not a closed two-manifold ever leave too little
    room, the collapse loop stops rather than write past the arrays.)
    """
    n_keep = 0
    keep_key = np.empty(head[QUEUED], np.int64)
    keep_tag = np.empty(head[QUEUED], np.int64)
    keep_bucket = np.empty(head[QUEUED], np.int64)
    for bucket in range(N_BUCKETS):
        slot = head[bucket]
        while slot >= 0:
            k = queue[KEY, slot]
            if _entry_current(k, queue[TAG, slot], version):
                keep_key[n_keep] = k
                keep_tag[n_keep] = queue[TAG, slot]
                keep_bucket[n_keep] = bucket
                n_keep += 1
            slot = queue[NEXT, slot]
        head[bucket] = -1
    # pushed back last first, so that every bucket keeps its order and the pops after a compaction are the
    # pops there would have been
    for i in range(n_keep - 1, -1, -1):
        bucket = keep_bucket[i]
        queue[KEY, i] = keep_key[i]
        queue[TAG, i] = keep_tag[i]
        queue[NEXT, i] = head[bucket]
        head[bucket] = i
    head[USED] = n_keep
    head[FREE_TOP] = -1
    head[QUEUED] = n_keep


@njit(cache=True, inline="always")
def _queue_push(queue, head, c, k, t, floor):
    """Push onto the bucket queue (approximate priority: costs within 1/8 octave are popped last-in first).

    The caller keeps ``QUEUE_MARGIN`` unused entries beyond ``head[USED]`` (``_compact_queue``), so a
    push never writes past the arrays.
    """
    if head[FREE_TOP] >= 0:
        slot = head[FREE_TOP]
        head[FREE_TOP] = queue[FREE, slot]
    else:
        slot = head[USED]
        head[USED] += 1
    bucket = _bucket(c, floor)
    queue[KEY, slot] = k
    queue[TAG, slot] = t
    queue[NEXT, slot] = head[bucket]
    head[bucket] = slot
    if bucket < head[LOWEST]:
        head[LOWEST] = bucket
    head[QUEUED] += 1


@njit(cache=True, inline="always")
def _queue_pop(queue, head):
    """Pop from the lowest non-empty bucket; returns (key, tag), or (-1, 0) when empty."""
    while head[LOWEST] < N_BUCKETS and head[head[LOWEST]] < 0:
        head[LOWEST] += 1
    bucket = head[LOWEST]
    if bucket >= N_BUCKETS:
        return -1, 0
    slot = head[bucket]
    head[bucket] = queue[NEXT, slot]
    queue[FREE, slot] = head[FREE_TOP]
    head[FREE_TOP] = slot
    head[QUEUED] -= 1
    return queue[KEY, slot], queue[TAG, slot]


@njit(cache=True, inline="always")
def _push_edge(Q, W, V, version, max_sq, queue, head, floor, u, v):
    """Queue the collapse of edge (u, v) if its quadric error is within the bound."""
    x, y, z, e = _placement(_edge_quadric(Q, u, v), V, u, v)
    if e <= max_sq * (W[u] + W[v]):
        lo = min(u, v)
        hi = max(u, v)
        _queue_push(queue, head, e, _edge_key(lo, hi), _edge_tag(version, lo, hi, 0), floor)


@njit(cache=True, inline="always")
def _face_normal(V, F, f):
    """Cross product of face f's edges (twice its area, along its normal), read from V and F in place."""
    i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
    return corner_normal(V[i0, 0], V[i0, 1], V[i0, 2], V[i1, 0], V[i1, 1], V[i1, 2], V[i2, 0], V[i2, 1], V[i2, 2])


@njit(cache=True)
def _rebuild_refs(faces, face_alive, ref_face, span):
    """Write the live faces around each vertex into ``ref_face``: vertex v's ``span[v, COUNT]`` of them from
    ``span[v, START]`` on (``span``: (n, 2) int64).

    In place, so that the arrays of the collapse loop are never replaced; returns the entries used.
    """
    span[:, COUNT] = 0
    for f in range(faces.shape[0]):
        if face_alive[f]:
            for c in range(3):
                span[faces[f, c], COUNT] += 1
    total = 0
    for v in range(span.shape[0]):
        span[v, START] = total
        total += span[v, COUNT]
        span[v, COUNT] = 0
    for f in range(faces.shape[0]):
        if face_alive[f]:
            for c in range(3):
                v = faces[f, c]
                ref_face[span[v, START] + span[v, COUNT]] = f
                span[v, COUNT] += 1
    return total


@njit(cache=True, inline="always")
def _moved(idx, v, x, y, z, px, py, pz):
    """Corner ``idx`` at (px, py, pz) after vertex v moves to (x, y, z)."""
    if idx == v:
        return x, y, z
    return px, py, pz


@njit(cache=True, inline="always")
def _tri_quality(ax, ay, az, bx, by, bz, cx, cy, cz, twice_area):
    """4√3·area / Σ edge² of the triangle abc (1 for equilateral, 0 for degenerate); twice its area given."""
    l2 = ((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2 + (bx - cx) ** 2 + (by - cy) ** 2 + (bz - cz) ** 2
          + (cx - ax) ** 2 + (cy - ay) ** 2 + (cz - az) ** 2)
    return 3.4641016151377544 * twice_area / l2 if l2 > 0.0 else 0.0


@njit(cache=True, inline="always")
def _fan_faces_cross(P, I, s, t):
    """Whether new fan faces s and t (corners ``P[:, :3]`` (k, 3, 3) mm, ids ``I`` (k, 3)) cross."""
    return corners_cross(P[s, 0, 0], P[s, 0, 1], P[s, 0, 2], P[s, 1, 0], P[s, 1, 1], P[s, 1, 2],
                         P[s, 2, 0], P[s, 2, 1], P[s, 2, 2], I[s, 0], I[s, 1], I[s, 2],
                         P[t, 0, 0], P[t, 0, 1], P[t, 0, 2], P[t, 1, 0], P[t, 1, 1], P[t, 1, 2],
                         P[t, 2, 0], P[t, 2, 1], P[t, 2, 2], I[t, 0], I[t, 1], I[t, 2])


@njit(cache=True, inline="always")
def _fan_face_crosses(P, I, s, V, g0, g1, g2):
    """Whether new fan face s crosses the mesh face with corners g0, g1, g2 of ``V`` (n, 3)."""
    return corners_cross(P[s, 0, 0], P[s, 0, 1], P[s, 0, 2], P[s, 1, 0], P[s, 1, 1], P[s, 1, 2],
                         P[s, 2, 0], P[s, 2, 1], P[s, 2, 2], I[s, 0], I[s, 1], I[s, 2],
                         V[g0, 0], V[g0, 1], V[g0, 2], V[g1, 0], V[g1, 1], V[g1, 2],
                         V[g2, 0], V[g2, 1], V[g2, 2], g0, g1, g2)


@njit(cache=True, inline="always")
def _mean_normal(a, b, V, F, ref_face, span, face_alive):
    """Area-weighted mean normal (unnormalised) of the live faces around a and b, the faces on the edge (a, b)
    counted twice: the reference of slivers, whose own normal is mostly noise."""
    avg_x, avg_y, avg_z = 0.0, 0.0, 0.0
    for end in range(2):
        v = a if end == 0 else b
        for r in range(span[v, START], span[v, START] + span[v, COUNT]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            ox, oy, oz = _face_normal(V, F, f)
            avg_x += ox
            avg_y += oy
            avg_z += oz
    return avg_x, avg_y, avg_z


@njit(cache=True, inline="always")
def _fan_check(x, y, z, a, b, V, F, ref_face, span, face_alive, rings, n_a, n_b, max_error, fan_ids, fan):
    """Shape checks of moving a and b to (x, y, z) mm: returns (first failure, worst new quality).

    Checks every face around a and b but the two on the edge, as it would be after the move; the failure is
    the ``STAT_*`` slot of the first check that fails, -1 if all pass. Fills ``fan_ids`` (k, 3) with the new
    faces' corners and ``fan`` (k, 4, 3) with their corner positions (mm) and, in row 3, their unit normals.
    The worst quality is that of the new faces worse than before (1.0 if none is). ``rings`` (2, MAX_VALENCE)
    holds the neighbours of a (n_a of them) and of b (n_b).
    """
    n_fan = 0
    folded = False
    worst_quality = 1.0
    # the mean normal around the edge, found when the first sliver needs it (-1: not yet)
    avg_x, avg_y, avg_z, avg_len = 0.0, 0.0, 0.0, -1.0
    for end in range(2):
        v = a if end == 0 else b
        other = b if end == 0 else a
        for r in range(span[v, START], span[v, START] + span[v, COUNT]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
            # the two faces on the edge vanish with it
            if i0 == other or i1 == other or i2 == other:
                continue
            q0x, q0y, q0z = V[i0, 0], V[i0, 1], V[i0, 2]
            q1x, q1y, q1z = V[i1, 0], V[i1, 1], V[i1, 2]
            q2x, q2y, q2z = V[i2, 0], V[i2, 1], V[i2, 2]
            p0x, p0y, p0z = _moved(i0, v, x, y, z, q0x, q0y, q0z)
            p1x, p1y, p1z = _moved(i1, v, x, y, z, q1x, q1y, q1z)
            p2x, p2y, p2z = _moved(i2, v, x, y, z, q2x, q2y, q2z)
            ox, oy, oz = corner_normal(q0x, q0y, q0z, q1x, q1y, q1z, q2x, q2y, q2z)
            nx, ny, nz = corner_normal(p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z)
            lo = np.sqrt(ox * ox + oy * oy + oz * oz)
            ln = np.sqrt(nx * nx + ny * ny + nz * nz)
            if lo == 0.0 or ln <= 1e-12 * lo:
                return STAT_DEGENERATE, worst_quality
            # the new vertex's distance to this face's plane: the quadric's RMS over all merged faces
            # lets it slide off a small face that turns sharply (the end of a slit)
            offset = (ox * (x - V[v, 0]) + oy * (y - V[v, 1]) + oz * (z - V[v, 2])) / lo
            if abs(offset) > OFF_PLANE_FACTOR * max_error:
                return STAT_OFF_PLANE, worst_quality
            old_quality = _tri_quality(q0x, q0y, q0z, q1x, q1y, q1z, q2x, q2y, q2z, lo)
            if old_quality < SLIVER_QUALITY:
                if avg_len < 0.0:
                    avg_x, avg_y, avg_z = _mean_normal(a, b, V, F, ref_face, span, face_alive)
                    avg_len = np.sqrt(avg_x * avg_x + avg_y * avg_y + avg_z * avg_z)
                reference = (avg_x * nx + avg_y * ny + avg_z * nz) < FLIP_COS * avg_len * ln
            else:
                reference = (ox * nx + oy * ny + oz * nz) < FLIP_COS * lo * ln
            if reference:
                return STAT_FLIPPED, worst_quality
            new_quality = _tri_quality(p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z, ln)
            if new_quality < DEGENERATE_QUALITY:
                return STAT_DEGENERATE, worst_quality
            if new_quality < worst_quality and new_quality < old_quality:
                worst_quality = new_quality
            fan_ids[n_fan, 0] = a if i0 == b else i0
            fan_ids[n_fan, 1] = a if i1 == b else i1
            fan_ids[n_fan, 2] = a if i2 == b else i2
            fan[n_fan, 0, 0], fan[n_fan, 0, 1], fan[n_fan, 0, 2] = p0x, p0y, p0z
            fan[n_fan, 1, 0], fan[n_fan, 1, 1], fan[n_fan, 1, 2] = p1x, p1y, p1z
            fan[n_fan, 2, 0], fan[n_fan, 2, 1], fan[n_fan, 2, 2] = p2x, p2y, p2z
            nx /= ln
            ny /= ln
            nz /= ln
            fan[n_fan, 3, 0], fan[n_fan, 3, 1], fan[n_fan, 3, 2] = nx, ny, nz
            # A fold (two new faces more than 120° apart) is where new faces can cross; only then are the
            # quadratic crossing tests below run.
            if not folded:
                for t in range(n_fan):
                    if fan[t, 3, 0] * nx + fan[t, 3, 1] * ny + fan[t, 3, 2] * nz < FOLD_COS:
                        folded = True
                        break
            n_fan += 1
    if not folded:
        return -1, worst_quality
    for s1 in range(n_fan):
        for s2 in range(s1 + 1, n_fan):
            if _fan_faces_cross(fan, fan_ids, s1, s2):
                return STAT_CROSSING, worst_quality
    # and against the faces of the ring around the fan (the neighbours' faces that touch neither a nor b)
    for s3 in range(n_a + n_b):
        w = rings[0, s3] if s3 < n_a else rings[1, s3 - n_a]
        if w == a or w == b:
            continue
        for r in range(span[w, START], span[w, START] + span[w, COUNT]):
            g = ref_face[r]
            if not face_alive[g]:
                continue
            g0, g1, g2 = F[g, 0], F[g, 1], F[g, 2]
            if g0 == a or g0 == b or g1 == a or g1 == b or g2 == a or g2 == b:
                continue
            for s1 in range(n_fan):
                if _fan_face_crosses(fan, fan_ids, s1, V, g0, g1, g2):
                    return STAT_CROSSING, worst_quality
    return -1, worst_quality


@njit(cache=True, nogil=True)
def vertex_quadrics(V, F):
    """Area-weighted plane quadrics summed at each vertex.

    Parameters
    ----------
    V : (n, 3) float64, mm
    F : (m, 3) int64

    Returns
    -------
    Q : (n, 10) float64
        Per vertex, the sum over its faces of area × (a², ab, ac, ad, b², bc, bd, c², cd, d²) for the
        face's plane ax + by + cz + d = 0 (unit normal, d in mm): the upper triangle of the symmetric 4×4
        matrix whose quadratic form gives the area-weighted squared distance to the planes (mm⁴).
    W : (n,) float64, mm²
        Per vertex, the summed area of its faces.
    """
    n = V.shape[0]
    Q = np.zeros((n, 10))
    W = np.zeros(n)
    for f in range(F.shape[0]):
        nx, ny, nz = _face_normal(V, F, f)
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length == 0.0:
            continue
        area = 0.5 * length
        a, b, c = nx / length, ny / length, nz / length
        d = -(a * V[F[f, 0], 0] + b * V[F[f, 0], 1] + c * V[F[f, 0], 2])
        k = (a * a, a * b, a * c, a * d, b * b, b * c, b * d, c * c, c * d, d * d)
        for corner in range(3):
            v = F[f, corner]
            for i in range(10):
                Q[v, i] += area * k[i]
            W[v] += area
    return Q, W


@njit(cache=True, inline="always")
def _collect_ring(v, other, F, ref_face, span, face_alive, rings, end, shared):
    """The distinct neighbours of vertex v, and its live faces that also hold vertex ``other``.

    Writes the neighbours into row ``end`` of ``rings`` (2, MAX_VALENCE) (in the order met, ``other`` among
    them) and the faces into ``shared``; returns (neighbours, shared faces). Both hold ``MAX_VALENCE`` entries,
    enough since the caller checked that v's face references are fewer. On the edge (a, b) of a closed
    two-manifold, both ends find the same two shared faces.
    """
    n_ring = 0
    n_shared = 0
    for r in range(span[v, START], span[v, START] + span[v, COUNT]):
        f = ref_face[r]
        if not face_alive[f]:
            continue
        if F[f, 0] == other or F[f, 1] == other or F[f, 2] == other:
            shared[n_shared] = f
            n_shared += 1
        for c in range(3):
            w = F[f, c]
            if w != v:
                # a linear search: rings hold a handful of vertices, a mark array would need clearing
                seen = False
                for t in range(n_ring):
                    if rings[end, t] == w:
                        seen = True
                        break
                if not seen:
                    rings[end, n_ring] = w
                    n_ring += 1
    return n_ring, n_shared


@njit(cache=True, inline="always")
def _link_condition(a, b, F, shared, rings, n_a, n_b):
    """Whether collapsing edge (a, b) keeps a closed two-manifold one (Dey et al.'s link condition).

    The rings of a (``rings[0, :n_a]``) and of b (``rings[1, :n_b]``) may share only the opposite corners of
    the two faces on the edge (``shared[0]``, ``shared[1]``); with a third common neighbour c, the edge from the
    merged vertex to c would carry the faces of both (ac and bc), four faces on one edge. The merged vertex
    keeps n_a + n_b - 4 neighbours (each ring holds the other end, and the two opposite corners are counted in
    both), which must be at least 3.
    """
    # the third corner of a face is its corner sum less the two known ones
    opposite0 = F[shared[0], 0] + F[shared[0], 1] + F[shared[0], 2] - a - b
    opposite1 = F[shared[1], 0] + F[shared[1], 1] + F[shared[1], 2] - a - b
    common = 0
    for s in range(n_a):
        v = rings[0, s]
        if v == b:
            continue
        for t in range(n_b):
            if rings[1, t] == v:
                common += 1
                if v != opposite0 and v != opposite1:
                    return False
                break
    return common == 2 and n_a + n_b - 4 >= 3


@njit(cache=True, inline="always")
def _candidate_position(candidate, x, y, z, V, a, b):
    """Candidate ``candidate`` (0 to 3) for the merged vertex: the quadric's optimum (x, y, z), a, b, the midpoint.

    The optimum often fails the shape checks at a crease, where an end vertex or the midpoint still passes.
    """
    if candidate == 0:
        return x, y, z
    if candidate == 1:
        return V[a, 0], V[a, 1], V[a, 2]
    if candidate == 2:
        return V[b, 0], V[b, 1], V[b, 2]
    return 0.5 * (V[a, 0] + V[b, 0]), 0.5 * (V[a, 1] + V[b, 1]), 0.5 * (V[a, 2] + V[b, 2])


@njit(cache=True, inline="always")
def _requeue(queue, head, cost, edge_key, version, a, b, tries, floor):
    """Push a refused edge back at ``cost``, one try more, unless it has had ``MAX_TRIES`` already."""
    if tries < MAX_TRIES:
        _queue_push(queue, head, cost, edge_key, _edge_tag(version, a, b, tries + 1), floor)


@njit(cache=True, inline="always")
def _collapse(a, b, x, y, z, shared, V, F, Q, W, face_alive, version, ref_face, span, ref_used):
    """Merge vertex b into a at (x, y, z) mm: the two faces on the edge die, b's faces take a.

    a's face references are written anew at the end of ``ref_face`` (its live faces, then b's), so no list
    is ever moved; when the array is full, every list is rebuilt from the live faces first. Both versions
    are bumped, which makes every queued entry of an edge at a or b stale. Returns the references used.
    """
    face_alive[shared[0]] = False
    face_alive[shared[1]] = False
    if ref_used + span[a, COUNT] + span[b, COUNT] > ref_face.shape[0]:
        ref_used = _rebuild_refs(F, face_alive, ref_face, span)
    start = ref_used
    for end in range(2):
        v = a if end == 0 else b
        for r in range(span[v, START], span[v, START] + span[v, COUNT]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            for c in range(3):
                if F[f, c] == b:
                    F[f, c] = a
            ref_face[ref_used] = f
            ref_used += 1
    span[a, START] = start
    span[a, COUNT] = ref_used - start
    span[b, COUNT] = 0
    V[a, 0], V[a, 1], V[a, 2] = x, y, z
    # the merged vertex stands for the original faces of both: the quadrics and areas add
    for i in range(10):
        Q[a, i] += Q[b, i]
    W[a] += W[b]
    version[a] += 1
    version[b] += 1
    return ref_used


@njit(cache=True, inline="always")
def _requeue_around(a, b, rings, n_a, n_b, locked, Q, W, V, version, max_sq, queue, head, floor):
    """Queue afresh the edges from the merged vertex a to the old neighbours of a and b (``rings[0, :n_a]``,
    ``rings[1, :n_b]``).

    The two opposite corners of the edge are in both rings and so are queued twice, with the same key and
    tag (after a collapse the copy pops as stale; after a refusal it is tried once more). Locked vertices
    (the seam) stay unqueued. The rings were collected from live faces, so they hold no dead vertex.
    """
    for s in range(n_a + n_b):
        v = rings[0, s] if s < n_a else rings[1, s - n_a]
        if v == a or v == b or locked[v]:
            continue
        _push_edge(Q, W, V, version, max_sq, queue, head, floor, a, v)


@njit(cache=True, inline="always")
def _queue_edges(F, locked, Q, W, V, version, max_sq, queue, head, floor):
    """Queue every edge of faces ``F`` (each once, from the corner pair with a < b) whose ends are not locked."""
    for f in range(F.shape[0]):
        for c in range(3):
            a = F[f, c]
            b = F[f, (c + 1) % 3]
            if a < b and not locked[a] and not locked[b]:
                _push_edge(Q, W, V, version, max_sq, queue, head, floor, a, b)


@njit(cache=True)
def _compact_mesh(V, F, Q, W, face_alive, live):
    """The live faces and the vertices they use, renumbered in order of first use.

    Returns
    -------
    vertices : (n', 3) float64, mm
    faces : (live, 3) int64
    remap : (n,) int64
        New index of each vertex, -1 for those no live face uses.
    Q : (n', 10) float64
    W : (n',) float64, mm²
    """
    n = V.shape[0]
    m = F.shape[0]
    remap = -np.ones(n, np.int64)
    count = 0
    for f in range(m):
        if face_alive[f]:
            for c in range(3):
                v = F[f, c]
                if remap[v] < 0:
                    remap[v] = count
                    count += 1
    out_v = np.empty((count, 3))
    for v in range(n):
        if remap[v] >= 0:
            out_v[remap[v]] = V[v]
    out_f = np.empty((live, 3), np.int64)
    k = 0
    for f in range(m):
        if face_alive[f]:
            for c in range(3):
                out_f[k, c] = remap[F[f, c]]
            k += 1
    out_q = np.empty((count, 10))
    out_w = np.empty(count)
    for v in range(n):
        if remap[v] >= 0:
            out_q[remap[v]] = Q[v]
            out_w[remap[v]] = W[v]
    return out_v, out_f, remap, out_q, out_w


@njit(cache=True, nogil=True)
def _decimate(vertices, faces, target, max_error, locked, Q_given, W_given):
    """Collapse edges, cheapest first, until ``target`` faces remain or no collapse fits the bound.

    One kernel, its steps inlined: numba counts references to every array argument of every call in the
    collapse loop, and the state below stays in local arrays that are never replaced.

    Parameters
    ----------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
        A closed two-manifold (a boundary or non-manifold edge is never collapsed, and the loop stops if the
        queue ever outgrows its room). Overwritten, as are ``Q_given`` and ``W_given``: pass copies.
    target : int
        Face count to stop at.
    max_error : float, mm
        Bound on the area-weighted RMS distance of a merged vertex to the planes of the original faces it
        stands for.
    locked : (n,) bool
        Vertices whose edges are never collapsed (the seam between the halves of ``_decimate_in_halves``).
    Q_given : (n, 10) float64, or any other number of rows
        Plane quadrics to start from, as ``vertex_quadrics`` makes them (each plane's
        (a², ab, ac, ad, b², bc, bd, c², cd, d²) times the face's area, summed at its corners; d in mm, area
        in mm²); with another row count (``np.empty((0, 10))``) they are computed from the mesh.
    W_given : (n,) float64, mm²
        The area sums that go with ``Q_given``.

    Returns
    -------
    vertices : (n', 3) float64, mm
    faces : (m', 3) int64
    worst : float, mm
        Largest RMS distance of any merged vertex made.
    stats : (N_STATS,) int64
        Counters, by the ``STAT_*`` slots.
    remap : (n,) int64
        Index of each input vertex in the output, -1 where it was merged away.
    Q : (n', 10) float64
    W : (n',) float64, mm²
        The quadrics and area sums of the output vertices, for a second run on a joined mesh.
    """
    n = vertices.shape[0]
    m = faces.shape[0]
    # worked on in place: the callers hand over arrays of their own, which saves a copy of the mesh and its
    # quadrics (80 B a face) at the decimation's peak
    V = vertices
    F = faces
    if Q_given.shape[0] == n:
        Q = Q_given
        W = W_given
    else:
        Q, W = vertex_quadrics(V, F)
    face_alive = np.ones(m, np.bool_)
    version = np.zeros(n, np.int64)
    # Vertex v's faces are ref_face[span[v, START]:][:span[v, COUNT]], dead faces included until the next
    # rebuild. 3m references to begin with; the other 3m take the lists that collapses append. int32: a face
    # index fits (a mesh of 2^31 / 6 faces would need some 50 GB here), and it is 24 B a face less than int64.
    ref_face = np.empty(6 * m, np.int32)
    span = np.empty((n, 2), np.int64)
    ref_used = _rebuild_refs(F, face_alive, ref_face, span)

    # A closed mesh has 1.5 edges per face, each with one current entry; 3m leaves room for stale ones, and
    # the margin for the pushes of one collapse (two rings and a requeue).
    cap = 3 * m + QUEUE_MARGIN
    queue, head = _new_queue(cap)
    # W counts every face at its three corners. Costs are area-weighted squared distances (mm⁴); the
    # floor, far below any cost that matters, starts the logarithmic buckets and takes the zero costs
    # of flat regions.
    total_area = W.sum() / 3.0
    floor = 1e-12 * max_error * max_error * max(total_area, 1e-300) / max(m, 1)
    max_sq = max_error * max_error
    _queue_edges(F, locked, Q, W, V, version, max_sq, queue, head, floor)

    live = m
    worst = 0.0
    stats = np.zeros(N_STATS, np.int64)
    # scratch for one collapse: the rings of a and b, the faces on the edge, the new fan's corners and normals
    rings = np.empty((2, MAX_VALENCE), np.int64)
    shared = np.empty(MAX_VALENCE, np.int64)
    fan_ids = np.empty((MAX_VALENCE, 3), np.int64)
    fan = np.empty((MAX_VALENCE, 4, 3))
    while live > target:
        if head[USED] + QUEUE_MARGIN > cap:
            _compact_queue(queue, head, version)
            if head[USED] + QUEUE_MARGIN > cap:
                break
        edge_key, edge_tag = _queue_pop(queue, head)
        if edge_key < 0:
            break
        stats[STAT_POPS] += 1
        a, b = _key_ends(edge_key)
        tries = edge_tag & TRIES_MASK
        if not _entry_current(edge_key, edge_tag, version):
            continue
        qsum = _edge_quadric(Q, a, b)
        x, y, z, e = _placement(qsum, V, a, b)
        # e / (W[a] + W[b]) is the mean squared distance to the merged planes, so this bounds the RMS
        if e > max_sq * (W[a] + W[b]):
            continue
        # a refused edge is requeued at RETRY_FACTOR times this; lifted off the floor so that it leaves
        # bucket 0 and waits behind the free collapses of flat regions
        cost_now = max(e, 2.0 * floor)
        # on a two-manifold a vertex has as many neighbours as faces, so the face references (dead ones
        # included) bound both rings and the new fan, whose scratch arrays are MAX_VALENCE long
        if span[a, COUNT] + span[b, COUNT] >= MAX_VALENCE:
            continue
        n_a, n_shared = _collect_ring(a, b, F, ref_face, span, face_alive, rings, 0, shared)
        if n_shared != 2:
            continue
        n_b, _ = _collect_ring(b, a, F, ref_face, span, face_alive, rings, 1, shared)
        if not _link_condition(a, b, F, shared, rings, n_a, n_b):
            stats[STAT_LINK_REFUSALS] += 1
            _requeue(queue, head, RETRY_FACTOR * cost_now, edge_key, version, a, b, tries, floor)
            continue
        # The first candidate position that passes the shape checks and the error bound. Written out here
        # rather than in a helper: a helper would bind a dozen more arrays per entry (see ``_decimate``).
        ok = False
        worst_quality = 1.0
        for candidate in range(4):
            cx, cy, cz = _candidate_position(candidate, x, y, z, V, a, b)
            ce = e
            if candidate > 0:
                # the optimum, refused already, may coincide with an end
                if (cx == x and cy == y and cz == z):
                    continue
                ce = max(_quadric_error(qsum, cx, cy, cz), 0.0)
                if ce > max_sq * (W[a] + W[b]):
                    continue
            failure, worst_quality = _fan_check(cx, cy, cz, a, b, V, F, ref_face, span, face_alive, rings, n_a,
                                                n_b, max_error, fan_ids, fan)
            ok = failure < 0
            if ok:
                x, y, z, e = cx, cy, cz, ce
                break
            stats[failure] += 1
        if not ok:
            stats[STAT_SHAPE_REFUSALS] += 1
            _requeue(queue, head, RETRY_FACTOR * cost_now, edge_key, version, a, b, tries, floor)
            continue
        if worst_quality < MIN_QUALITY and tries < MAX_TRIES:
            # postponed rather than refused: the cost grows as the quality falls, so that better shaped
            # collapses nearby go first; after MAX_TRIES the collapse is made as it is
            stats[STAT_QUALITY_POSTPONED] += 1
            penalised = (e + QUALITY_PENALTY * max_sq * (W[a] + W[b])) * (MIN_QUALITY / max(worst_quality, 1e-3))
            _requeue(queue, head, max(penalised, RETRY_FACTOR * cost_now), edge_key, version, a, b, tries, floor)
            continue
        stats[STAT_COLLAPSES] += 1
        ref_used = _collapse(a, b, x, y, z, shared, V, F, Q, W, face_alive, version, ref_face, span, ref_used)
        live -= 2
        err = np.sqrt(e / W[a])
        if err > worst:
            worst = err
        _requeue_around(a, b, rings, n_a, n_b, locked, Q, W, V, version, max_sq, queue, head, floor)
    stats[STAT_QUEUE_LEFT] = head[QUEUED]
    out_v, out_f, remap, out_q, out_w = _compact_mesh(V, F, Q, W, face_alive, live)
    return out_v, out_f, worst, stats, remap, out_q, out_w


def decimate(vertices, faces, target_faces: int, max_error: float):
    """Collapse edges of a closed two-manifold mesh down to a face count, within an error bound.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    target_faces : int
        Stop when this many faces remain (or no collapse fits the bound).
    max_error : float, mm
        Bound on the area-weighted RMS distance of a new vertex to the planes
        of the original faces it stands for.

    Returns
    -------
    vertices : (n', 3) float64, mm
    faces : (m', 3) int64
    worst_error : float, mm
        Largest such distance of any collapse made.

    Examples
    --------
    >>> import trimesh
    >>> sphere = trimesh.creation.icosphere(4)
    >>> v, f, err = decimate(sphere.vertices, sphere.faces, 500, 0.05)
    >>> len(f) <= 500 and err <= 0.05
    True
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if len(faces) >= SPLIT_FACES and len(faces) > 4 * target_faces and (os.cpu_count() or 1) > 1:
        v, f, worst, _ = _decimate_in_halves(vertices, faces, int(target_faces), float(max_error))
    else:
        none = np.zeros(len(vertices), np.bool_)
        v, f, worst, _, _, _, _ = _decimate(vertices.copy(), faces.copy(), int(target_faces), float(max_error),
                                            none, np.empty((0, 10)), np.empty(0))
    return v, f, float(worst)


def _decimate_in_halves(vertices, faces, target, max_error):
    """Decimate the two halves (split across the longest axis) on two threads, then the whole.

    Faces crossing the split stay as they are in the first phase, and their
    vertices are locked there; each half gets its share of the target. The
    second phase runs on the joined mesh, with every vertex's quadric carried
    over (or, for the locked ones, taken whole from the input), so the error
    bound still refers to the marching cubes surface.
    """
    axis = int(np.argmax([np.ptp(vertices[:, k]) for k in range(3)]))
    split = float(np.median(vertices[:, axis]))
    side = vertices[:, axis] >= split
    corner_side = [side[faces[:, c]] for c in range(3)]
    left = ~(corner_side[0] | corner_side[1] | corner_side[2])
    right = corner_side[0] & corner_side[1] & corner_side[2]
    seam = ~(left | right)
    locked = np.zeros(len(vertices), np.bool_)
    locked[faces[seam].ravel()] = True
    q_full, w_full = vertex_quadrics(vertices, faces)
    # each half's mesh and quadrics, which its decimation overwrites; the whole mesh's quadrics are kept
    # only at the seam, so that the input and one set of quadrics are what the two threads start from
    halves, inputs = [], []
    for sel in (left, right):
        in_half = np.zeros(len(vertices), bool)
        in_half[faces[sel].ravel()] = True
        used = np.flatnonzero(in_half)
        local_of = np.empty(len(vertices), np.int64)
        local_of[used] = np.arange(used.size)
        halves.append(used)
        inputs.append((vertices[used], local_of[faces[sel]], locked[used], q_full[used], w_full[used]))
    seam_vertices = np.flatnonzero(locked)
    seam_q, seam_w = q_full[seam_vertices], w_full[seam_vertices]
    del q_full, w_full, local_of
    share = target * 0.5 * (1.0 - seam.mean())

    def run(half):
        v, f, lock, q, w = inputs[half]
        inputs[half] = None
        return _decimate(v, f, max(int(share), 1), max_error, lock, q, w)

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(run, range(2)))
    parts_v, parts_q, parts_w, parts_f = [], [], [], []
    merged_of = -np.ones(len(vertices), np.int64)
    offset = 0
    for used, (v, f, _, _, remap, q, w) in zip(halves, results):
        kept_local = np.flatnonzero(remap >= 0)
        keep = ~locked[used[kept_local]]
        new_index = -np.ones(len(v), np.int64)
        new_index[remap[kept_local[keep]]] = offset + np.arange(keep.sum())
        offset += int(keep.sum())
        parts_v.append(v[remap[kept_local[keep]]])
        parts_q.append(q[remap[kept_local[keep]]])
        parts_w.append(w[remap[kept_local[keep]]])
        locked_out = remap[kept_local[~keep]]
        locked_global = used[kept_local[~keep]]
        parts_f.append((f, new_index, locked_out, locked_global))
    merged_of[seam_vertices] = offset + np.arange(seam_vertices.size)
    merged_v = np.concatenate(parts_v + [vertices[seam_vertices]])
    merged_q = np.concatenate(parts_q + [seam_q])
    merged_w = np.concatenate(parts_w + [seam_w])
    merged_f = [merged_of[faces[seam]]]
    for f, new_index, locked_out, locked_global in parts_f:
        new_index[locked_out] = merged_of[locked_global]
        merged_f.append(new_index[f])
    merged_f = np.concatenate(merged_f)
    none = np.zeros(len(merged_v), np.bool_)
    v, f, worst, stats, _, _, _ = _decimate(merged_v, merged_f, target, max_error, none, merged_q, merged_w)
    worst = max([worst] + [r[2] for r in results])
    stats = stats + results[0][3] + results[1][3]
    return v, f, worst, stats
