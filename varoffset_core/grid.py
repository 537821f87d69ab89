"""The one voxel grid every pipeline stage works on.

Index order is (x, y, z); world coordinates are millimetres. Node ``(i, j, k)``
sits at ``origin + voxel_size * (i, j, k)``: the grid's values live on voxel
centres, which marching cubes treats as its lattice nodes.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .errors import ParameterError


@dataclass(frozen=True)
class VoxelGrid:
    """A regular, axis-aligned grid of cubic voxels.

    Parameters
    ----------
    origin : (3,) float, mm
        World position of node ``(0, 0, 0)``.
    voxel_size : float, mm
        Edge length ``h`` of a voxel (the spacing of the nodes).
    shape : (3,) int
        Number of nodes along x, y and z.

    Examples
    --------
    >>> grid = VoxelGrid(origin=(0.0, 0.0, 0.0), voxel_size=0.5, shape=(4, 4, 2))
    >>> grid.index_to_world(np.array([[1, 2, 1]]))
    array([[0.5, 1. , 0.5]])
    """

    origin: tuple[float, float, float]
    voxel_size: float
    shape: tuple[int, int, int]

    def __post_init__(self):
        object.__setattr__(self, "origin", tuple(float(v) for v in self.origin))
        object.__setattr__(self, "shape", tuple(int(v) for v in self.shape))
        object.__setattr__(self, "voxel_size", float(self.voxel_size))
        if len(self.origin) != 3 or len(self.shape) != 3:
            raise ParameterError("a VoxelGrid needs a 3-vector origin and a 3-vector shape — give three values each",
                                 parameter="shape")
        if not (self.voxel_size > 0 and math.isfinite(self.voxel_size)):
            raise ParameterError(f"voxel_size must be a positive number of mm, got {self.voxel_size} — give the "
                                 "voxel edge in mm", parameter="voxel_size")
        if min(self.shape) < 2:
            raise ParameterError(f"shape {self.shape} has fewer than 2 nodes along an axis — give at least 2 per "
                                 "axis", parameter="shape")

    @classmethod
    def around_bounds(cls, bounds, padding, *, resolution=None, voxel_size=None):
        """Grid over an axis-aligned box padded on every side.

        Parameters
        ----------
        bounds : (2, 3) float, mm
            Lower and upper corner of the box to cover.
        padding : float, mm
            Margin added on every side before the voxel size is fixed.
        resolution : int, optional
            Number of voxels along the longest axis of the padded box (plus
            the 3 extra voxels on each side that every grid gets).
        voxel_size : float, optional
            Voxel size in mm; overrides ``resolution``.

        Returns
        -------
        VoxelGrid
            Padded by ``padding`` plus 3 voxels on every side.
        """
        bounds = np.asarray(bounds, dtype=np.float64)
        extent = bounds[1] - bounds[0] + 2.0 * padding
        if voxel_size is None:
            if resolution is None or int(resolution) < 8:
                raise ParameterError(f"resolution must be an integer of at least 8, got {resolution} — give 128 "
                                     "to 512", parameter="resolution")
            voxel_size = float(extent.max()) / (int(resolution) - 7)
        h = float(voxel_size)
        if not (h > 0 and math.isfinite(h)):
            raise ParameterError(f"voxel_size must be a positive number of mm, got {voxel_size} — give the voxel "
                                 "edge in mm", parameter="voxel_size")
        # nodes: the voxels over the box (an extent of a whole number of voxels, give or take rounding, takes no
        # extra one), 3 more on each side, and the last node; the grid is centred on the box
        counts = np.ceil(extent / h - 1e-9).astype(np.int64) + 7
        centre = 0.5 * (bounds[0] + bounds[1])
        origin = centre - 0.5 * (counts - 1) * h
        return cls(origin=tuple(origin), voxel_size=h, shape=tuple(int(c) for c in counts))

    @property
    def num_voxels(self) -> int:
        """Total number of nodes."""
        return int(np.prod(np.asarray(self.shape, dtype=np.int64)))

    @property
    def origin_array(self) -> np.ndarray:
        """``origin`` as a (3,) float64 array, mm."""
        return np.asarray(self.origin, dtype=np.float64)

    @property
    def upper(self) -> np.ndarray:
        """World position of the last node, (3,) float64, mm."""
        return self.origin_array + self.voxel_size * (np.asarray(self.shape) - 1)

    def index_to_world(self, index) -> np.ndarray:
        """Node indices (or fractional indices) to world positions.

        Parameters
        ----------
        index : (n, 3) int or float
            Node indices, in (x, y, z) order.

        Returns
        -------
        (n, 3) float64, mm
        """
        return self.origin_array + self.voxel_size * np.asarray(index, dtype=np.float64)

    def world_to_index(self, points) -> np.ndarray:
        """World positions to fractional node indices, (n, 3) float64."""
        return (np.asarray(points, dtype=np.float64) - self.origin_array) / self.voxel_size

    def axis_coordinates(self, axis: int) -> np.ndarray:
        """World coordinates of the nodes along one axis, (shape[axis],) float64, mm."""
        return self.origin[axis] + self.voxel_size * np.arange(self.shape[axis], dtype=np.float64)

    def node_positions(self, flat_indices) -> np.ndarray:
        """World positions of nodes given by flat (C-order) indices, (n, 3) float64, mm."""
        ijk = np.stack(np.unravel_index(np.asarray(flat_indices, dtype=np.int64), self.shape), axis=1)
        return self.index_to_world(ijk)

    def as_dict(self) -> dict:
        """JSON-ready description."""
        return {"origin": list(self.origin), "voxel_size": self.voxel_size, "shape": list(self.shape)}


def pack_mask(mask: np.ndarray) -> np.ndarray:
    """A boolean grid as bits: (ceil(size / 8),) uint8, C order (``unpack_mask`` gives it back).

    Examples
    --------
    >>> mask = np.zeros((3, 2, 5), bool)
    >>> mask[1, 0, 4] = mask[2, 1, 0] = True
    >>> bits = pack_mask(mask)
    >>> bits.nbytes, bool((unpack_mask(bits, mask.shape) == mask).all())
    (4, True)
    """
    return np.packbits(np.ascontiguousarray(mask, dtype=bool).reshape(-1))


def unpack_mask(bits: np.ndarray, shape) -> np.ndarray:
    """The (nx, ny, nz) C-ordered bool grid that ``pack_mask`` made ``bits`` of."""
    shape = tuple(int(n) for n in shape)
    return np.unpackbits(bits, count=math.prod(shape)).view(bool).reshape(shape)
