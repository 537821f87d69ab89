"""The edges of a triangle mesh, shared by the input checks, the pseudonormals and the shell report, and the
connected components of the graphs they define (faces joined by edges, vertices joined by closeness)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class EdgeTable(NamedTuple):
    """Undirected edges and how the faces use them.

    Attributes
    ----------
    edge_of_corner : (m, 3) int64
        Edge of each face side (corner c to corner c + 1).
    uses : (k,) int64
        Faces using each edge.
    forward_uses : (k,) int64
        Uses that run from the lower to the higher vertex index; an edge of a
        consistently wound two-manifold has ``uses == 2`` and ``forward_uses == 1``.
    """

    edge_of_corner: np.ndarray
    uses: np.ndarray
    forward_uses: np.ndarray

    @property
    def regular(self) -> np.ndarray:
        """(k,) bool: shared by exactly two faces, wound in opposite directions."""
        return (self.uses == 2) & (self.forward_uses == 1)


def edge_table(faces, n_vertices: int) -> EdgeTable:
    """Build the edge table of a mesh, in O(m log m) on one integer key per edge.

    Parameters
    ----------
    faces : (m, 3) int
    n_vertices : int

    Returns
    -------
    EdgeTable

    Examples
    --------
    >>> t = edge_table(np.array([[0, 1, 2], [2, 1, 3]]), 4)
    >>> t.uses.tolist(), t.regular.tolist()
    ([1, 1, 2, 1, 1], [False, False, True, False, False])
    """
    faces = np.asarray(faces, dtype=np.int64)
    start = faces.ravel()
    end = np.roll(faces, -1, axis=1).ravel()
    low = np.minimum(start, end)
    high = np.maximum(start, end)
    # one integer per undirected edge (high < n_vertices + 1), sorted once by np.unique
    key = low * (int(n_vertices) + 1) + high
    _, edge_id, uses = np.unique(key, return_inverse=True, return_counts=True)
    edge_id = edge_id.ravel()
    # the two faces of a consistently wound edge run along it in opposite directions: one of them forward
    forward = np.bincount(edge_id, weights=(start < end), minlength=uses.size).astype(np.int64)
    return EdgeTable(edge_id.reshape(faces.shape), uses.astype(np.int64), forward)


def connected_components(n_nodes: int, a, b) -> tuple[int, np.ndarray]:
    """Connected components of the undirected graph on ``n_nodes`` nodes with the edges (a[i], b[i]).

    Numbered as ``scipy.sparse.csgraph.connected_components`` numbers them, in the order of each
    component's smallest node; without scipy's import, which is a large share of a short run.

    Parameters
    ----------
    n_nodes : int
    a, b : (k,) int
        The ends of each edge, in [0, n_nodes); self-loops and repeated edges are allowed.

    Returns
    -------
    count : int
    labels : (n_nodes,) int64
        The component of each node, 0 to count - 1.

    Examples
    --------
    >>> count, labels = connected_components(5, np.array([3, 1]), np.array([4, 0]))
    >>> count, labels.tolist()
    (3, [0, 0, 1, 2, 2])
    """
    a = np.ascontiguousarray(a, dtype=np.int64).ravel()
    b = np.ascontiguousarray(b, dtype=np.int64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"the edges' ends differ in count ({a.size} and {b.size})")
    if a.size and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= n_nodes):
        raise ValueError(f"an edge ends outside the graph's {n_nodes} nodes")
    labels = np.empty(int(n_nodes), np.int64)
    count = _union_find_labels(a, b, labels)
    return int(count), labels


@njit(cache=True)
def _union_find_labels(a, b, labels):
    """Union-find over the edges, then one label per root in node order; returns the count.

    Every union hangs the larger root under the smaller, so each root is its component's smallest node
    and the scan in node order meets the components in the order scipy numbers them.
    """
    n = labels.shape[0]
    parent = np.arange(n)
    for e in range(a.shape[0]):
        x = a[e]
        while parent[x] != x:
            # path halving: every other node on the way points at its grandparent
            parent[x] = parent[parent[x]]
            x = parent[x]
        y = b[e]
        while parent[y] != y:
            parent[y] = parent[parent[y]]
            y = parent[y]
        if x < y:
            parent[y] = x
        elif y < x:
            parent[x] = y
    count = 0
    for v in range(n):
        root = v
        while parent[root] != root:
            root = parent[root]
        # a root precedes its component's other nodes, so its label is set before theirs are read
        if root == v:
            labels[v] = count
            count += 1
        else:
            labels[v] = labels[root]
    return count


class Pseudonormals(NamedTuple):
    """Angle-weighted pseudonormals (Bærentzen & Aanæs, IEEE TVCG 11(3), 2005).

    The side of a point relative to its closest feature's pseudonormal is its
    inside/outside on a closed, consistently wound two-manifold.

    Attributes
    ----------
    face : (m, 3) float64
        Unit face normals.
    edge : (m, 3, 3) float64
        ``edge[f, e]``: sum of the normals of the faces on side e (corner e to e + 1) of face f.
    vertex : (n, 3) float64
        Sum of incident face normals weighted by the face angle at the vertex.
    edge_irregular : (m, 3) bool
        Boundary, non-manifold or inconsistently wound sides.
    vertex_irregular : (n,) bool
        Vertices on such an edge.
    """

    face: np.ndarray
    edge: np.ndarray
    vertex: np.ndarray
    edge_irregular: np.ndarray
    vertex_irregular: np.ndarray

    def at(self, faces, face, feature):
        """Pseudonormal of closest features, and whether each is irregular.

        Parameters
        ----------
        faces : (m, 3) int
        face : (k,) int
            Closest triangle of each point.
        feature : (k,) int
            0 interior, 1-3 corner, 4-6 side (``bvh.closest_point_feature``).

        Returns
        -------
        normal : (k, 3) float64
        irregular : (k,) bool
        """
        face = np.asarray(face, dtype=np.int64)
        feature = np.asarray(feature)
        normal = self.face[face].copy()
        irregular = np.zeros(face.size, bool)
        on_vertex = (feature >= 1) & (feature <= 3)
        vid = np.asarray(faces)[face[on_vertex], feature[on_vertex].astype(np.int64) - 1]
        normal[on_vertex] = self.vertex[vid]
        irregular[on_vertex] = self.vertex_irregular[vid]
        on_edge = feature >= 4
        side = feature[on_edge].astype(np.int64) - 4
        normal[on_edge] = self.edge[face[on_edge], side]
        irregular[on_edge] = self.edge_irregular[face[on_edge], side]
        return normal, irregular


def _sum_rows_by_index(index, rows, count):
    """(count, 3): the sum of the ``rows`` (k, 3) that carry each index (k,), added in order as ``np.add.at``
    does, by one ``np.bincount`` per column (instead of ``np.add.at``'s slow unbuffered loop)."""
    return np.stack([np.bincount(index, weights=rows[:, c], minlength=count) for c in range(3)], axis=1)


def pseudonormals(vertices, faces, face_normals) -> Pseudonormals:
    """Face, edge and vertex pseudonormals of a mesh.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    face_normals : (m, 3) float
        Unit normals.

    Returns
    -------
    Pseudonormals
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    fn = np.asarray(face_normals, dtype=np.float64)
    m = faces.shape[0]
    edges = edge_table(faces, vertices.shape[0])
    edge_id = edges.edge_of_corner.ravel()
    # an edge's pseudonormal is the sum of its faces' normals, left unnormalised: only its sign against
    # an offset is read
    summed = _sum_rows_by_index(edge_id, np.repeat(fn, 3, axis=0), edges.uses.size)
    edge_normal = summed[edge_id].reshape(m, 3, 3)
    edge_irregular = (~edges.regular[edge_id]).reshape(m, 3)
    tri = vertices[faces]
    angles = np.empty((m, 3))
    for c in range(3):
        a = tri[:, (c + 1) % 3] - tri[:, c]
        b = tri[:, (c + 2) % 3] - tri[:, c]
        cosang = np.einsum("ij,ij->i", a, b) / np.maximum(
            np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        angles[:, c] = np.arccos(np.clip(cosang, -1.0, 1.0))
    vertex_normal = _sum_rows_by_index(faces.ravel(), (angles[:, :, None] * fn[:, None, :]).reshape(-1, 3),
                                       vertices.shape[0])
    vertex_irregular = np.zeros(vertices.shape[0], bool)
    vertex_irregular[faces.reshape(-1)[edge_irregular.reshape(-1)]] = True
    vertex_irregular[np.roll(faces, -1, axis=1).reshape(-1)[edge_irregular.reshape(-1)]] = True
    return Pseudonormals(fn, edge_normal, vertex_normal, edge_irregular, vertex_irregular)
