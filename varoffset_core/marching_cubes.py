"""Lewiner's marching cubes (scikit-image's ``marching_cubes``) on all cores.

Nearly every cell of an offset field has a sign pattern whose surface Lewiner's method (Lewiner et al.,
"Efficient implementation of marching cubes' cases with topological guarantees", JGT 8(2), 2003) takes
straight from a table: his cases 1, 2, 5, 8, 9, 11 and 14. Those cells are triangulated here, in two
parallel passes over the grid's x planes, from his tables as scikit-image ships them: one pass counts the
cut edges and the triangles of every row of nodes, the other writes vertices and faces at offsets from
those counts. A vertex belongs to the node at the lower end of its edge and is numbered by node row, then
node along the row, then the edge's axis, so the output does not depend on the number of threads. The
few cells where his method tests the values (an ambiguous face, or two inside corners meeting through the
cell: his cases 3, 4, 6, 7, 10, 12 and 13) are handed one by one to scikit-image's own marching cubes,
whose decisions depend on the cell's eight values only. So the surface is scikit-image's, triangle for
triangle, with vertices in another order.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

CORNER_OFFSETS = np.array([(c & 1, (c >> 1) & 1, (c >> 2) & 1) for c in range(8)], np.int64)
"""(8, 3): corner ``c`` of a cell sits at ``(c & 1, c >> 1 & 1, c >> 2 & 1)`` from its lowest node."""


def _cube_edges():
    """(12, 2) corner pairs (lower corner first) and (12,) their axes: the x edges, then y, then z."""
    pairs, axes = [], []
    for axis in range(3):
        for lo in range(8):
            if not lo >> axis & 1:
                pairs.append((lo, lo | 1 << axis))
                axes.append(axis)
    return np.array(pairs, np.int64), np.array(axes, np.int64)


EDGE_CORNERS, EDGE_AXIS = _cube_edges()


def _cube_faces():
    """(6, 4) corners of each face, counter-clockwise seen from outside the cube."""
    faces = []
    for axis in range(3):
        for side in (0, 1):
            corners = [c for c in range(8) if (c >> axis & 1) == side]
            outward = np.zeros(3)
            outward[axis] = 1.0 if side else -1.0
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(outward, u)
            rel = CORNER_OFFSETS[corners] - 0.5
            angle = np.arctan2(rel @ v, rel @ u)
            faces.append([corners[i] for i in np.argsort(angle)])
    return np.array(faces, np.int64)


CUBE_FACES = _cube_faces()


_EDGE_INDEX = {(int(a), int(b)): e for e, (a, b) in enumerate(EDGE_CORNERS)}


def _edge_of(a: int, b: int) -> int:
    """The cell edge between corners ``a`` and ``b``."""
    return _EDGE_INDEX[(min(a, b), max(a, b))]


def _case_loops(case: int) -> list:
    """Loops of cut edges for one sign pattern (bit ``c`` set: corner ``c`` inside), each loop a list of edges.

    On every face, walking its corners counter-clockwise seen from outside, each run of inside corners
    is cut off by a segment from the edge entering the run to the edge leaving it. A cut edge lies on two
    faces, which walk it in opposite directions, so it starts one segment and ends another: the segments
    join into closed loops, wound counter-clockwise seen from the outside region. Used to check and orient
    Lewiner's tilings.
    """
    inside = [bool(case >> c & 1) for c in range(8)]
    following = {}
    for corners in CUBE_FACES:
        for r in range(4):
            before, first = corners[r - 1], corners[r]
            if inside[first] and not inside[before]:
                last = r
                while inside[corners[(last + 1) % 4]]:
                    last += 1
                start = _edge_of(before, first)
                following[start] = _edge_of(corners[last % 4], corners[(last + 1) % 4])
    loops = []
    while following:
        start = min(following)
        loop = [start]
        edge = following.pop(start)
        while edge != start:
            loop.append(edge)
            edge = following.pop(edge)
        loops.append(loop)
    return loops


LEWINER_CORNERS = (0, 4, 6, 2, 1, 5, 7, 3)
"""Our corner of each of Lewiner's cube vertices v0..v7 (his (z, y, x) order is our array axes (0, 1, 2))."""
LEWINER_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
"""Lewiner's cube edges 0..11 as pairs of his vertices."""
LEWINER_UNTESTED = {1: 1, 2: 2, 5: 3, 8: 2, 9: 4, 11: 4, 14: 4}
"""Lewiner's cases whose surface needs no test of the values, and their triangle counts."""


def _lewiner_tilings():
    """Lewiner's case of each sign pattern, and his tilings of the cases that need no test.

    From scikit-image's copy of Lewiner's tables (``skimage.measure._marching_cubes_lewiner_luts``: each
    table a shape and its int8 values in base64).
    """
    import base64

    from skimage.measure import _marching_cubes_lewiner_luts as luts

    def table(name):
        shape, text = getattr(luts, name)
        return np.frombuffer(base64.decodebytes(text.encode("ascii")), np.int8).reshape(shape).astype(np.int64)

    return table("CASES"), {n: table(f"TILING{n}") for n in LEWINER_UNTESTED}


EDGE_MIDPOINTS = [tuple(float(x) for x in CORNER_OFFSETS[pair].mean(axis=0)) for pair in EDGE_CORNERS]


def _oriented_like(triangles, loops):
    """``triangles`` wound as ``loops`` are (both bound the same surface in the cell; corners at edge midpoints).

    Plain floats rather than numpy: the table is built at import, 256 small cases.
    """
    def area_vector(polygons):
        total = [0.0, 0.0, 0.0]
        for polygon in polygons:
            (ax, ay, az), rest = EDGE_MIDPOINTS[polygon[0]], [EDGE_MIDPOINTS[e] for e in polygon[1:]]
            for (bx, by, bz), (cx, cy, cz) in zip(rest[:-1], rest[1:]):
                ux, uy, uz, vx, vy, vz = bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az
                total[0] += uy * vz - uz * vy
                total[1] += uz * vx - ux * vz
                total[2] += ux * vy - uy * vx
        return total

    mine, theirs = area_vector(triangles), area_vector(loops)
    if sum(a * b for a, b in zip(mine, theirs)) < 0:
        return [tri[::-1] for tri in triangles]
    return triangles


def case_table():
    """Lewiner's triangles of every sign pattern his method takes from a table.

    Returns
    -------
    counts : (256,) int64
        Triangles of the case (bit ``c`` of the case set where corner ``c`` is inside); 0 where the case
        is tested.
    edges : (256, 4, 3) int64
        Each triangle's corners as cell edges (``EDGE_CORNERS``), counter-clockwise seen from the
        outside (the non-negative side).
    tested : (256,) bool
        Cases whose surface Lewiner's method decides from the values.

    Examples
    --------
    >>> counts, edges, tested = case_table()
    >>> int(counts[0]), int(counts[255]), int(counts[1]), sorted(int(e) for e in edges[1, 0])
    (0, 0, 1, [0, 4, 8])
    >>> int(tested.sum())  # the patterns with an ambiguous face or two corners meeting through the cell
    128
    """
    cases, tilings = _lewiner_tilings()
    our_edge = [_edge_of(LEWINER_CORNERS[a], LEWINER_CORNERS[b]) for a, b in LEWINER_EDGES]
    counts = np.zeros(256, np.int64)
    edges = np.zeros((256, max(LEWINER_UNTESTED.values()), 3), np.int64)
    tested = np.zeros(256, np.bool_)
    for case in range(256):
        # Lewiner's index has a bit set where his vertex is outside (above the level)
        number, config = cases[sum(1 << v for v in range(8) if not case >> LEWINER_CORNERS[v] & 1)]
        if number not in LEWINER_UNTESTED:
            tested[case] = number != 0
            continue
        flat = tilings[number][config][:3 * LEWINER_UNTESTED[number]]
        triangles = [tuple(our_edge[int(e)] for e in flat[t:t + 3]) for t in range(0, len(flat), 3)]
        loops = _case_loops(case)
        if sorted({e for tri in triangles for e in tri}) != sorted({e for loop in loops for e in loop}):
            raise AssertionError(f"Lewiner's tiling of case {case} cuts other edges than its signs")
        triangles = _oriented_like(triangles, loops)
        counts[case] = len(triangles)
        edges[case, :len(triangles)] = triangles
    return counts, edges, tested


TRIANGLE_COUNTS, TRIANGLE_EDGES, TESTED_CASES = case_table()


@njit(cache=True, inline="always")
def _corner_signs(field, i, j, k):
    """Bits of the four nodes (i + dx, j + dy, k), bit dx + 2 dy set where the node is inside."""
    return ((field[i, j, k] < 0) | (field[i + 1, j, k] < 0) << 1 | (field[i, j + 1, k] < 0) << 2
            | (field[i + 1, j + 1, k] < 0) << 3)


@njit(cache=True, parallel=True)
def _count_rows(field, triangle_counts, tested_cases, vertex_rows, face_rows, tested_rows):
    """Cut edges owned by each node row (i, j), and triangles and tested cells of each cell row; in place.

    The only pass over the whole grid: each cell's sign pattern is its lower square's four bits from the
    step before along the row (the corners at k) and its upper square's (at k + 1).
    """
    nx, ny, nz = field.shape
    for i in prange(nx):
        for j in range(ny):
            if i + 1 < nx and j + 1 < ny:
                n_vertices = 0
                n_faces = 0
                n_tested = 0
                below = _corner_signs(field, i, j, 0)
                for k in range(nz):
                    square = below if k == 0 else _corner_signs(field, i, j, k)
                    # the node (i, j, k)'s edges along x and y, then along z
                    n_vertices += (square & 1) != (square >> 1 & 1)
                    n_vertices += (square & 1) != (square >> 2 & 1)
                    if k > 0:
                        n_vertices += (below & 1) != (square & 1)
                        case = below | square << 4
                        n_faces += triangle_counts[case]
                        n_tested += tested_cases[case]
                    below = square
                vertex_rows[i, j] = n_vertices
                face_rows[i, j] = n_faces
                tested_rows[i, j] = n_tested
            else:
                # the last plane or row: edges only along the directions that stay in the grid
                n_vertices = 0
                for k in range(nz):
                    inside = field[i, j, k] < 0
                    if i + 1 < nx and (field[i + 1, j, k] < 0) != inside:
                        n_vertices += 1
                    if j + 1 < ny and (field[i, j + 1, k] < 0) != inside:
                        n_vertices += 1
                    if k + 1 < nz and (field[i, j, k + 1] < 0) != inside:
                        n_vertices += 1
                vertex_rows[i, j] = n_vertices


@njit(cache=True, parallel=True)
def _list_tested_cells(field, tested_cases, tested_rows, tested_start, cells):
    """Lowest nodes (i, j, k) of the tested cells, row by row, into ``cells``; in place."""
    nx, ny, nz = field.shape
    for i in prange(nx - 1):
        for j in range(ny - 1):
            if tested_rows[i, j] == 0:
                continue
            t = tested_start[i, j]
            below = _corner_signs(field, i, j, 0)
            for k in range(nz - 1):
                above = _corner_signs(field, i, j, k + 1)
                if tested_cases[below | above << 4]:
                    cells[t, 0] = i
                    cells[t, 1] = j
                    cells[t, 2] = k
                    t += 1
                below = above


@njit(cache=True)
def _edge_vertex(field, vertex_start, i, j, k, axis):
    """Number of the vertex on the cut edge from node (i, j, k) along ``axis``, as ``_write_mesh`` numbers its row."""
    ids = np.empty((field.shape[2], 3), np.int64)
    _number_row(field, i, j, vertex_start[i, j], ids, False, np.empty((0, 3)), np.zeros(3), 1.0)
    return ids[k, axis]


def _tested_cells_mesh(field, cells, vertex_start, first_vertex):
    """The triangles of the tested cells, by scikit-image's marching cubes of each cell alone.

    Returns the faces, numbered into the grid's edge vertices, and the vertices the cells add inside
    themselves (Lewiner's centre vertex), in grid units, numbered from ``first_vertex``.
    """
    from skimage.measure import marching_cubes as lewiner

    faces, extra = [], []
    for i, j, k in cells:
        local, triangles, _, _ = lewiner(np.ascontiguousarray(field[i:i + 2, j:j + 2, k:k + 2]), 0.0,
                                         allow_degenerate=False)
        numbers = np.empty(len(local), np.int64)
        for v, point in enumerate(local.astype(np.float64)):
            on_node = (point == 0.0) | (point == 1.0)
            if on_node.sum() == 2:
                axis = int(np.flatnonzero(~on_node)[0])
                node = np.array([i, j, k]) + np.where(on_node, point, 0.0).astype(np.int64)
                numbers[v] = _edge_vertex(field, vertex_start, node[0], node[1], node[2], axis)
            else:
                numbers[v] = first_vertex + len(extra)
                extra.append(point + (i, j, k))
        faces.append(numbers[triangles])
    faces = np.concatenate(faces) if faces else np.empty((0, 3), np.int64)
    return faces, np.array(extra, np.float64).reshape(-1, 3)


@njit(cache=True, inline="always")
def _number_row(field, i, j, first, ids, write, vertices, origin, h):
    """Vertex numbers of the cut edges owned by node row (i, j), into ``ids[k, axis]``; positions too if ``write``."""
    nx, ny, nz = field.shape
    n = first
    for k in range(nz):
        a = np.float64(field[i, j, k])
        inside = a < 0
        for axis in range(3):
            ni, nj, nk = i + (axis == 0), j + (axis == 1), k + (axis == 2)
            if ni >= nx or nj >= ny or nk >= nz:
                continue
            b = np.float64(field[ni, nj, nk])
            if (b < 0) == inside:
                continue
            ids[k, axis] = n
            if write:
                # Linear interpolation of the zero along the edge; no node is zero (the caller snaps them).
                # The position in grid units is rounded to float32, as scikit-image's marching cubes gives
                # it, so that the vertices are those the core made with it (to about 1e-5 voxel).
                t = a / (a - b)
                vertices[n, 0] = origin[0] + h * np.float64(np.float32(i + (t if axis == 0 else 0.0)))
                vertices[n, 1] = origin[1] + h * np.float64(np.float32(j + (t if axis == 1 else 0.0)))
                vertices[n, 2] = origin[2] + h * np.float64(np.float32(k + (t if axis == 2 else 0.0)))
            n += 1


@njit(cache=True, parallel=True)
def _write_mesh(field, origin, h, triangle_counts, triangle_edges, edge_corners, edge_axis, vertex_rows,
                vertex_start, face_rows, face_start, vertices, faces):
    """Vertices and faces at the offsets the counts gave; in place."""
    nx, ny, nz = field.shape
    for i in prange(nx):
        # the vertex numbers of node rows j and j + 1 in planes i (low) and i + 1 (high), two rows at a time
        low = np.empty((2, nz, 3), np.int64)
        high = np.empty((2, nz, 3), np.int64)
        # a row without cut edges is neither numbered nor read
        if vertex_rows[i, 0]:
            _number_row(field, i, 0, vertex_start[i, 0], low[0], True, vertices, origin, h)
        if i + 1 < nx and vertex_rows[i + 1, 0]:
            _number_row(field, i + 1, 0, vertex_start[i + 1, 0], high[0], False, vertices, origin, h)
        for j in range(ny):
            here = j & 1
            there = 1 - here
            if j + 1 < ny:
                if vertex_rows[i, j + 1]:
                    _number_row(field, i, j + 1, vertex_start[i, j + 1], low[there], True, vertices, origin, h)
                if i + 1 < nx and vertex_rows[i + 1, j + 1]:
                    _number_row(field, i + 1, j + 1, vertex_start[i + 1, j + 1], high[there], False, vertices,
                                origin, h)
            if i + 1 >= nx or j + 1 >= ny or face_rows[i, j] == 0:
                continue
            f = face_start[i, j]
            below = _corner_signs(field, i, j, 0)
            for k in range(nz - 1):
                above = _corner_signs(field, i, j, k + 1)
                case = below | above << 4
                below = above
                for t in range(triangle_counts[case]):
                    for c in range(3):
                        e = triangle_edges[case, t, c]
                        lo = edge_corners[e, 0]
                        rows = high if lo & 1 else low
                        faces[f, c] = rows[there if lo >> 1 & 1 else here, k + (lo >> 2 & 1), edge_axis[e]]
                    f += 1


def marching_cubes(field: np.ndarray, origin, voxel_size: float):
    """Zero level set of a sampled field as a closed, outward-oriented triangle mesh.

    Parameters
    ----------
    field : (nx, ny, nz) float32
        Negative inside. No value may be exactly zero (the zero would be a vertex shared by several
        edges); values must be finite.
    origin : (3,) float, mm
        Position of node (0, 0, 0).
    voxel_size : float, mm

    Returns
    -------
    vertices : (n, 3) float64, mm
        One per grid edge whose ends have opposite signs, at the linear zero along it, then the centre
        vertices of the tested cells that have one.
    faces : (m, 3) int64
        Counter-clockwise seen from the non-negative side: the tabled cells' row by row, then the tested
        cells'.

    Examples
    --------
    >>> field = np.ones((3, 3, 3), np.float32)
    >>> field[1, 1, 1] = -1.0
    >>> vertices, faces = marching_cubes(field, (0.0, 0.0, 0.0), 1.0)
    >>> vertices.shape, faces.shape  # an octahedron around the inside node
    ((6, 3), (8, 3))
    """
    field = np.ascontiguousarray(field, dtype=np.float32)
    origin = np.asarray(origin, dtype=np.float64)
    nx, ny, nz = field.shape
    vertex_rows = np.zeros((nx, ny), np.int64)
    face_rows = np.zeros((nx, ny), np.int64)
    tested_rows = np.zeros((nx, ny), np.int64)
    _count_rows(field, TRIANGLE_COUNTS, TESTED_CASES, vertex_rows, face_rows, tested_rows)

    def starts(rows):
        flat = rows.ravel()
        return (np.cumsum(flat) - flat).reshape(rows.shape)

    vertex_start, face_start, tested_start = starts(vertex_rows), starts(face_rows), starts(tested_rows)
    cells = np.empty((int(tested_rows.sum()), 3), np.int64)
    _list_tested_cells(field, TESTED_CASES, tested_rows, tested_start, cells)
    n_grid_vertices, n_tabled_faces = int(vertex_rows.sum()), int(face_rows.sum())
    tested_faces, centres = _tested_cells_mesh(field, cells, vertex_start, n_grid_vertices)
    vertices = np.empty((n_grid_vertices + len(centres), 3), np.float64)
    faces = np.empty((n_tabled_faces + len(tested_faces), 3), np.int64)
    _write_mesh(field, origin, float(voxel_size), TRIANGLE_COUNTS, TRIANGLE_EDGES, EDGE_CORNERS, EDGE_AXIS,
                vertex_rows, vertex_start, face_rows, face_start, vertices, faces)
    vertices[n_grid_vertices:] = origin + float(voxel_size) * centres
    faces[n_tabled_faces:] = tested_faces
    return vertices, faces
