"""The sphere union field against brute force: exact sign, exact distance near the zero level."""

import numpy as np

from varoffset_core.grid import VoxelGrid
from varoffset_core.offset_field import sphere_union_field
from varoffset_core.surface_samples import SurfaceSamples


def test_union_of_spheres_matches_brute_force():
    rng = np.random.default_rng(2)
    grid = VoxelGrid(origin=(0.0, 0.0, 0.0), voxel_size=0.5, shape=(30, 26, 22))
    n = 60
    axis = rng.integers(0, 3, n).astype(np.int8)
    line = np.stack([rng.integers(4, 18, n), rng.integers(4, 18, n)], axis=1)
    points = np.empty((n, 3))
    for k in range(n):
        others = [a for a in range(3) if a != axis[k]]
        points[k, others] = grid.origin_array[others] + 0.5 * line[k]
        points[k, axis[k]] = rng.uniform(3, 8)
    radius = rng.uniform(0.8, 2.5, n)
    samples = SurfaceSamples(points, np.zeros((n, 3)), np.zeros(n, np.int64), axis, line)
    field = sphere_union_field(grid, samples, radius)
    nodes = grid.node_positions(np.arange(grid.num_voxels))
    exact = (np.linalg.norm(nodes[:, None] - points[None], axis=2) - radius[None]).min(axis=1).reshape(grid.shape)
    assert np.all((field < 0) == (exact < 0))
    for axis in range(3):
        a = np.moveaxis(field, axis, 0)
        b = np.moveaxis(exact, axis, 0)
        cross = np.sign(a[:-1]) != np.sign(a[1:])
        where_field = a[:-1][cross] / (a[:-1][cross] - a[1:][cross])
        where_exact = b[:-1][cross] / (b[:-1][cross] - b[1:][cross])
        assert np.abs(where_field - where_exact).max() < 0.15, "zero crossings within 0.15 voxel"
