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


def test_band_scan_finds_every_node_within_the_band_of_slivers_at_any_angle():
    """The band scan skips nodes outside each triangle's grown footprint; against brute force on random
    triangles (long slivers among them, every orientation) it must find the same nodes at the same distances."""
    from varoffset_core.signed_distance import _band_scan, _chunk_triangles

    rng = np.random.default_rng(7)
    n = 60
    base = rng.uniform(2.0, 14.0, size=(n, 1, 3))
    tris = base + rng.normal(scale=rng.choice([0.3, 3.0, 8.0], size=(n, 1, 1)), size=(n, 3, 3))
    tris[::4, 2] = 0.5 * (tris[::4, 0] + tris[::4, 1]) + rng.normal(scale=0.05, size=(len(tris[::4]), 3))
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    grid = VoxelGrid(origin=(0.0, 0.0, 0.0), voxel_size=0.7, shape=(24, 23, 25))
    band = 1.5 * grid.voxel_size
    dist2 = np.full(grid.num_voxels, np.float32(band * band), np.float32)
    tri_of = np.full(grid.num_voxels, -1, np.int32)
    tri_list, starts, edges = _chunk_triangles(tris[:, :, 0].min(axis=1), tris[:, :, 0].max(axis=1), grid, band, 4)
    _band_scan(tris, normals, tri_list, starts, edges, grid.origin_array, grid.voxel_size,
               np.asarray(grid.shape, np.int64), band, dist2, tri_of)

    nodes = grid.node_positions(np.arange(grid.num_voxels))
    exact = np.stack([np.linalg.norm(nodes - trimesh.triangles.closest_point(np.repeat(t[None], len(nodes), 0), nodes),
                                     axis=1) for t in tris], axis=1).min(axis=1)
    within = exact < band * (1 - 1e-6)
    assert np.array_equal(tri_of[within] >= 0, np.ones(within.sum(), bool)), "a node within the band was missed"
    assert not np.any(tri_of[exact > band * (1 + 1e-6)] >= 0)
    assert np.allclose(np.sqrt(dist2[within]), exact[within], atol=1e-5)
