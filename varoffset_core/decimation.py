"""Quadric edge-collapse decimation with a bounded error, and bounded Laplacian smoothing.

Garland & Heckbert's quadric error metric ("Surface simplification using
quadric error metrics", SIGGRAPH 1997, doi:10.1145/258734.258849) with a
priority queue, area-weighted plane quadrics and three guards per collapse:

* topology: the link condition (the two end vertices share exactly the two
  opposite vertices of the edge's faces) and no vertex of valence below 3, so
  a closed two-manifold stays one;
* shape: no face around the edge turns by more than about 78° or degenerates,
  and where the new fan folds (two of its faces facing apart, as round the end
  of a slit) none of its faces crosses another or a face of the ring around it;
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

import numpy as np
from numba import njit

from .mesh_checks import triangles_cross

FLIP_COS = 0.2
MAX_VALENCE = 256


@njit(cache=True, inline="always")
def _quadric_error(q, x, y, z):
    return (q[0] * x * x + 2.0 * q[1] * x * y + 2.0 * q[2] * x * z + 2.0 * q[3] * x
            + q[4] * y * y + 2.0 * q[5] * y * z + 2.0 * q[6] * y
            + q[7] * z * z + 2.0 * q[8] * z + q[9])


@njit(cache=True)
def _placement(q, va, vb):
    """Position minimising the quadric near the edge, and its error."""
    a00, a01, a02, a11, a12, a22 = q[0], q[1], q[2], q[4], q[5], q[7]
    det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    scale = (a00 + a11 + a22) / 3.0
    mx = 0.5 * (va[0] + vb[0])
    my = 0.5 * (va[1] + vb[1])
    mz = 0.5 * (va[2] + vb[2])
    ex = va[0] - vb[0]
    ey = va[1] - vb[1]
    ez = va[2] - vb[2]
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
        if (x - mx) ** 2 + (y - my) ** 2 + (z - mz) ** 2 <= length2:
            e = _quadric_error(q, x, y, z)
            if e < best:
                best, best_x, best_y, best_z = e, x, y, z
    for t in (0.0, 1.0):
        x = vb[0] + t * ex
        y = vb[1] + t * ey
        z = vb[2] + t * ez
        e = _quadric_error(q, x, y, z)
        if e < best:
            best, best_x, best_y, best_z = e, x, y, z
    return best_x, best_y, best_z, max(best, 0.0)


@njit(cache=True)
def _heap_push(cost, ea, eb, sa, sb, size, c, a, b, va, vb):
    if size == cost.shape[0]:
        grow = cost.shape[0] * 2
        cost2 = np.empty(grow)
        ea2 = np.empty(grow, np.int64)
        eb2 = np.empty(grow, np.int64)
        sa2 = np.empty(grow, np.int64)
        sb2 = np.empty(grow, np.int64)
        cost2[:size] = cost[:size]
        ea2[:size] = ea[:size]
        eb2[:size] = eb[:size]
        sa2[:size] = sa[:size]
        sb2[:size] = sb[:size]
        cost, ea, eb, sa, sb = cost2, ea2, eb2, sa2, sb2
    i = size
    cost[i], ea[i], eb[i], sa[i], sb[i] = c, a, b, va, vb
    while i > 0:
        parent = (i - 1) // 2
        if cost[parent] <= cost[i]:
            break
        cost[i], cost[parent] = cost[parent], cost[i]
        ea[i], ea[parent] = ea[parent], ea[i]
        eb[i], eb[parent] = eb[parent], eb[i]
        sa[i], sa[parent] = sa[parent], sa[i]
        sb[i], sb[parent] = sb[parent], sb[i]
        i = parent
    return cost, ea, eb, sa, sb, size + 1


@njit(cache=True)
def _heap_pop(cost, ea, eb, sa, sb, size):
    top = (cost[0], ea[0], eb[0], sa[0], sb[0])
    size -= 1
    cost[0], ea[0], eb[0], sa[0], sb[0] = cost[size], ea[size], eb[size], sa[size], sb[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and cost[left + 1] < cost[left]:
            child = left + 1
        if cost[i] <= cost[child]:
            break
        cost[i], cost[child] = cost[child], cost[i]
        ea[i], ea[child] = ea[child], ea[i]
        eb[i], eb[child] = eb[child], eb[i]
        sa[i], sa[child] = sa[child], sa[i]
        sb[i], sb[child] = sb[child], sb[i]
        i = child
    return top, size


@njit(cache=True, inline="always")
def _face_normal(p0, p1, p2):
    ux, uy, uz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    vx, vy, vz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@njit(cache=True)
def _rebuild_refs(faces, face_alive, n_vertices, capacity):
    counts = np.zeros(n_vertices, np.int64)
    for f in range(faces.shape[0]):
        if face_alive[f]:
            for c in range(3):
                counts[faces[f, c]] += 1
    tstart = np.zeros(n_vertices, np.int64)
    total = 0
    for v in range(n_vertices):
        tstart[v] = total
        total += counts[v]
    ref_face = np.empty(max(capacity, 2 * total), np.int64)
    fill = tstart.copy()
    for f in range(faces.shape[0]):
        if face_alive[f]:
            for c in range(3):
                v = faces[f, c]
                ref_face[fill[v]] = f
                fill[v] += 1
    return ref_face, tstart, counts, total


@njit(cache=True)
def _decimate(vertices, faces, target, max_error):
    n = vertices.shape[0]
    m = faces.shape[0]
    V = vertices.copy()
    F = faces.copy()
    Q = np.zeros((n, 10))
    W = np.zeros(n)
    for f in range(m):
        nx, ny, nz = _face_normal(V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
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
    face_alive = np.ones(m, np.bool_)
    vertex_alive = np.ones(n, np.bool_)
    version = np.zeros(n, np.int64)
    ref_face, tstart, tcount, ref_used = _rebuild_refs(F, face_alive, n, 6 * m)

    cap = 2 * m + 16
    hc = np.empty(cap)
    ha = np.empty(cap, np.int64)
    hb = np.empty(cap, np.int64)
    hsa = np.empty(cap, np.int64)
    hsb = np.empty(cap, np.int64)
    size = 0
    qsum = np.empty(10)
    max_sq = max_error * max_error
    for f in range(m):
        for c in range(3):
            a = F[f, c]
            b = F[f, (c + 1) % 3]
            if a < b:
                for i in range(10):
                    qsum[i] = Q[a, i] + Q[b, i]
                x, y, z, e = _placement(qsum, V[a], V[b])
                if e <= max_sq * (W[a] + W[b]):
                    hc, ha, hb, hsa, hsb, size = _heap_push(hc, ha, hb, hsa, hsb, size, e, a, b, 0, 0)

    live = m
    worst = 0.0
    na = np.empty(MAX_VALENCE, np.int64)
    nb = np.empty(MAX_VALENCE, np.int64)
    shared = np.empty(MAX_VALENCE, np.int64)
    newp = np.empty(3)
    fan_ids = np.empty((MAX_VALENCE, 3), np.int64)
    fan_pts = np.empty((MAX_VALENCE, 3, 3))
    fan_n = np.empty((MAX_VALENCE, 3))
    ring_ids = np.empty(3, np.int64)
    ring_pts = np.empty((3, 3))
    while live > target and size > 0:
        top, size = _heap_pop(hc, ha, hb, hsa, hsb, size)
        a = top[1]
        b = top[2]
        if not vertex_alive[a] or not vertex_alive[b] or version[a] != top[3] or version[b] != top[4]:
            continue
        if tcount[a] + tcount[b] >= MAX_VALENCE:
            continue
        # neighbours of a and b, and the faces on the edge
        n_a = 0
        n_b = 0
        n_shared = 0
        for r in range(tstart[a], tstart[a] + tcount[a]):
            f = ref_face[r]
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
            continue
        for i in range(10):
            qsum[i] = Q[a, i] + Q[b, i]
        x, y, z, e = _placement(qsum, V[a], V[b])
        if e > max_sq * (W[a] + W[b]):
            continue
        newp[0], newp[1], newp[2] = x, y, z
        ok = True
        n_fan = 0
        folded = False
        for end in range(2):
            v = a if end == 0 else b
            other = b if end == 0 else a
            for r in range(tstart[v], tstart[v] + tcount[v]):
                f = ref_face[r]
                if F[f, 0] == other or F[f, 1] == other or F[f, 2] == other:
                    continue
                p0 = newp if F[f, 0] == v else V[F[f, 0]]
                p1 = newp if F[f, 1] == v else V[F[f, 1]]
                p2 = newp if F[f, 2] == v else V[F[f, 2]]
                ox, oy, oz = _face_normal(V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
                nx, ny, nz = _face_normal(p0, p1, p2)
                lo = np.sqrt(ox * ox + oy * oy + oz * oz)
                ln = np.sqrt(nx * nx + ny * ny + nz * nz)
                if ln <= 1e-12 * max(lo, 1e-300) or ln == 0.0 or lo == 0.0:
                    ok = False
                    break
                offset = (ox * (x - V[v, 0]) + oy * (y - V[v, 1]) + oz * (z - V[v, 2])) / lo
                if abs(offset) > max_error:
                    ok = False
                    break
                if (ox * nx + oy * ny + oz * nz) < FLIP_COS * lo * ln:
                    ok = False
                    break
                for c in range(3):
                    fan_ids[n_fan, c] = a if F[f, c] == b else F[f, c]
                fan_pts[n_fan, 0] = p0
                fan_pts[n_fan, 1] = p1
                fan_pts[n_fan, 2] = p2
                fan_n[n_fan, 0], fan_n[n_fan, 1], fan_n[n_fan, 2] = nx / ln, ny / ln, nz / ln
                for t in range(n_fan):
                    if fan_n[t, 0] * fan_n[n_fan, 0] + fan_n[t, 1] * fan_n[n_fan, 1] + fan_n[t, 2] * fan_n[n_fan, 2] < 0:
                        folded = True
                n_fan += 1
            if not ok:
                break
        if ok and folded:
            for s1 in range(n_fan):
                for s2 in range(s1 + 1, n_fan):
                    if triangles_cross(fan_pts[s1], fan_ids[s1], fan_pts[s2], fan_ids[s2]):
                        ok = False
                        break
                if not ok:
                    break
            # faces around the fan's rim vertices
            for s3 in range(n_a + n_b):
                if not ok:
                    break
                w = na[s3] if s3 < n_a else nb[s3 - n_a]
                if w == a or w == b:
                    continue
                for r in range(tstart[w], tstart[w] + tcount[w]):
                    g = ref_face[r]
                    if not face_alive[g]:
                        continue
                    touches = False
                    for c in range(3):
                        if F[g, c] == a or F[g, c] == b:
                            touches = True
                    if touches:
                        continue
                    for c in range(3):
                        ring_ids[c] = F[g, c]
                        ring_pts[c] = V[F[g, c]]
                    for s1 in range(n_fan):
                        if triangles_cross(fan_pts[s1], fan_ids[s1], ring_pts, ring_ids):
                            ok = False
                            break
                    if not ok:
                        break
        if not ok:
            continue
        # collapse b into a
        face_alive[shared[0]] = False
        face_alive[shared[1]] = False
        live -= 2
        if ref_used + tcount[a] + tcount[b] > ref_face.shape[0]:
            ref_face, tstart, tcount, ref_used = _rebuild_refs(F, face_alive, n, ref_face.shape[0])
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
            if v == a or v == b or not vertex_alive[v]:
                continue
            for i in range(10):
                qsum[i] = Q[a, i] + Q[v, i]
            px, py, pz, ev = _placement(qsum, V[a], V[v])
            if ev <= max_sq * (W[a] + W[v]):
                hc, ha, hb, hsa, hsb, size = _heap_push(hc, ha, hb, hsa, hsb, size, ev, min(a, v), max(a, v),
                                                        version[min(a, v)], version[max(a, v)])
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
    return out_v, out_f, worst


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
    v, f, worst = _decimate(np.ascontiguousarray(vertices, dtype=np.float64),
                            np.ascontiguousarray(faces, dtype=np.int64), int(target_faces), float(max_error))
    return v, f, float(worst)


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
