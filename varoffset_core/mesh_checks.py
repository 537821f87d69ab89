"""Final checks of an offset mesh: closed shells, orientation, genus, self-intersections, containment."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .bvh import build_bvh, closest_points, push_pair
from .mesh_edges import connected_components, edge_table, pseudonormals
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
    n_shells, face_shell = connected_components(m, a, b)
    tri = vertices[faces]
    # tetrahedra to a point near the mesh rather than to the world origin: the same volume for a closed
    # shell, with less cancellation far from the origin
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
    # V - E + F = 2 - 2g for a closed orientable shell
    euler = verts_per - edges_per + faces_per
    genus = ((2 - euler) // 2).astype(np.int64)
    closed = boundary == 0 and nonmanifold == 0 and misoriented == 0
    return ShellReport(int(n_shells), bool(closed), boundary, nonmanifold, misoriented, volumes, genus, face_shell)


@njit(cache=True, inline="always")
def corner_normal(ax, ay, az, bx, by, bz, cx, cy, cz):
    """(b − a) × (c − a): the normal of triangle abc times twice its area (corners as scalars)."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@njit(cache=True)
def _segment_crosses(px, py, pz, qx, qy, qz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Whether segment pq crosses the interior of triangle abc (all corners as scalars, mm).

    Touching (an end point within 1e-9 of the local length of the plane, or
    the crossing within that of the triangle's border) does not count.
    """
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    if nn == 0.0:
        return False
    dp = (nx * (px - ax) + ny * (py - ay) + nz * (pz - az)) / nn
    dq = (nx * (qx - ax) + ny * (qy - ay) + nz * (qz - az)) / nn
    length = max(np.sqrt(ux * ux + uy * uy + uz * uz), np.sqrt(vx * vx + vy * vy + vz * vz),
                 np.sqrt((qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2))
    tol = 1e-9 * length
    # an end on the plane is a touch (two faces meeting along an edge or at a vertex), not a crossing
    if abs(dp) <= tol or abs(dq) <= tol or (dp > 0.0) == (dq > 0.0):
        return False
    t = dp / (dp - dq)
    x = px + t * (qx - px)
    y = py + t * (qy - py)
    z = pz + t * (qz - pz)
    # barycentric coordinates of the crossing from the sub-triangles' signed areas along the normal
    inv = 1.0 / (nn * nn)
    b_x, b_y, b_z = bx - x, by - y, bz - z
    c_x, c_y, c_z = cx - x, cy - y, cz - z
    a_x, a_y, a_z = ax - x, ay - y, az - z
    wa = ((b_y * c_z - b_z * c_y) * nx + (b_z * c_x - b_x * c_z) * ny + (b_x * c_y - b_y * c_x) * nz) * inv
    wb = ((c_y * a_z - c_z * a_y) * nx + (c_z * a_x - c_x * a_z) * ny + (c_x * a_y - c_y * a_x) * nz) * inv
    wc = 1.0 - wa - wb
    return wa > 1e-9 and wb > 1e-9 and wc > 1e-9


@njit(cache=True, inline="always")
def _edge_crosses(ip, iq, j0, j1, j2, px, py, pz, qx, qy, qz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Edge (ip, iq) at p, q against triangle (j0, j1, j2) at a, b, c; an edge through a shared corner does not."""
    if ip == j0 or ip == j1 or ip == j2 or iq == j0 or iq == j1 or iq == j2:
        return False
    return _segment_crosses(px, py, pz, qx, qy, qz, ax, ay, az, bx, by, bz, cx, cy, cz)


@njit(cache=True)
def corners_cross(a0x, a0y, a0z, a1x, a1y, a1z, a2x, a2y, a2z, ia0, ia1, ia2,
                  b0x, b0y, b0z, b1x, b1y, b1z, b2x, b2y, b2z, ib0, ib1, ib2):
    """Whether two triangles of one mesh intersect improperly, corners given as scalars.

    Parameters
    ----------
    a0x ... a2z, b0x ... b2z : float, mm
        Corner positions of triangles a and b.
    ia0, ia1, ia2, ib0, ib1, ib2 : int
        Their corner vertex ids (shared ids mark shared corners).

    Returns
    -------
    bool
        An edge of one crosses the other (edges through a shared corner
        excepted), or, for two faces on one edge, they fold onto each other.

    Scalars rather than arrays, so that hot loops pass no row views. Compiled
    once and called (not inlined): its six edge tests would otherwise be copied
    into every caller, which multiplied the decimation kernel's compile time.
    """
    shared = 0
    for i in (ia0, ia1, ia2):
        if i == ib0:
            shared += 1
        if i == ib1:
            shared += 1
        if i == ib2:
            shared += 1
    # Faces on one edge cannot cross by an edge test (every edge touches the shared corners); they
    # overlap only when folded flat onto each other, normals opposite to within about 0.8°.
    if shared >= 2:
        ax, ay, az = corner_normal(a0x, a0y, a0z, a1x, a1y, a1z, a2x, a2y, a2z)
        bx, by, bz = corner_normal(b0x, b0y, b0z, b1x, b1y, b1z, b2x, b2y, b2z)
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        return la > 0 and lb > 0 and (ax * bx + ay * by + az * bz) < -0.9999 * la * lb
    # the bounding boxes first: most pairs a BVH hands over are apart
    if (max(a0x, a1x, a2x) < min(b0x, b1x, b2x) or max(b0x, b1x, b2x) < min(a0x, a1x, a2x)
            or max(a0y, a1y, a2y) < min(b0y, b1y, b2y) or max(b0y, b1y, b2y) < min(a0y, a1y, a2y)
            or max(a0z, a1z, a2z) < min(b0z, b1z, b2z) or max(b0z, b1z, b2z) < min(a0z, a1z, a2z)):
        return False
    return (_edge_crosses(ia0, ia1, ib0, ib1, ib2, a0x, a0y, a0z, a1x, a1y, a1z,
                          b0x, b0y, b0z, b1x, b1y, b1z, b2x, b2y, b2z)
            or _edge_crosses(ia1, ia2, ib0, ib1, ib2, a1x, a1y, a1z, a2x, a2y, a2z,
                             b0x, b0y, b0z, b1x, b1y, b1z, b2x, b2y, b2z)
            or _edge_crosses(ia2, ia0, ib0, ib1, ib2, a2x, a2y, a2z, a0x, a0y, a0z,
                             b0x, b0y, b0z, b1x, b1y, b1z, b2x, b2y, b2z)
            or _edge_crosses(ib0, ib1, ia0, ia1, ia2, b0x, b0y, b0z, b1x, b1y, b1z,
                             a0x, a0y, a0z, a1x, a1y, a1z, a2x, a2y, a2z)
            or _edge_crosses(ib1, ib2, ia0, ia1, ia2, b1x, b1y, b1z, b2x, b2y, b2z,
                             a0x, a0y, a0z, a1x, a1y, a1z, a2x, a2y, a2z)
            or _edge_crosses(ib2, ib0, ia0, ia1, ia2, b2x, b2y, b2z, b0x, b0y, b0z,
                             a0x, a0y, a0z, a1x, a1y, a1z, a2x, a2y, a2z))


@njit(cache=True, inline="always")
def faces_cross(V, F, f, g):
    """``corners_cross`` of faces f and g of the mesh (V (n, 3) mm, F (m, 3)), read in place."""
    a0, a1, a2 = F[f, 0], F[f, 1], F[f, 2]
    b0, b1, b2 = F[g, 0], F[g, 1], F[g, 2]
    return corners_cross(V[a0, 0], V[a0, 1], V[a0, 2], V[a1, 0], V[a1, 1], V[a1, 2], V[a2, 0], V[a2, 1], V[a2, 2],
                         a0, a1, a2,
                         V[b0, 0], V[b0, 1], V[b0, 2], V[b1, 0], V[b1, 1], V[b1, 2], V[b2, 0], V[b2, 1], V[b2, 2],
                         b0, b1, b2)


@njit(cache=True, parallel=True)
def _self_intersections(V, F, order, nmin, nmax, left, right, start, count):
    """Faces that cross another: each face's box is run down the BVH, every pair tested once (j > i)."""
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
                    # threads may write flagged[j] at once; they only ever write True
                    if faces_cross(V, F, i, j):
                        flagged[i] = True
                        flagged[j] = True
            else:
                stack, top = push_pair(stack, top, left[node], right[node])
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
