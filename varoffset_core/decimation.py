"""Quadric edge-collapse decimation with a bounded error, and bounded Laplacian smoothing.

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
A collapse refused for its shape goes back into the queue at four times its
cost, up to three times, so that refusals among the irregular triangles of
marching cubes are tried again once neighbouring collapses have changed them.

* error: the area-weighted RMS distance from the new vertex to the planes of
  all original faces merged into it stays below ``max_error`` (mm), and so
  does its distance to the plane of every face around the edge now (the RMS
  alone lets a vertex slide off small, sharply turned faces such as the end
  of a slit).

The libraries on PyPI do not offer this combination: fast-simplification
(Fast-Quadric-Mesh-Simplification) has neither an error bound nor the link
condition, MeshLab's filter is not to be imported by the core, and Open3D's
does not keep a manifold manifold. Slit walls lie half a voxel apart; with the
error below a quarter voxel they never fold through each other.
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
QUEUE_MARGIN = 2 * MAX_VALENCE + 8
SPLIT_FACES = 200_000
LAST_STATS: dict = {}


@njit(cache=True, inline="always")
def _quadric_error(q, x, y, z):
    return (q[0] * x * x + 2.0 * q[1] * x * y + 2.0 * q[2] * x * z + 2.0 * q[3] * x
            + q[4] * y * y + 2.0 * q[5] * y * z + 2.0 * q[6] * y
            + q[7] * z * z + 2.0 * q[8] * z + q[9])


@njit(cache=True, inline="always")
def _placement(q, V, a, b):
    """Position minimising the quadric ``q`` (10,) near the edge (a, b) of ``V`` (n, 3), and its error."""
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
        if (x - mx) ** 2 + (y - my) ** 2 + (z - mz) ** 2 <= 0.25 * length2:
            e = _quadric_error(q, x, y, z)
            if e < best:
                best, best_x, best_y, best_z = e, x, y, z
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
    """Bucket of a cost: 1/8-octave bins of log2(cost), bin 0 for costs at or below ``floor``."""
    if c <= floor:
        return 0
    k = int((np.log2(c) - np.log2(floor)) * BUCKETS_PER_OCTAVE) + 1
    return min(k, N_BUCKETS - 1)


@njit(cache=True, inline="always")
def _entry_current(k, t, vertex_alive, version):
    """Whether queue entry (key k, tag t) still stands for a live edge at its current versions."""
    lo = k >> 32
    hi = k & 0xFFFFFFFF
    return vertex_alive[lo] and vertex_alive[hi] and (t >> 2) == version[lo] + version[hi]


KEY, TAG, NEXT, FREE = 0, 1, 2, 3
USED, FREE_TOP, LOWEST, QUEUED = N_BUCKETS, N_BUCKETS + 1, N_BUCKETS + 2, N_BUCKETS + 3


@njit(cache=True)
def _new_queue(capacity):
    """An empty bucket queue: ``queue`` (4, capacity) int64 and ``head`` (N_BUCKETS + 4,) int64.

    ``queue`` holds per entry its edge key, tag, next entry in its bucket and
    next free entry (rows KEY, TAG, NEXT, FREE); ``head`` the first entry of
    every bucket, then the entries used, the top of the free list, the lowest
    non-empty bucket and the entries queued (at USED, FREE_TOP, LOWEST,
    QUEUED). Two arrays instead of six, because numba counts references to
    every array argument of every helper call in the collapse loop.
    """
    head = -np.ones(N_BUCKETS + 4, np.int64)
    head[USED], head[FREE_TOP], head[LOWEST], head[QUEUED] = 0, -1, N_BUCKETS, 0
    return np.empty((4, capacity), np.int64), head


@njit(cache=True)
def _compact_queue(queue, head, vertex_alive, version):
    """Drop the stale entries of the queue in place (those of dead vertices or out-of-date versions).

    Every edge has at most one entry that is not stale, so with room for three entries per face
    the queue never needs to grow; its arrays are never replaced, which keeps the hot loop free of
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
            if _entry_current(k, queue[TAG, slot], vertex_alive, version):
                keep_key[n_keep] = k
                keep_tag[n_keep] = queue[TAG, slot]
                keep_bucket[n_keep] = bucket
                n_keep += 1
            slot = queue[NEXT, slot]
        head[bucket] = -1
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
def _edge_tag(version, lo, hi, tries):
    return ((version[lo] + version[hi]) << 2) | tries


@njit(cache=True, inline="always")
def _push_edge(Q, W, V, version, max_sq, edge_q, queue, head, floor, u, v):
    """Queue the collapse of edge (u, v) if its quadric error is within the bound (``edge_q``: (10,) scratch)."""
    for i in range(10):
        edge_q[i] = Q[u, i] + Q[v, i]
    x, y, z, e = _placement(edge_q, V, u, v)
    if e <= max_sq * (W[u] + W[v]):
        lo = min(u, v)
        hi = max(u, v)
        _queue_push(queue, head, e, (lo << 32) | hi, _edge_tag(version, lo, hi, 0), floor)


@njit(cache=True, inline="always")
def _face_normal(V, F, f):
    """Cross product of face f's edges (twice its area, along its normal), read from V and F in place."""
    i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
    return corner_normal(V[i0, 0], V[i0, 1], V[i0, 2], V[i1, 0], V[i1, 1], V[i1, 2], V[i2, 0], V[i2, 1], V[i2, 2])


@njit(cache=True)
def _rebuild_refs(faces, face_alive, ref_face, tstart, tcount):
    """Write the live faces around each vertex into ``ref_face`` (vertex v's at tstart[v], tcount[v] of them).

    In place, so that the arrays of the collapse loop are never replaced; returns the entries used.
    """
    tcount[:] = 0
    for f in range(faces.shape[0]):
        if face_alive[f]:
            for c in range(3):
                tcount[faces[f, c]] += 1
    total = 0
    for v in range(tstart.shape[0]):
        tstart[v] = total
        total += tcount[v]
        tcount[v] = 0
    for f in range(faces.shape[0]):
        if face_alive[f]:
            for c in range(3):
                v = faces[f, c]
                ref_face[tstart[v] + tcount[v]] = f
                tcount[v] += 1
    return total


@njit(cache=True, inline="always")
def _moved(idx, v, x, y, z, px, py, pz):
    """Corner ``idx`` at (px, py, pz) after vertex v moves to (x, y, z)."""
    if idx == v:
        return x, y, z
    return px, py, pz


@njit(cache=True, inline="always")
def _tri_quality(ax, ay, az, bx, by, bz, cx, cy, cz, twice_area):
    l2 = ((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2 + (bx - cx) ** 2 + (by - cy) ** 2 + (bz - cz) ** 2
          + (cx - ax) ** 2 + (cy - ay) ** 2 + (cz - az) ** 2)
    return 3.4641016151377544 * twice_area / l2 if l2 > 0.0 else 0.0


@njit(cache=True, inline="always")
def _fan_faces_cross(P, I, s, t):
    """Whether new fan faces s and t (corners ``P`` (k, 3, 3) mm, ids ``I`` (k, 3)) cross."""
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
def _fan_check(x, y, z, a, b, V, F, ref_face, tstart, tcount, face_alive, na, n_a, nb, n_b, max_error,
               fan_ids, fan_pts, fan_n, stats):
    """Shape checks of moving a and b to (x, y, z): returns (ok, worst new quality)."""
    n_fan = 0
    folded = False
    worst_quality = 1.0
    avg_x, avg_y, avg_z = 0.0, 0.0, 0.0
    for end in range(2):
        v = a if end == 0 else b
        for r in range(tstart[v], tstart[v] + tcount[v]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            ox, oy, oz = _face_normal(V, F, f)
            avg_x += ox
            avg_y += oy
            avg_z += oz
    avg_len = np.sqrt(avg_x * avg_x + avg_y * avg_y + avg_z * avg_z)
    for end in range(2):
        v = a if end == 0 else b
        other = b if end == 0 else a
        for r in range(tstart[v], tstart[v] + tcount[v]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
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
                stats[6] += 1
                return False, worst_quality
            offset = (ox * (x - V[v, 0]) + oy * (y - V[v, 1]) + oz * (z - V[v, 2])) / lo
            if abs(offset) > OFF_PLANE_FACTOR * max_error:
                stats[7] += 1
                return False, worst_quality
            old_quality = _tri_quality(q0x, q0y, q0z, q1x, q1y, q1z, q2x, q2y, q2z, lo)
            if old_quality < SLIVER_QUALITY:
                reference = (avg_x * nx + avg_y * ny + avg_z * nz) < FLIP_COS * avg_len * ln
            else:
                reference = (ox * nx + oy * ny + oz * nz) < FLIP_COS * lo * ln
            if reference:
                stats[8] += 1
                return False, worst_quality
            new_quality = _tri_quality(p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z, ln)
            if new_quality < DEGENERATE_QUALITY:
                stats[6] += 1
                return False, worst_quality
            if new_quality < worst_quality and new_quality < old_quality:
                worst_quality = new_quality
            fan_ids[n_fan, 0] = a if i0 == b else i0
            fan_ids[n_fan, 1] = a if i1 == b else i1
            fan_ids[n_fan, 2] = a if i2 == b else i2
            fan_pts[n_fan, 0, 0], fan_pts[n_fan, 0, 1], fan_pts[n_fan, 0, 2] = p0x, p0y, p0z
            fan_pts[n_fan, 1, 0], fan_pts[n_fan, 1, 1], fan_pts[n_fan, 1, 2] = p1x, p1y, p1z
            fan_pts[n_fan, 2, 0], fan_pts[n_fan, 2, 1], fan_pts[n_fan, 2, 2] = p2x, p2y, p2z
            nx /= ln
            ny /= ln
            nz /= ln
            fan_n[n_fan, 0], fan_n[n_fan, 1], fan_n[n_fan, 2] = nx, ny, nz
            if not folded:
                for t in range(n_fan):
                    if fan_n[t, 0] * nx + fan_n[t, 1] * ny + fan_n[t, 2] * nz < FOLD_COS:
                        folded = True
                        break
            n_fan += 1
    if not folded:
        return True, worst_quality
    for s1 in range(n_fan):
        for s2 in range(s1 + 1, n_fan):
            if _fan_faces_cross(fan_pts, fan_ids, s1, s2):
                stats[9] += 1
                return False, worst_quality
    for s3 in range(n_a + n_b):
        w = na[s3] if s3 < n_a else nb[s3 - n_a]
        if w == a or w == b:
            continue
        for r in range(tstart[w], tstart[w] + tcount[w]):
            g = ref_face[r]
            if not face_alive[g]:
                continue
            g0, g1, g2 = F[g, 0], F[g, 1], F[g, 2]
            if g0 == a or g0 == b or g1 == a or g1 == b or g2 == a or g2 == b:
                continue
            for s1 in range(n_fan):
                if _fan_face_crosses(fan_pts, fan_ids, s1, V, g0, g1, g2):
                    stats[9] += 1
                    return False, worst_quality
    return True, worst_quality


@njit(cache=True, nogil=True)
def vertex_quadrics(V, F):
    """Area-weighted plane quadrics summed at each vertex: Q (n, 10) and the area sums W (n,)."""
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


@njit(cache=True, nogil=True)
def _decimate(vertices, faces, target, max_error, locked, Q_given, W_given):
    n = vertices.shape[0]
    m = faces.shape[0]
    V = vertices.copy()
    F = faces.copy()
    if Q_given.shape[0] == n:
        Q = Q_given.copy()
        W = W_given.copy()
    else:
        Q, W = vertex_quadrics(V, F)
    face_alive = np.ones(m, np.bool_)
    vertex_alive = np.ones(n, np.bool_)
    version = np.zeros(n, np.int64)
    ref_face = np.empty(6 * m, np.int64)
    tstart = np.empty(n, np.int64)
    tcount = np.empty(n, np.int64)
    ref_used = _rebuild_refs(F, face_alive, ref_face, tstart, tcount)

    cap = 3 * m + QUEUE_MARGIN
    queue, head = _new_queue(cap)
    total_area = W.sum() / 3.0
    floor = 1e-12 * max_error * max_error * max(total_area, 1e-300) / max(m, 1)
    qsum = np.empty(10)
    edge_q = np.empty(10)
    max_sq = max_error * max_error
    for f in range(m):
        for c in range(3):
            a = F[f, c]
            b = F[f, (c + 1) % 3]
            if a < b and not locked[a] and not locked[b]:
                _push_edge(Q, W, V, version, max_sq, edge_q, queue, head, floor, a, b)

    live = m
    worst = 0.0
    stats = np.zeros(10, np.int64)
    na = np.empty(MAX_VALENCE, np.int64)
    nb = np.empty(MAX_VALENCE, np.int64)
    shared = np.empty(MAX_VALENCE, np.int64)
    fan_ids = np.empty((MAX_VALENCE, 3), np.int64)
    fan_pts = np.empty((MAX_VALENCE, 3, 3))
    fan_n = np.empty((MAX_VALENCE, 3))
    while live > target:
        if head[USED] + QUEUE_MARGIN > cap:
            _compact_queue(queue, head, vertex_alive, version)
            if head[USED] + QUEUE_MARGIN > cap:
                break
        edge_key, edge_tag = _queue_pop(queue, head)
        if edge_key < 0:
            break
        stats[0] += 1
        a = edge_key >> 32
        b = edge_key & 0xFFFFFFFF
        tries = edge_tag & 3
        if not _entry_current(edge_key, edge_tag, vertex_alive, version):
            continue
        for i in range(10):
            qsum[i] = Q[a, i] + Q[b, i]
        x, y, z, e = _placement(qsum, V, a, b)
        if e > max_sq * (W[a] + W[b]):
            continue
        cost_now = max(e, 2.0 * floor)
        if tcount[a] + tcount[b] >= MAX_VALENCE:
            continue
        # neighbours of a and b, and the faces on the edge
        n_a = 0
        n_b = 0
        n_shared = 0
        for r in range(tstart[a], tstart[a] + tcount[a]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            has_b = F[f, 0] == b or F[f, 1] == b or F[f, 2] == b
            if has_b:
                shared[n_shared] = f
                n_shared += 1
            for c in range(3):
                v = F[f, c]
                if v != a:
                    seen = False
                    for t in range(n_a):
                        if na[t] == v:
                            seen = True
                            break
                    if not seen:
                        na[n_a] = v
                        n_a += 1
        if n_shared != 2:
            continue
        for r in range(tstart[b], tstart[b] + tcount[b]):
            f = ref_face[r]
            if not face_alive[f]:
                continue
            for c in range(3):
                v = F[f, c]
                if v != b:
                    seen = False
                    for t in range(n_b):
                        if nb[t] == v:
                            seen = True
                            break
                    if not seen:
                        nb[n_b] = v
                        n_b += 1
        opposite0 = F[shared[0], 0] + F[shared[0], 1] + F[shared[0], 2] - a - b
        opposite1 = F[shared[1], 0] + F[shared[1], 1] + F[shared[1], 2] - a - b
        common = 0
        link_ok = True
        for s in range(n_a):
            v = na[s]
            if v == b:
                continue
            for t in range(n_b):
                if nb[t] == v:
                    common += 1
                    if v != opposite0 and v != opposite1:
                        link_ok = False
                    break
        if not link_ok or common != 2 or n_a + n_b - 4 < 3:
            stats[2] += 1
            if tries < MAX_TRIES:
                _queue_push(queue, head, RETRY_FACTOR * cost_now, edge_key,
                            _edge_tag(version, a, b, tries + 1), floor)
            continue
        ok = False
        worst_quality = 1.0
        for candidate in range(4):
            if candidate == 0:
                cx, cy, cz, ce = x, y, z, e
            elif candidate == 1:
                cx, cy, cz = V[a, 0], V[a, 1], V[a, 2]
            elif candidate == 2:
                cx, cy, cz = V[b, 0], V[b, 1], V[b, 2]
            else:
                cx, cy, cz = 0.5 * (V[a, 0] + V[b, 0]), 0.5 * (V[a, 1] + V[b, 1]), 0.5 * (V[a, 2] + V[b, 2])
            if candidate > 0:
                if (cx == x and cy == y and cz == z):
                    continue
                ce = max(_quadric_error(qsum, cx, cy, cz), 0.0)
                if ce > max_sq * (W[a] + W[b]):
                    continue
            ok, worst_quality = _fan_check(cx, cy, cz, a, b, V, F, ref_face, tstart, tcount, face_alive, na, n_a,
                                           nb, n_b, max_error, fan_ids, fan_pts, fan_n, stats)
            if ok:
                x, y, z, e = cx, cy, cz, ce
                break
        if not ok:
            stats[3] += 1
            if tries < MAX_TRIES:
                _queue_push(queue, head, RETRY_FACTOR * cost_now, edge_key,
                            _edge_tag(version, a, b, tries + 1), floor)
            continue
        if worst_quality < MIN_QUALITY and tries < MAX_TRIES:
            stats[4] += 1
            penalised = (e + QUALITY_PENALTY * max_sq * (W[a] + W[b])) * (MIN_QUALITY / max(worst_quality, 1e-3))
            _queue_push(queue, head, max(penalised, RETRY_FACTOR * cost_now), edge_key,
                        _edge_tag(version, a, b, tries + 1), floor)
            continue
        stats[1] += 1
        # collapse b into a
        face_alive[shared[0]] = False
        face_alive[shared[1]] = False
        live -= 2
        if ref_used + tcount[a] + tcount[b] > ref_face.shape[0]:
            ref_used = _rebuild_refs(F, face_alive, ref_face, tstart, tcount)
        start = ref_used
        for end in range(2):
            v = a if end == 0 else b
            for r in range(tstart[v], tstart[v] + tcount[v]):
                f = ref_face[r]
                if not face_alive[f]:
                    continue
                for c in range(3):
                    if F[f, c] == b:
                        F[f, c] = a
                ref_face[ref_used] = f
                ref_used += 1
        tstart[a] = start
        tcount[a] = ref_used - start
        tcount[b] = 0
        V[a, 0], V[a, 1], V[a, 2] = x, y, z
        for i in range(10):
            Q[a, i] = qsum[i]
        W[a] += W[b]
        vertex_alive[b] = False
        version[a] += 1
        version[b] += 1
        err = np.sqrt(e / W[a])
        if err > worst:
            worst = err
        for s in range(n_a + n_b):
            v = na[s] if s < n_a else nb[s - n_a]
            if v == a or v == b or not vertex_alive[v] or locked[v]:
                continue
            _push_edge(Q, W, V, version, max_sq, edge_q, queue, head, floor, a, v)
    # compact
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
    stats[5] = head[QUEUED]
    out_q = np.empty((count, 10))
    out_w = np.empty(count)
    for v in range(n):
        if remap[v] >= 0:
            out_q[remap[v]] = Q[v]
            out_w[remap[v]] = W[v]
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
        v, f, worst, stats = _decimate_in_halves(vertices, faces, int(target_faces), float(max_error))
    else:
        none = np.zeros(len(vertices), np.bool_)
        v, f, worst, stats, _, _, _ = _decimate(vertices, faces, int(target_faces), float(max_error), none,
                                                np.empty((0, 10)), np.empty(0))
    LAST_STATS.clear()
    LAST_STATS.update(dict(zip(("pops", "collapses", "link_refusals", "shape_refusals", "quality_postponed",
                                "queue_left", "degenerate", "off_plane", "flipped", "crossing"),
                               (int(x) for x in stats))))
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
    halves = []
    for sel in (left, right):
        in_half = np.zeros(len(vertices), bool)
        in_half[faces[sel].ravel()] = True
        used = np.flatnonzero(in_half)
        local_of = np.empty(len(vertices), np.int64)
        local_of[used] = np.arange(used.size)
        halves.append((used, local_of[faces[sel]]))
    share = target * 0.5 * (1.0 - seam.mean())

    def run(half):
        used, local = half
        return _decimate(vertices[used], local, max(int(share), 1), max_error, locked[used],
                         q_full[used], w_full[used])

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(run, halves))
    parts_v, parts_q, parts_w, parts_f = [], [], [], []
    merged_of = -np.ones(len(vertices), np.int64)
    offset = 0
    for (used, _), (v, f, _, _, remap, q, w) in zip(halves, results):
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
    seam_vertices = np.flatnonzero(locked)
    merged_of[seam_vertices] = offset + np.arange(seam_vertices.size)
    merged_v = np.concatenate(parts_v + [vertices[seam_vertices]])
    merged_q = np.concatenate(parts_q + [q_full[seam_vertices]])
    merged_w = np.concatenate(parts_w + [w_full[seam_vertices]])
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


@njit(cache=True)
def _smooth(vertices, faces, iterations, max_displacement):
    n = vertices.shape[0]
    original = vertices.copy()
    V = vertices.copy()
    acc = np.zeros((n, 3))
    cnt = np.zeros(n)
    limit2 = max_displacement * max_displacement
    for _ in range(iterations):
        acc[:] = 0.0
        cnt[:] = 0.0
        for f in range(faces.shape[0]):
            for c in range(3):
                a = faces[f, c]
                b = faces[f, (c + 1) % 3]
                for k in range(3):
                    acc[a, k] += V[b, k]
                    acc[b, k] += V[a, k]
                cnt[a] += 1.0
                cnt[b] += 1.0
        for v in range(n):
            if cnt[v] == 0.0:
                continue
            px = acc[v, 0] / cnt[v]
            py = acc[v, 1] / cnt[v]
            pz = acc[v, 2] / cnt[v]
            dx = px - original[v, 0]
            dy = py - original[v, 1]
            dz = pz - original[v, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > limit2:
                s = np.sqrt(limit2 / d2)
                dx *= s
                dy *= s
                dz *= s
            V[v, 0] = original[v, 0] + dx
            V[v, 1] = original[v, 1] + dy
            V[v, 2] = original[v, 2] + dz
    return V


def laplacian_smooth(vertices, faces, iterations: int, max_displacement: float):
    """Uniform Laplacian smoothing with every vertex kept within a distance of where it started.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    iterations : int
    max_displacement : float, mm

    Returns
    -------
    (n, 3) float64, mm
    """
    if iterations <= 0:
        return np.asarray(vertices, dtype=np.float64).copy()
    return _smooth(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int64),
                   int(iterations), float(max_displacement))
