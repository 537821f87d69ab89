"""Signed distance of the part: analytic sphere and box, and signs on awkward inputs."""

import numpy as np
import trimesh

from tests.conftest import winding_numbers_brute_force
from varoffset_core.grid import VoxelGrid
from varoffset_core.mesh_input import prepare_part
from varoffset_core.signed_distance import part_signed_distance


def test_sphere_distance_is_accurate_everywhere_it_is_refined():
    mesh = trimesh.creation.icosphere(5, radius=10.0)
    grid = VoxelGrid.around_bounds(mesh.bounds, 6.0, resolution=64)
    sd = part_signed_distance(prepare_part(mesh), grid, refine_limit=50.0)
    nodes = grid.node_positions(np.arange(grid.num_voxels))
    exact = np.linalg.norm(nodes, axis=1) - 10.0
    tessellation = 10.0 - np.abs(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0])).min()
    error = np.abs(sd.sdf.ravel() - exact)
    assert error.max() < 0.15 * grid.voxel_size + tessellation
    assert np.percentile(error, 99) < 0.08 * grid.voxel_size + tessellation
    assert np.all(np.sign(sd.sdf.ravel()[np.abs(exact) > grid.voxel_size]) == np.sign(exact[np.abs(exact) > grid.voxel_size]))


def test_box_negative_inside():
    part = prepare_part(trimesh.creation.box((10, 10, 10)))
    grid = VoxelGrid(origin=(-8, -8, -8), voxel_size=1.0, shape=(17, 17, 17))
    sdf = part_signed_distance(part, grid).sdf
    assert sdf[8, 8, 8] == -5.0 and sdf[0, 8, 8] == 3.0
    assert np.isclose(sdf[0, 0, 8], np.sqrt(18), atol=1e-5)


def test_overlapping_bodies_and_hole_signs_agree_with_winding_numbers():
    a = trimesh.creation.box((10, 10, 10))
    b = trimesh.creation.box((10, 10, 10))
    b.apply_translation((4, 3, 2))
    holed = trimesh.creation.box((12, 12, 12))
    keep = ~((holed.triangles_center[:, 2] > 5.9) & (np.abs(holed.triangles_center[:, 0]) < 7))
    holed.update_faces(keep)
    holed.apply_translation((30, 0, 0))
    mesh = trimesh.util.concatenate([a, b, holed])
    part = prepare_part(mesh)
    grid = VoxelGrid.around_bounds(part.bounds, 3.0, resolution=64)
    sdf = part_signed_distance(part, grid).sdf.ravel()
    rng = np.random.default_rng(0)
    probe = rng.choice(grid.num_voxels, 1500, replace=False)
    w = winding_numbers_brute_force(part.vertices, part.faces, grid.node_positions(probe))
    decided = np.abs(np.abs(w) - 0.5) > 0.1
    assert np.all((sdf[probe] < 0)[decided] == (np.abs(w) >= 0.5)[decided])
