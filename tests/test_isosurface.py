"""The cut and marching-cubes stage on hand-made fields: fill-back of voids and blind slits, slits kept, surfaces."""

import numpy as np
import pytest

from varoffset_core.grid import VoxelGrid
from varoffset_core.isosurface import (NODE_SNAP_VOXELS, SLIT_VALUE_VOXELS, count_regions,
                                       cut_offset_field, marching_cubes_mesh, trapped_mask)
from varoffset_core.mesh_checks import shell_report

H = 0.5


def _ball_field(shape=(40, 40, 40), radius=8.0, hole=0.0):
    """Signed distance (mm) of a ball of ``radius`` mm, hollow inside ``hole`` mm, centred in the grid."""
    centre = (np.array(shape) - 1) / 2
    idx = np.indices(shape).transpose(1, 2, 3, 0)
    r = np.linalg.norm(idx - centre, axis=-1) * H
    field = r - radius
    if hole:
        field = np.maximum(field, hole - r)
    return field.astype(np.float32), r


def test_trapped_mask_finds_pockets_and_returns_none_without():
    outside = np.ones((7, 7, 7), bool)
    assert trapped_mask(outside) is None
    outside[1:6, 1:6, 1:6] = False
    outside[2:4, 3, 3] = True
    outside[4, 4, 4] = True
    trapped = trapped_mask(outside)
    assert trapped.sum() == 3 and trapped[2, 3, 3] and trapped[4, 4, 4]
    assert not (trapped & ~outside).any()


def test_diagonal_contact_does_not_connect_a_pocket():
    outside = np.zeros((5, 5, 5), bool)
    outside[0] = True
    outside[1, 1, 1] = True
    outside[2, 2, 2] = True
    trapped = trapped_mask(outside)
    assert trapped is not None and trapped[2, 2, 2] and not trapped[1, 1, 1]
    assert count_regions(outside) == 2


def test_void_of_a_hollow_ball_is_filled_back():
    field, r = _ball_field(hole=3.0)
    void = field > 0
    void &= r < 5.0
    cut = cut_offset_field(field, None, H)
    assert cut.filled_voxels == int(void.sum()) > 0
    assert (cut.field[void] <= -H * SLIT_VALUE_VOXELS).all()
    assert cut.inside_regions == 1
    assert not cut.slit.any()


def test_slit_that_reaches_outside_is_kept_and_blind_slit_is_filled():
    field, r = _ball_field()
    sdf = field + np.float32(6.0)
    medial = np.zeros(field.shape, bool)
    medial[19, :, 20:] = True
    blind = np.zeros(field.shape, bool)
    blind[10:14, 12:14, 18:22] = True
    blind &= field < -2.0
    cut = cut_offset_field(field, medial | blind, H, part_sdf=sdf, min_fill=0.0)
    kept = medial & (field < H * SLIT_VALUE_VOXELS)
    assert kept.sum() > 100
    assert cut.slit[kept].mean() > 0.95
    assert np.allclose(cut.field[cut.slit], H * SLIT_VALUE_VOXELS)
    assert not cut.slit[blind].any()
    assert (cut.field[blind] < 0).all()
    assert cut.filled_voxels == int(blind.sum())


def test_slit_cuts_a_ball_into_a_slotted_shell():
    field, _ = _ball_field()
    sdf = field + np.float32(6.0)
    medial = np.zeros(field.shape, bool)
    medial[19, :, 20:] = True
    cut = cut_offset_field(field, medial, H, part_sdf=sdf)
    grid = VoxelGrid(origin=(0, 0, 0), voxel_size=H, shape=field.shape)
    vertices, faces = marching_cubes_mesh(cut.field, grid)
    shells = shell_report(vertices, faces)
    assert shells.closed and shells.shells == 1
    ball = 4 / 3 * np.pi * 8.0 ** 3
    slot = 2 * 8.0 * 8.0 * H * np.pi / 4 * 2
    assert 0.9 * (ball - slot) < shells.volumes.sum() < ball - 0.3 * slot
    mid = (vertices[:, 2] > 12.0) & (np.abs(vertices[:, 1] - 9.75) < 4)
    x = vertices[mid, 0]
    walls = x[np.abs(x - 19 * H) < H]
    assert walls.size > 0 and walls.min() < 19 * H - 0.1 * H and walls.max() > 19 * H + 0.1 * H


def test_marching_cubes_is_outward_watertight_and_keeps_vertices_off_nodes():
    field, _ = _ball_field(radius=6.0)
    field[field == field.flat[np.argmin(np.abs(field))]] = 0.0
    grid = VoxelGrid(origin=(1.0, 2.0, 3.0), voxel_size=H, shape=field.shape)
    before = field.copy()
    vertices, faces = marching_cubes_mesh(field, grid)
    assert np.array_equal(field, before), "overwrite=False must leave the field alone"
    shells = shell_report(vertices, faces)
    assert shells.closed and shells.volumes.sum() > 0
    assert abs(shells.volumes.sum() / (4 / 3 * np.pi * 6.0 ** 3) - 1) < 0.03
    off_node = np.abs((vertices - grid.origin_array) / H - np.round((vertices - grid.origin_array) / H))
    assert (off_node.max(axis=1) >= NODE_SNAP_VOXELS * 0.5).all()
    marching_cubes_mesh(field, grid, overwrite=True)
    assert (np.abs(field) >= np.float32(NODE_SNAP_VOXELS * H) * 0.999).all()


def test_marching_cubes_refuses_a_field_without_a_surface():
    grid = VoxelGrid(origin=(0, 0, 0), voxel_size=1.0, shape=(4, 4, 4))
    with pytest.raises(RuntimeError, match="does not change sign"):
        marching_cubes_mesh(np.ones((4, 4, 4), np.float32), grid)
