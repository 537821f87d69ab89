"""Final checks of an offset mesh: closed shells, orientation, genus, self-intersections, containment."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .bvh import build_bvh, closest_points
from .mesh_edges import edge_table, pseudonormals
from .winding_number import build_winding_tree, winding_numbers


class ShellReport(NamedTuple):
    """Topology of a triangle mesh.

    Attributes
    ----------
    shells : int
        Connected components by shared edges.
    closed : bool
        Every edge is used by exactly two faces, in opposite directions.
    boundary_edges, nonmanifold_edges, misoriented_edges : int
    volumes : (shells,) float64, mm³
        Signed volume of each shell (positive: outward).
    genus : (shells,) int64
        From the Euler characteristic of each closed shell.
    face_shell : (m,) int64
        Shell of each face.
    """

    shells: int
    closed: bool
    boundary_edges: int
    nonmanifold_edges: int
    misoriented_edges: int
    volumes: np.ndarray
    genus: np.ndarray
    face_shell: np.ndarray


def shell_report(vertices, faces) -> ShellReport:
    """Shells, closedness, orientation and genus of a mesh.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    ShellReport

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box((1, 1, 1))
    >>> r = shell_report(box.vertices, box.faces)
    >>> r.shells, r.closed, int(r.genus[0])
    (1, True, 0)
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    m = faces.shape[0]
    edges = edge_table(faces, vertices.shape[0])
    edge_id = edges.edge_of_corner.ravel()
    counts = edges.uses
    boundary = int((counts == 1).sum())
    nonmanifold = int((counts > 2).sum())
    misoriented = int(((counts == 2) & (edges.forward_uses != 1)).sum())
    face_of = np.repeat(np.arange(m), 3)
    order = np.argsort(edge_id, kind="stable")
    sorted_edges = edge_id[order]
    same = sorted_edges[1:] == sorted_edges[:-1]
    a = face_of[order][:-1][same]
    b = face_of[order][1:][same]
    graph = coo_matrix((np.ones(a.size), (a, b)), shape=(m, m))
    n_shells, face_shell = connected_components(graph, directed=False)
    tri = vertices[faces]
    ref = tri[:, 0].mean(axis=0) if m else np.zeros(3)
    signed = np.einsum("ij,ij->i", tri[:, 0] - ref, np.cross(tri[:, 1] - ref, tri[:, 2] - ref)) / 6.0
    volumes = np.bincount(face_shell, weights=signed, minlength=n_shells)
    faces_per = np.bincount(face_shell, minlength=n_shells)
    edge_shell = np.zeros(counts.size, np.int64)
    edge_shell[edge_id] = face_shell[face_of]
    edges_per = np.bincount(edge_shell, minlength=n_shells)
    vertex_shell = np.full(vertices.shape[0], -1, np.int64)
    vertex_shell[faces.ravel()] = face_shell[face_of]
    verts_per = np.bincount(vertex_shell[vertex_shell >= 0], minlength=n_shells)
    euler = verts_per - edges_per + faces_per
    genus = ((2 - euler) // 2).astype(np.int64)
    closed = boundary == 0 and nonmanifold == 0 and misoriented == 0
    return ShellReport(int(n_shells), bool(closed), boundary, nonmanifold, misoriented, volumes, genus, face_shell)


@njit(cache=True)
def _segment_crosses(p, q, a, b, c):
    """Whether segment pq crosses the interior of triangle abc.

    Touching (an end point within 1e-9 of the local length of the plane, or
    the crossing within that of the triangle's border) does not count.
    """
    ux, uy, uz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    vx, vy, vz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    if nn == 0.0:
        return False
    dp = (nx * (p[0] - a[0]) + ny * (p[1] - a[1]) + nz * (p[2] - a[2])) / nn
    dq = (nx * (q[0] - a[0]) + ny * (q[1] - a[1]) + nz * (q[2] - a[2])) / nn
    length = max(np.sqrt(ux * ux + uy * uy + uz * uz), np.sqrt(vx * vx + vy * vy + vz * vz),
                 np.sqrt((q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2))
    tol = 1e-9 * length
    if abs(dp) <= tol or abs(dq) <= tol or (dp > 0.0) == (dq > 0.0):
        return False
    t = dp / (dp - dq)
    x = p[0] + t * (q[0] - p[0])
    y = p[1] + t * (q[1] - p[1])
    z = p[2] + t * (q[2] - p[2])
    inv = 1.0 / (nn * nn)
    bx, by, bz = b[0] - x, b[1] - y, b[2] - z
    cx, cy, cz = c[0] - x, c[1] - y, c[2] - z
    ax, ay, az = a[0] - x, a[1] - y, a[2] - z
    wa = ((by * cz - bz * cy) * nx + (bz * cx - bx * cz) * ny + (bx * cy - by * cx) * nz) * inv
    wb = ((cy * az - cz * ay) * nx + (cz * ax - cx * az) * ny + (cx * ay - cy * ax) * nz) * inv
    wc = 1.0 - wa - wb
    return wa > 1e-9 and wb > 1e-9 and wc > 1e-9


@njit(cache=True, inline="always")
def _normal(p):
    ux, uy, uz = p[1, 0] - p[0, 0], p[1, 1] - p[0, 1], p[1, 2] - p[0, 2]
    vx, vy, vz = p[2, 0] - p[0, 0], p[2, 1] - p[0, 1], p[2, 2] - p[0, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@njit(cache=True)
def triangles_cross(pa, ia, pb, ib):
    """Whether two triangles of one mesh intersect improperly.

    Parameters
    ----------
    pa, pb : (3, 3) float64
        Corner positions.
    ia, ib : (3,) int64
        Corner vertex ids (shared ids mark shared corners).

    Returns
    -------
    bool
        An edge of one crosses the other (edges through a shared corner
        excepted), or, for two faces on one edge, they fold onto each other.
    """
    shared = 0
    for i in range(3):
        for j in range(3):
            if ia[i] == ib[j]:
                shared += 1
    if shared >= 2:
        ax, ay, az = _normal(pa)
        bx, by, bz = _normal(pb)
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        return la > 0 and lb > 0 and (ax * bx + ay * by + az * bz) < -0.9999 * la * lb
    for c in range(3):
        if (max(pa[0, c], pa[1, c], pa[2, c]) < min(pb[0, c], pb[1, c], pb[2, c])
                or max(pb[0, c], pb[1, c], pb[2, c]) < min(pa[0, c], pa[1, c], pa[2, c])):
            return False
    for e in range(3):
        p = ia[e]
        q = ia[(e + 1) % 3]
        if p == ib[0] or p == ib[1] or p == ib[2] or q == ib[0] or q == ib[1] or q == ib[2]:
            continue
        if _segment_crosses(pa[e], pa[(e + 1) % 3], pb[0], pb[1], pb[2]):
            return True
    for e in range(3):
        p = ib[e]
        q = ib[(e + 1) % 3]
        if p == ia[0] or p == ia[1] or p == ia[2] or q == ia[0] or q == ia[1] or q == ia[2]:
            continue
        if _segment_crosses(pb[e], pb[(e + 1) % 3], pa[0], pa[1], pa[2]):
            return True
    return False


@njit(cache=True)
def _pair_intersects(V, fa, fb):
    pa = np.empty((3, 3))
    pb = np.empty((3, 3))
    for c in range(3):
        pa[c] = V[fa[c]]
        pb[c] = V[fb[c]]
    return triangles_cross(pa, fa, pb, fb)


@njit(cache=True, parallel=True)
def _self_intersections(V, F, order, nmin, nmax, left, right, start, count):
    m = F.shape[0]
    flagged = np.zeros(m, np.bool_)
    for i in prange(m):
        fa = F[i]
        lo = np.empty(3)
        hi = np.empty(3)
        for a in range(3):
            lo[a] = min(V[fa[0], a], V[fa[1], a], V[fa[2], a])
            hi[a] = max(V[fa[0], a], V[fa[1], a], V[fa[2], a])
        stack = np.empty(64, np.int64)
        top = 1
        stack[0] = 0
        while top > 0:
            top -= 1
            node = stack[top]
            if (nmin[node, 0] > hi[0] or nmin[node, 1] > hi[1] or nmin[node, 2] > hi[2]
                    or nmax[node, 0] < lo[0] or nmax[node, 1] < lo[1] or nmax[node, 2] < lo[2]):
                continue
            if left[node] < 0:
                for p in range(start[node], start[node] + count[node]):
                    j = order[p]
                    if j <= i:
                        continue
                    if _pair_intersects(V, fa, F[j]):
                        flagged[i] = True
                        flagged[j] = True
            else:
                if top + 2 > stack.shape[0]:
                    grown = np.empty(stack.shape[0] * 2, np.int64)
                    grown[:top] = stack[:top]
                    stack = grown
                stack[top] = left[node]
                stack[top + 1] = right[node]
                top += 2
    return flagged


def self_intersecting_faces(vertices, faces) -> np.ndarray:
    """Faces that cross another face of the same mesh.

    Two faces intersect when an edge of one properly crosses the other (edges
    through a shared vertex excepted), or when two faces on one edge fold onto
    each other.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (m,) bool
    """
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    if F.shape[0] == 0:
        return np.zeros(0, bool)
    bvh = build_bvh(V[F])
    return _self_intersections(V, F, bvh.order, bvh.node_min, bvh.node_max, bvh.node_left, bvh.node_right,
                               bvh.node_start, bvh.node_count)


def inside_fraction(vertices, faces, points) -> tuple:
    """Which points lie inside a closed mesh.

    On a closed, consistently wound two-manifold the side of the closest
    feature's pseudonormal decides (exact, and cheap far from the surface); on
    any other mesh the generalized winding number does (``|w| >= 0.5``).

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    points : (p, 3) float, mm

    Returns
    -------
    fraction : float
        Share of points inside.
    inside : (p,) bool
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = vertices[faces]
    if edge_table(faces, len(vertices)).regular.all():
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        pn = pseudonormals(vertices, faces, normals)
        bvh = build_bvh(tri)
        _, face, closest, feature = closest_points(bvh, points, return_feature=True)
        normal, _ = pn.at(faces, face, feature)
        inside = np.einsum("ij,ij->i", points - closest, normal) < 0
    else:
        inside = np.abs(winding_numbers(build_winding_tree(tri), points)) >= 0.5
    return float(inside.mean()) if inside.size else 1.0, inside
