"""Shell topology (and the graph components under it, against scipy) and self-intersections, against MeshLab's
selection."""

import numpy as np
import pytest
import trimesh

from tests.conftest import pymeshlab_self_intersections
from varoffset_core.mesh_checks import inside_fraction, self_intersecting_faces, shell_report
from varoffset_core.mesh_edges import connected_components


def test_torus_genus_and_closedness():
    torus = trimesh.creation.torus(5.0, 1.5)
    r = shell_report(torus.vertices, torus.faces)
    assert r.closed and r.shells == 1 and int(r.genus[0]) == 1 and r.volumes[0] > 0


def test_self_intersections_agree_with_meshlab():
    a = trimesh.creation.box((2, 2, 2))
    b = trimesh.creation.box((2, 2, 2))
    b.apply_translation((1.13, 1.17, 1.11))
    crossing = trimesh.util.concatenate([a, b])
    ours = self_intersecting_faces(crossing.vertices, crossing.faces)
    assert ours.sum() == pymeshlab_self_intersections(crossing.vertices, crossing.faces) > 0
    clean = trimesh.creation.icosphere(3)
    assert not self_intersecting_faces(clean.vertices, clean.faces).any()


def test_inside_fraction():
    box = trimesh.creation.box((2, 2, 2))
    fraction, inside = inside_fraction(box.vertices, box.faces, [[0, 0, 0], [3, 0, 0]])
    assert fraction == 0.5 and inside.tolist() == [True, False]


def test_connected_components_number_as_scipy_does():
    """Our union-find against scipy's graph search, on random sparse graphs with isolated nodes,
    self-loops and repeated edges."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as scipy_components

    rng = np.random.default_rng(7)
    for n, k in ((1, 0), (10, 3), (200, 150), (5000, 4000), (5000, 9000)):
        a, b = rng.integers(0, n, k), rng.integers(0, n, k)
        expected_count, expected = scipy_components(coo_matrix((np.ones(k), (a, b)), shape=(n, n)), directed=False)
        count, labels = connected_components(n, a, b)
        assert count == expected_count
        assert np.array_equal(labels, expected)


def test_connected_components_refuse_edges_outside_the_graph():
    with pytest.raises(ValueError, match="outside the graph's 3 nodes"):
        connected_components(3, np.array([0]), np.array([3]))


def test_shell_report_counts_the_shells_of_separate_bodies():
    boxes = [trimesh.creation.box((1, 1, 1)).apply_translation((3 * i, 0, 0)) for i in range(3)]
    torus = trimesh.creation.torus(5.0, 1.5).apply_translation((0, 20, 0))
    joined = trimesh.util.concatenate(boxes + [torus])
    r = shell_report(joined.vertices, joined.faces)
    assert r.shells == 4 and r.closed
    assert sorted(int(g) for g in r.genus) == [0, 0, 0, 1]
    assert np.allclose(np.sort(r.volumes)[:3], 1.0)
