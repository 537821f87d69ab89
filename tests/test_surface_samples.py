"""Grid-line samples lie on the surface and on grid lines, once per crossing."""

import numpy as np
import trimesh

from varoffset_core.grid import VoxelGrid
from varoffset_core.surface_samples import sample_surface_on_grid_lines


def test_samples_are_on_the_surface_and_on_lines():
    mesh = trimesh.creation.icosphere(3, radius=4.0)
    grid = VoxelGrid(origin=(-6.1, -6.2, -6.3), voxel_size=0.37, shape=(34, 34, 35))
    s = sample_surface_on_grid_lines(mesh.triangles, mesh.face_normals, grid)
    _, dist, _ = trimesh.proximity.closest_point(mesh, s.points)
    assert dist.max() < 1e-9
    for axis in range(3):
        sel = s.axis == axis
        others = [a for a in range(3) if a != axis]
        idx = (s.points[sel][:, others] - grid.origin_array[others]) / grid.voxel_size
        assert np.allclose(idx, s.line[sel])
    # every line through the sphere's interior crosses it exactly twice
    sel = s.axis == 2
    keys, counts = np.unique(s.line[sel], axis=0, return_counts=True)
    assert np.all(counts == 2)


def test_shared_edges_are_counted_once():
    """Lines through the diagonal edge that splits each face are counted once: 5 x 5 lines, 2 faces, 3 axes."""
    box = trimesh.creation.box((4.4, 4.4, 4.4))
    grid = VoxelGrid(origin=(-3, -3, -3), voxel_size=1.0, shape=(7, 7, 7))
    assert len(sample_surface_on_grid_lines(box.triangles, box.face_normals, grid)) == 150
