"""Shape diameter: the wall thickness of flat and tilted walls, internal faces skipped, smoothing by side."""

import numpy as np
import trimesh

from varoffset_core.grid import VoxelGrid
from varoffset_core.mesh_input import prepare_part
from varoffset_core.shape_diameter import robust_thickness, shape_diameter, smooth_thickness, transfer_thickness
from varoffset_core.surface_samples import sample_surface_on_grid_lines


def _thickness(mesh, h=0.4):
    part = prepare_part(mesh)
    grid = VoxelGrid.around_bounds(part.bounds, 2.0, voxel_size=h)
    samples = sample_surface_on_grid_lines(part.triangles, part.face_normals, grid)
    return samples, shape_diameter(part, samples, h)


def test_flat_and_tilted_walls_read_their_thickness():
    for angle in (0.0, 35.0):
        slab = trimesh.creation.box((50, 50, 2.5))
        slab.apply_transform(trimesh.transformations.rotation_matrix(np.radians(angle), (0, 1, 0)))
        samples, result = _thickness(slab)
        middle = np.linalg.norm(samples.points[:, :2], axis=1) < 10
        assert abs(np.median(result.thickness[middle]) - 2.5) < 0.05, angle


def test_internal_faces_of_overlapping_bodies_are_stepped_over():
    a = trimesh.creation.box((40, 40, 2.0))
    b = trimesh.creation.box((40, 40, 2.0))
    b.apply_translation((0, 0, 1.0))
    samples, result = _thickness(trimesh.util.concatenate([a, b]))
    top = (samples.normals[:, 2] > 0.9) & (samples.points[:, 2] > 1.9) & (np.abs(samples.points[:, 0]) < 10)
    assert abs(np.median(result.raw[top]) - 3.0) < 0.05


def test_robust_mean_drops_outliers():
    lengths = np.array([[2.0, 2.1, 1.9, 2.0, 30.0]])
    assert np.isclose(robust_thickness(lengths, np.ones_like(lengths))[0], 2.0)


def test_smoothing_does_not_mix_opposite_faces():
    points = np.array([[0, 0, 0.0], [0.1, 0, 0], [0, 0, 0.5]])
    normals = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0]])
    out = smooth_thickness(points, normals, np.array([2.0, 2.0, 8.0]), sigma=1.0)
    assert np.allclose(out, [2.0, 2.0, 8.0])


def test_transfer_to_points():
    pts = np.array([[0, 0, 0.0], [10, 0, 0]])
    assert np.allclose(transfer_thickness(pts, np.array([1.0, 5.0]), [[0.1, 0, 0], [9.9, 0, 0]]), [1.0, 5.0], atol=0.1)
