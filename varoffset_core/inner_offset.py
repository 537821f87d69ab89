"""The inner offset: the evaluation surface A_tot,2 of the paper's Figure 2.

The closed level set of the part's signed distance at depth
``min(depth, 0.4 · local thickness)`` inside the part. It is extracted on a
grid of its own over the part's bounding box, at half the main voxel size,
from the exact narrow-band distance (the band reaches past the deepest level),
so its position is right to well below one main voxel; the 0.4 cap keeps the
two sides of a thin wall apart.
"""

from __future__ import annotations

import numpy as np

from .decimation import decimate
from .errors import GeometryCheckError
from .grid import VoxelGrid
from .isosurface import marching_cubes_mesh
from .mesh_checks import shell_report
from .signed_distance import part_signed_distance

THICKNESS_SHARE = 0.4


def inner_offset_surface(part, depth: float, thickness_at, voxel_size: float, max_voxels: int,
                         target_faces: int, max_error: float):
    """Closed surface at a thickness-capped depth inside the part.

    Parameters
    ----------
    part : PartMesh
    depth : float, mm
        Requested depth.
    thickness_at : callable
        ``thickness_at(points (n, 3) mm) -> (n,) mm``.
    voxel_size : float, mm
        Voxel size of the main grid; this grid uses half of it when it fits in ``max_voxels``.
    max_voxels : int
    target_faces : int
        Decimation target.
    max_error : float, mm
        Decimation bound.

    Returns
    -------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
    grid : VoxelGrid
        The grid it was extracted on.

    Raises
    ------
    GeometryCheckError
        If no node lies that deep (walls too thin for the grid).
    """
    bounds = part.bounds
    h = 0.5 * voxel_size
    extent = bounds[1] - bounds[0]
    if np.prod(np.ceil(extent / h) + 7) > max_voxels:
        h = voxel_size
    grid = VoxelGrid.around_bounds(bounds, 0.0, voxel_size=h)
    band = depth / h + 2.0
    sd = part_signed_distance(part, grid, band_voxels=band, refine_limit=0.0)
    sdf = sd.sdf.ravel()
    field = np.full(sdf.shape, np.float32(h), dtype=np.float32)
    inside = np.flatnonzero(sdf < 0)
    if inside.size == 0:
        raise GeometryCheckError("no grid node lies inside the part for the inner offset — "
                                 "raise --resolution")
    local = np.minimum(depth, THICKNESS_SHARE * thickness_at(grid.node_positions(inside)))
    field[inside] = sdf[inside] + local.astype(np.float32)
    field = field.reshape(grid.shape)
    if not (field < 0).any():
        raise GeometryCheckError(f"the inner offset at {depth:g} mm (capped at 0.4 of the wall) falls between grid "
                                 "nodes everywhere — raise --resolution")
    vertices, faces = marching_cubes_mesh(field, grid)
    if len(faces) > target_faces:
        vertices, faces, _ = decimate(vertices, faces, target_faces, max_error)
    shells = shell_report(vertices, faces)
    if not shells.closed:
        raise GeometryCheckError("the inner offset is not closed — raise --resolution")
    return vertices, faces, grid
