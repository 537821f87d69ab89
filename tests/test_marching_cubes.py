"""Marching cubes (``marching_cubes.py``): its case table, and scikit-image's mesh, triangle for triangle, on random
and smooth fields, closed and outward, whatever the number of threads."""

import numpy as np
import pytest

from varoffset_core.isosurface import count_regions
from varoffset_core.marching_cubes import (CORNER_OFFSETS, EDGE_CORNERS, TESTED_CASES, TRIANGLE_COUNTS, TRIANGLE_EDGES,
                                           marching_cubes)
from varoffset_core.mesh_checks import shell_report


def _positive_border(field):
    field[0] = field[-1] = 1.0
    field[:, 0] = field[:, -1] = 1.0
    field[:, :, 0] = field[:, :, -1] = 1.0
    return field


def _faces_of(edge):
    """Faces of the unit cube (axis, side) that hold a cell edge."""
    a, b = CORNER_OFFSETS[EDGE_CORNERS[edge]]
    return {(axis, int(a[axis])) for axis in range(3) if a[axis] == b[axis]}


def test_every_tabled_case_cuts_each_crossed_edge_once_and_closes_at_the_cell_faces():
    for case in range(256):
        inside = np.array([case >> c & 1 for c in range(8)], bool)
        crossed = {e for e in range(12) if inside[EDGE_CORNERS[e, 0]] != inside[EDGE_CORNERS[e, 1]]}
        triangles = TRIANGLE_EDGES[case, :TRIANGLE_COUNTS[case]]
        if TESTED_CASES[case]:
            assert len(triangles) == 0 and crossed, case
            continue
        assert set(triangles.ravel().tolist()) == crossed, case
        # within the cell every triangle side is shared by two triangles, or lies on a cube face (a segment)
        sides = {}
        for a, b, c in triangles:
            for p, q in ((a, b), (b, c), (c, a)):
                sides[(p, q)] = sides.get((p, q), 0) + 1
        for (p, q), count in sides.items():
            assert count == 1, (case, p, q)
            if (q, p) not in sides:
                # a side no other triangle of the cell takes is a segment on a cube face, which the
                # neighbouring cell takes: both its edges lie on one face
                assert _faces_of(p) & _faces_of(q), (case, p, q)


def _cell_cases(field):
    """(nx-1, ny-1, nz-1) sign pattern of every cell: bit dx + 2 dy + 4 dz set where that corner is inside."""
    inside = field < 0
    n = [d - 1 for d in field.shape]
    return sum(inside[dx:dx + n[0], dy:dy + n[1], dz:dz + n[2]].astype(np.int64) << (dx + 2 * dy + 4 * dz)
               for dx in (0, 1) for dy in (0, 1) for dz in (0, 1))


def _same_triangles(vertices, faces, theirs, their_faces):
    """Whether two meshes have the same vertices (to 1e-4 voxel) and the same triangles, wound alike."""
    from scipy.spatial import cKDTree

    if len(vertices) != len(theirs) or len(faces) != len(their_faces):
        return False
    distance, match = cKDTree(theirs).query(vertices)
    if distance.max() > 1e-4 or len(np.unique(match)) != len(theirs):
        return False

    def canonical(tris):
        return {tuple(np.roll(t, -int(np.argmin(t)))) for t in tris}

    return canonical(match[faces]) == canonical(their_faces)


@pytest.mark.parametrize("seed", range(4))
def test_random_fields_give_scikit_images_closed_outward_mesh(seed):
    from skimage.measure import marching_cubes as lewiner

    rng = np.random.default_rng(seed)
    tested = 0
    for _ in range(40):
        field = _positive_border(rng.normal(size=rng.integers(3, 10, 3)).astype(np.float32) + 0.3)
        field[np.abs(field) < 1e-3] = 1e-3
        if not (field < 0).any():
            continue
        vertices, faces = marching_cubes(field, (0.0, 0.0, 0.0), 1.0)
        theirs, their_faces, _, _ = lewiner(field, 0.0, allow_degenerate=False)
        # scikit-image's default ("descent") winds its triangles outward for a field negative inside
        assert _same_triangles(vertices, faces, theirs.astype(np.float64), their_faces)
        shells = shell_report(vertices, faces)
        assert shells.closed, (shells.boundary_edges, shells.nonmanifold_edges, shells.misoriented_edges)
        assert (shells.volumes > 0).all(), shells.volumes
        assert np.array_equal(np.unique(faces), np.arange(len(vertices)))
        tested += int(TESTED_CASES[_cell_cases(field)].sum())
    assert tested > 100, "the random fields should exercise the cells scikit-image decides"


def test_smooth_field_gives_lewiner_marching_cubes_triangle_for_triangle():
    from scipy.spatial import cKDTree
    from skimage.measure import marching_cubes as lewiner

    n = 48
    idx = np.indices((n, n, n)).transpose(1, 2, 3, 0).astype(np.float64)
    ball = np.linalg.norm(idx - (n - 1) / 2, axis=-1) - 17.3
    xy = np.linalg.norm((idx - (n - 1) / 2)[..., :2], axis=-1)
    torus = np.hypot(xy - 12.0, idx[..., 2] - (n - 1) / 2) - 3.1
    # smooth enough that no cell face is ambiguous: Lewiner's method makes no test
    field = np.maximum(ball, -torus).astype(np.float32)
    h, origin = 0.25, np.array([-3.0, 1.0, 2.5])
    vertices, faces = marching_cubes(field, origin, h)
    theirs, their_faces, _, _ = lewiner(field, 0.0, spacing=(h, h, h), allow_degenerate=False)
    theirs = theirs.astype(np.float64) + origin
    assert len(vertices) == len(theirs) and len(faces) == len(their_faces)
    distance, match = cKDTree(theirs).query(vertices)
    assert distance.max() < 1e-4 * h and len(np.unique(match)) == len(theirs)
    # the same triangles, each wound the same way (scikit-image's 'ascent' winds them outward too)
    ours = {tuple(np.roll(t, -int(np.argmin(t)))) for t in match[faces]}
    assert ours == {tuple(np.roll(t, -int(np.argmin(t)))) for t in their_faces[:, ::-1]} or \
        ours == {tuple(np.roll(t, -int(np.argmin(t)))) for t in their_faces}
    shells = shell_report(vertices, faces)
    # the ball and the torus-shaped cavity inside it
    assert shells.closed and shells.shells == 2 and sorted(shells.genus.tolist()) == [0, 1]
    assert sorted(np.sign(shells.volumes).tolist()) == [-1, 1]


def test_the_mesh_does_not_depend_on_the_number_of_threads():
    import numba

    rng = np.random.default_rng(7)
    field = _positive_border((rng.normal(size=(23, 17, 19)) + 0.2).astype(np.float32))
    both = marching_cubes(field, (0.0, 0.0, 0.0), 0.5)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = marching_cubes(field, (0.0, 0.0, 0.0), 0.5)
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(one[0], both[0]) and np.array_equal(one[1], both[1])
