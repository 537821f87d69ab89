"""VoxelGrid: sizing, padding, index/world conversion, bad input."""

import numpy as np
import pytest

from varoffset_core import ParameterError, VoxelGrid


def test_resolution_is_the_longest_axis_and_padding_holds():
    bounds = np.array([[0.0, 0.0, 0.0], [100.0, 40.0, 10.0]])
    grid = VoxelGrid.around_bounds(bounds, padding=10.0, resolution=128)
    assert max(grid.shape) == 128
    h = grid.voxel_size
    assert np.all(grid.origin_array <= bounds[0] - 10.0 - 3 * h + 1e-9)
    assert np.all(grid.upper >= bounds[1] + 10.0 + 3 * h - 1e-9)


def test_voxel_size_overrides_resolution():
    grid = VoxelGrid.around_bounds([[0, 0, 0], [10, 10, 10]], padding=1.0, resolution=64, voxel_size=0.5)
    assert grid.voxel_size == 0.5
    assert grid.shape[0] == int(np.ceil(12 / 0.5)) + 7


def test_index_world_round_trip():
    grid = VoxelGrid(origin=(1.0, -2.0, 3.0), voxel_size=0.25, shape=(10, 20, 30))
    ijk = np.array([[0, 0, 0], [9, 19, 29], [3, 4, 5]])
    assert np.allclose(grid.world_to_index(grid.index_to_world(ijk)), ijk)
    flat = np.ravel_multi_index(ijk.T, grid.shape)
    assert np.allclose(grid.node_positions(flat), grid.index_to_world(ijk))


@pytest.mark.parametrize("kwargs", [dict(origin=(0, 0, 0), voxel_size=0.0, shape=(4, 4, 4)),
                                    dict(origin=(0, 0, 0), voxel_size=-1.0, shape=(4, 4, 4)),
                                    dict(origin=(0, 0, 0), voxel_size=float("nan"), shape=(4, 4, 4)),
                                    dict(origin=(0, 0, 0), voxel_size=1.0, shape=(1, 4, 4)),
                                    dict(origin=(0, 0), voxel_size=1.0, shape=(4, 4, 4))])
def test_invalid_input(kwargs):
    with pytest.raises(ParameterError):
        VoxelGrid(**kwargs)


@pytest.mark.parametrize("shape", [(1, 1, 1), (3, 5, 7), (8, 8, 8), (2, 9, 13)])
def test_packed_mask_round_trips(shape):
    """pack_mask keeps a bit a node (C order) and unpack_mask gives back the same C-ordered bool grid."""
    from varoffset_core.grid import pack_mask, unpack_mask

    mask = np.random.default_rng(sum(shape)).random(shape) < 0.3
    bits = pack_mask(mask)
    assert bits.dtype == np.uint8 and bits.size == -(-mask.size // 8)
    back = unpack_mask(bits, shape)
    assert back.dtype == bool and back.flags.c_contiguous and back.shape == shape
    assert np.array_equal(back, mask)
    assert np.array_equal(unpack_mask(pack_mask(mask.transpose(2, 0, 1)), (shape[2], shape[0], shape[1])),
                          mask.transpose(2, 0, 1))
