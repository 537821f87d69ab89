"""Test parts built with build123d, in millimetres, and their known geometry.

Every builder returns ``(trimesh.Trimesh, info)`` where ``info`` holds the
dimensions the tests check against.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

TESSELLATION_MM = 0.01


def _to_trimesh(shape) -> trimesh.Trimesh:
    vertices, triangles = shape.tessellate(TESSELLATION_MM, 0.1)
    mesh = trimesh.Trimesh(np.array([tuple(v) for v in vertices], dtype=np.float64),
                           np.asarray(triangles, dtype=np.int64), process=True)
    assert mesh.is_watertight, "fixture tessellation is not watertight"
    return mesh


@functools.lru_cache(maxsize=None)
def u_shape(wall: float = 2.0):
    """The paper's U-shape: 60 mm between the flanks, 50 mm high, 50 mm deep (along y).

    The base spans x in [-30 - wall, 30 + wall], z in [0, wall]; the flanks rise
    to z = 50 on the outside of x = ±30.
    """
    from build123d import Box, Pos

    depth, height, gap = 50.0, 50.0, 60.0
    outer = gap + 2 * wall
    base = Pos(0, 0, wall / 2) * Box(outer, depth, wall)
    left = Pos(-(gap / 2 + wall / 2), 0, height / 2) * Box(wall, depth, height)
    right = Pos(gap / 2 + wall / 2, 0, height / 2) * Box(wall, depth, height)
    solid = base + left + right
    return _to_trimesh(solid), {"wall": wall, "gap": gap, "height": height, "depth": depth}


@functools.lru_cache(maxsize=None)
def rib_section(rib: float = 2.0, gaps: tuple = (6.0, 8.0), height: float = 20.0, plate: float = 2.0,
                length: float = 40.0, margin: float = 10.0):
    """Ribs on a plate, extruded along y.

    Ribs ``rib`` thick and ``height`` tall above a plate ``plate`` thick; the
    clear gaps between neighbouring ribs are ``gaps``; the plate extends
    ``margin`` beyond the outer ribs. Returns the rib x-ranges and gap centres.
    """
    from build123d import Box, Pos

    xs = [0.0]
    for g in gaps:
        xs.append(xs[-1] + rib + g)
    centre = 0.5 * (xs[0] + xs[-1])
    xs = [x - centre for x in xs]
    width = (xs[-1] - xs[0]) + rib + 2 * margin
    solid = Pos(0, 0, plate / 2) * Box(width, length, plate)
    for x in xs:
        solid = solid + Pos(x, 0, plate + height / 2) * Box(rib, length, height)
    ribs = [(x - rib / 2, x + rib / 2) for x in xs]
    gap_centres = [0.5 * (ribs[i][1] + ribs[i + 1][0]) for i in range(len(ribs) - 1)]
    return _to_trimesh(solid), {"rib": rib, "gaps": gaps, "height": height, "plate": plate, "length": length,
                                "ribs": ribs, "gap_centres": gap_centres, "width": width}


@functools.lru_cache(maxsize=None)
def stepped_plate(thin: float = 1.5, thick: float = 5.0, width: float = 60.0, length: float = 60.0):
    """A plate whose thickness steps from ``thin`` (x < 0) to ``thick`` (x > 0), bottom at z = 0."""
    from build123d import Box, Pos

    solid = Pos(-width / 4, 0, thin / 2) * Box(width / 2, length, thin) \
        + Pos(width / 4, 0, thick / 2) * Box(width / 2, length, thick)
    return _to_trimesh(solid), {"thin": thin, "thick": thick, "width": width, "length": length}


@functools.lru_cache(maxsize=None)
def box_with_bore_and_corner(size: float = 40.0, bore_radius: float = 5.0, step: float = 20.0):
    """A block with a through bore along z and a 90° concave corner (an L step).

    The block spans [-size/2, size/2] in x and y and [0, size] in z; the quadrant
    x > 0, z > step is removed, leaving a concave edge along y at (0, step). The
    bore of ``bore_radius`` runs along z through (x, y) = (-size/4, 0).
    """
    from build123d import Box, Cylinder, Pos

    block = Pos(0, 0, size / 2) * Box(size, size, size)
    notch = Pos(size / 4, 0, step + (size - step) / 2) * Box(size / 2, size + 2, size - step)
    bore = Pos(-size / 4, 0, size / 2) * Cylinder(bore_radius, size + 2)
    solid = block - notch - bore
    return _to_trimesh(solid), {"size": size, "bore_radius": bore_radius, "bore_axis": (-size / 4, 0.0),
                                "corner": (0.0, step)}


def rotated(mesh: trimesh.Trimesh, degrees: float, axis=(0.0, 1.0, 0.0)) -> trimesh.Trimesh:
    """A copy rotated about an axis through the origin (to make the grid meet faces at an angle)."""
    out = mesh.copy()
    out.apply_transform(trimesh.transformations.rotation_matrix(np.radians(degrees), axis))
    return out
