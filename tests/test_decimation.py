"""Decimation: face count, error bound, manifoldness, no crossings, thin gaps kept open."""

import numpy as np
import trimesh

from tests.conftest import pymeshlab_self_intersections
from varoffset_core.decimation import decimate
from varoffset_core.mesh_checks import shell_report


def test_sphere_reaches_target_within_error():
    sphere = trimesh.creation.icosphere(5, radius=10.0)
    v, f, worst = decimate(sphere.vertices, sphere.faces, 2000, 0.05)
    assert len(f) <= 2000
    assert worst <= 0.05
    radial = np.abs(np.linalg.norm(v, axis=1) - 10.0)
    assert radial.max() < 0.15
    shells = shell_report(v, f)
    assert shells.closed and shells.shells == 1 and int(shells.genus[0]) == 0
    assert pymeshlab_self_intersections(v, f) == 0


def test_thin_gap_does_not_close():
    """Two slabs 0.2 mm apart, joined at one end (a slit): decimation with a 0.05 mm bound keeps them apart."""
    from skimage.measure import marching_cubes

    h = 0.1
    x, y, z = np.meshgrid(*[np.arange(-6, 6, h)] * 3, indexing="ij")
    block = np.maximum(np.maximum(np.abs(x), np.abs(y)), np.abs(z)) - 5
    slit = np.maximum(np.abs(z) - 0.1, -(x + 2))
    field = np.maximum(block, -slit)
    verts, faces, _, _ = marching_cubes(field, 0, spacing=(h, h, h))
    v, f, _ = decimate(verts, faces.astype(np.int64), 3000, 0.02)
    assert pymeshlab_self_intersections(v, f) == 0
    inside_gap = np.array([[6.5, 6.0, 6.0], [8.0, 3.0, 6.0]])
    tree_mesh = trimesh.Trimesh(v, f, process=False)
    assert not tree_mesh.contains(inside_gap).any()


def _triangle_quality(v, f):
    p = v[f]
    twice_area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    edges2 = ((p[:, 0] - p[:, 1]) ** 2 + (p[:, 1] - p[:, 2]) ** 2 + (p[:, 2] - p[:, 0]) ** 2).sum(axis=1)
    return 2 * np.sqrt(3) * twice_area / edges2


def test_no_collapse_makes_a_degenerate_face():
    """Marching cubes of a box with a dome (creases and a curved cap) decimated 16-fold: no new face falls below
    quality 0.02 (1 = equilateral; the degeneracy guard and the quality postponement together — with both off
    the worst face reads 0.002), and the faces stay mostly well shaped (measured: median 0.72, 10% under 0.3;
    the creases force thin faces)."""
    from skimage.measure import marching_cubes

    h = 0.2
    x, y, z = np.meshgrid(*[np.arange(-12, 12, h)] * 3, indexing="ij")
    box = np.maximum.reduce([np.abs(x) - 8, np.abs(y) - 6, np.abs(z) - 4])
    field = np.minimum(box, np.sqrt(x ** 2 + y ** 2 + (z - 4) ** 2) - 5)
    field = np.where(np.abs(field) < 0.02 * h, 0.02 * h, field)
    verts, faces, _, _ = marching_cubes(field, 0, spacing=(h, h, h))
    before = _triangle_quality(verts, faces)
    v, f, worst = decimate(verts, faces.astype(np.int64), 3000, 0.2 * h)
    after = _triangle_quality(v, f)
    assert len(f) <= 3000 and worst <= 0.2 * h
    assert after.min() >= min(before.min(), 0.02)
    assert np.median(after) > 0.6 and np.mean(after < 0.3) < 0.2


def test_halves_on_two_threads_join_into_closed_shells(monkeypatch):
    """The parallel path (two halves across the longest axis on two threads, then the joined mesh) on a mesh
    whose halves are uneven (a dense sphere next to a coarse one): one closed genus-0 shell per sphere, the
    target reached, the error bound kept, every vertex near its sphere, no self-intersections."""
    import varoffset_core.decimation as decimation

    dense = trimesh.creation.icosphere(6, radius=10.0)
    coarse = trimesh.creation.icosphere(4, radius=10.0)
    coarse.apply_translation((30.0, 0.0, 0.0))
    both = trimesh.util.concatenate([dense, coarse])
    monkeypatch.setattr(decimation, "SPLIT_FACES", 10_000)
    calls = []
    real = decimation._decimate_in_halves
    monkeypatch.setattr(decimation, "_decimate_in_halves", lambda *a, **k: calls.append(1) or real(*a, **k))
    v, f, worst = decimate(both.vertices, both.faces, 6000, 0.05)
    assert calls, "the two-thread path was not taken"
    assert len(f) <= 6000 and worst <= 0.05
    centre = np.where(v[:, 0:1] > 15.0, [30.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert np.abs(np.linalg.norm(v - centre, axis=1) - 10.0).max() < 0.15
    shells = shell_report(v, f)
    assert shells.closed and shells.shells == 2 and (shells.genus == 0).all()
    assert pymeshlab_self_intersections(v, f) == 0


def test_inputs_are_left_as_given_on_both_paths(monkeypatch):
    """The kernel works in place on arrays it is handed: ``decimate`` gives it copies on the one-thread path
    and fresh slices on the two-thread one, so the caller's vertices and faces come back unchanged."""
    import varoffset_core.decimation as decimation

    sphere = trimesh.creation.icosphere(5, radius=10.0)
    for split in (10 ** 9, 1_000):
        monkeypatch.setattr(decimation, "SPLIT_FACES", split)
        vertices = np.array(sphere.vertices, dtype=np.float64)
        faces = np.array(sphere.faces, dtype=np.int64)
        kept_v, kept_f = vertices.copy(), faces.copy()
        v, f, _ = decimate(vertices, faces, 2000, 0.05)
        assert len(f) <= 2000
        assert np.array_equal(vertices, kept_v) and np.array_equal(faces, kept_f)
