"""The union of the offset spheres as a signed field (paper Section 5.3).

Instead of the paper's rasterization of every sphere along x, y and z, the
union is found by a separable lower-envelope transform of the power function
``p(x) = min_i |x - c_i|² - r_i²`` (Felzenszwalb & Huttenlocher), which costs
O(voxels) whatever the radii. Its zero level set is exactly the union's
boundary. Each sample lies on a grid line (``surface_samples.py``), so its
sphere enters the first pass along that line with its exact, off-node centre;
the other two passes run on the nodes. The transform also returns the
minimising sphere at every node, and the field is ``|x - c| - r`` of that
sphere: exact in sign everywhere, and at the zero level the distance to the
sphere that touches it (in general ``sqrt(p + r²) - r``), accurate to a small
fraction of a voxel near the surface.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .grid import VoxelGrid
from .lower_envelope import fill_sphere_labels, label_transform_axis, line_spheres, minimum_label_into
from .progress import report


SLABS = 16
"""Slabs of z planes the y- and z-line groups are computed in: their work grid is 1/16 of the grid."""
MIN_SLAB_PLANES = 8
"""Planes a slab has at least, so that small grids are not cut into slivers."""


@njit(cache=True, parallel=True)
def _sphere_distance_over_labels(labels, centres, radii, origin, h, shape):
    """``|x - c| - r`` (mm, float32) of the labelled sphere at every node, written over ``labels``; inf where none.

    ``labels`` (nx, ny, nz) int32 becomes the field: each node's label is read before its value is written to
    the same four bytes, and no node reads another's, so the field needs no grid of its own. Returns the
    float32 view.
    """
    out = labels.view(np.float32)
    nx, ny, nz = shape[0], shape[1], shape[2]
    for i in prange(nx):
        px = origin[0] + h * i
        for j in range(ny):
            py = origin[1] + h * j
            for k in range(nz):
                lab = labels[i, j, k]
                if lab < 0:
                    out[i, j, k] = np.inf
                    continue
                dx = px - centres[lab, 0]
                dy = py - centres[lab, 1]
                dz = origin[2] + h * k - centres[lab, 2]
                out[i, j, k] = np.sqrt(dx * dx + dy * dy + dz * dz) - radii[lab]
    return out


def sphere_union_field(grid: VoxelGrid, samples, radii, progress=None) -> np.ndarray:
    """Signed field of the union of one sphere per sample.

    Parameters
    ----------
    grid : VoxelGrid
    samples : SurfaceSamples
        Sphere centres; each lies on the grid line given by ``samples.line``.
    radii : (N,) float, mm
    progress : callable, optional

    Returns
    -------
    (nx, ny, nz) float32, mm
        Negative inside the union, ``|x - c| - r`` of the sphere of least power.

    Examples
    --------
    >>> from varoffset_core.surface_samples import SurfaceSamples
    >>> grid = VoxelGrid(origin=(0, 0, 0), voxel_size=1.0, shape=(9, 9, 9))
    >>> s = SurfaceSamples(np.array([[4.5, 4.0, 4.0]]), np.array([[1.0, 0, 0]]), np.array([0]),
    ...                    np.array([0], np.int8), np.array([[4, 4]]))
    >>> field = sphere_union_field(grid, s, np.array([2.0]))
    >>> float(field[4, 4, 4]), float(field[8, 4, 4])
    (-1.5, 1.5)
    """
    h = grid.voxel_size
    shape = grid.shape
    radii = np.asarray(radii, dtype=np.float64)
    # the power transform in voxel units: parabola heights -r², centres at the nodes of the sample's line
    # (its indices there, exact integers) and off-node along it
    heights = -(radii / h) ** 2
    centres = (samples.points - grid.origin_array) / h
    line = np.asarray(samples.line, dtype=np.int64).reshape(-1, 2)
    for axis in range(3):
        sel = samples.axis == axis
        others = [a for a in range(3) if a != axis]
        centres[sel, others[0]] = line[sel, 0]
        centres[sel, others[1]] = line[sel, 1]

    def spheres(axis):
        sel = samples.axis == axis
        return line_spheres(axis, line[sel], centres[sel, axis], heights[sel], np.flatnonzero(sel))

    # A minimum over spheres splits into minima over groups, and each group needs one pass per axis, its
    # first along its samples' lines. The samples on x-lines (x, then y) and on y-lines (y, then x) are
    # merged once both have covered x and y and share the z pass; those on z-lines take z, x, y alone.
    # Only labels are kept: the power at a node is that of its labelled sphere. The y- and z-line groups
    # never need a whole grid of their own: their passes along x and y stay within planes of constant z,
    # and the z-lines' first pass can be evaluated on any range of z, so they are computed slab by slab
    # of z planes and merged into the one grid of labels.
    nx, ny, nz = shape
    labels = fill_sphere_labels(spheres(0), np.empty(shape, np.int32))
    label_transform_axis(labels, centres, heights, 1)
    planes = max(MIN_SLAB_PLANES, -(-nz // SLABS))
    work = np.empty(nx * ny * min(planes, nz), np.int32)

    def merge_slabs(group, axes):
        for z0 in range(0, nz, planes):
            slab = work[:nx * ny * min(planes, nz - z0)].reshape(nx, ny, -1)
            fill_sphere_labels(group, slab, corner=(0, 0, z0))
            for axis in axes:
                label_transform_axis(slab, centres, heights, axis, shift=(0, 0, z0))
            minimum_label_into(labels[:, :, z0:z0 + slab.shape[2]], slab, centres, heights, shift=(0, 0, z0))

    merge_slabs(spheres(1), (0,))
    report(progress, "offset_field", 0.4)
    label_transform_axis(labels, centres, heights, 2)
    merge_slabs(spheres(2), (0, 1))
    del work
    report(progress, "offset_field", 0.8)
    field = _sphere_distance_over_labels(labels, np.ascontiguousarray(samples.points), radii, grid.origin_array, h,
                                         np.asarray(shape, dtype=np.int64))
    report(progress, "offset_field", 1.0)
    return field
