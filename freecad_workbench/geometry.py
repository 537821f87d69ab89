"""Between FreeCAD objects and triangle arrays: tessellation, meshes, the offset solid.

Coordinates are FreeCAD's global millimetres throughout; arrays are
``vertices`` (n, 3) float64 mm and ``faces`` (m, 3) int64, counter-clockwise
seen from outside.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

import FreeCAD
import Mesh
import MeshPart
import Part

from .errors import SelectionError
from .parameters import AUTO_DEFLECTION_VOXELS, SEWING_TOLERANCE_VOXELS

NEEDLE_EDGE_VOXELS = 1e-3
"""Edges shorter than this many voxels are collapsed before the solid is built."""
CAP_ANGLE_DEG = 179.9
"""Triangles with an angle above this are caps (a vertex on the opposite edge): their long edge is swapped."""
DEGENERATE_HEIGHT_VOXELS = 1e-6
"""A triangle lower than this (twice its area over its longest edge, in voxels) is degenerate."""


def _label(obj) -> str:
    return f"{obj.Label!r}" if obj.Label == obj.Name else f"{obj.Label!r} ({obj.Name})"


def source_geometry(obj):
    """The solid geometry of a selected object, in global coordinates.

    Parameters
    ----------
    obj : App.DocumentObject
        A ``Part::Feature`` or subtype (PartDesign body or feature, Part
        primitive, a link to one) or a ``Mesh::Feature``.

    Returns
    -------
    Part.Shape (a compound of its solids) or Mesh.Mesh (closed)

    Raises
    ------
    SelectionError
        Not a solid, an open solid or mesh, or an object without geometry.
    """
    if obj.isDerivedFrom("Mesh::Feature"):
        mesh = obj.Mesh.copy()
        if mesh.CountFacets == 0:
            raise SelectionError(f"mesh {_label(obj)} has no triangles — select a closed mesh or a solid")
        if not mesh.isSolid():
            raise SelectionError(f"mesh {_label(obj)} is not closed, so it has no inside — repair it (Mesh "
                                 "workbench: Analyze, Evaluate and repair mesh) or select a solid")
        return mesh
    try:
        shape = Part.getShape(obj)
    except Exception as exc:  # Part.getShape raises plain Exception subclasses of several kinds
        raise SelectionError(f"{_label(obj)} ({obj.TypeId}) has no shape ({exc}) — select a solid: a Part or "
                             "PartDesign body, or a closed mesh") from exc
    if shape.isNull() or not shape.Solids:
        kind = "an empty shape" if shape.isNull() else f"a {shape.ShapeType.lower()} without solids"
        raise SelectionError(f"{_label(obj)} ({obj.TypeId}) is not a solid but {kind} — select a solid: a Part or "
                             "PartDesign body, or a closed mesh")
    for solid in shape.Solids:
        if not solid.isClosed():
            raise SelectionError(f"{_label(obj)} holds an open solid — repair it (Part: Check geometry) first")
    return Part.Compound([s.copy(True, False) for s in shape.Solids])


def auto_linear_deflection(geometries, resolution: int, voxel_size: float | None) -> float:
    """A linear deflection of ``AUTO_DEFLECTION_VOXELS`` voxels (mm).

    The grid spans the part plus the offset, so its voxel is at least the part's
    longest side over ``resolution``; a tenth of that is a tenth of a voxel or less.
    """
    if voxel_size:
        return AUTO_DEFLECTION_VOXELS * voxel_size
    box = FreeCAD.BoundBox()
    for g in geometries:
        box.add(g.BoundBox)
    return AUTO_DEFLECTION_VOXELS * max(box.XLength, box.YLength, box.ZLength) / resolution


def mesh_arrays(mesh) -> tuple:
    """``(vertices (n, 3) float64 mm, faces (m, 3) int64)`` of a ``Mesh.Mesh``."""
    points, facets = mesh.Topology
    vertices = np.array(points, dtype=np.float64).reshape(-1, 3)
    faces = np.array(facets, dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def tessellate(geometries, linear_deflection: float, angular_deflection_deg: float) -> tuple:
    """One triangle mesh of several solids and meshes.

    Parameters
    ----------
    geometries : list of Part.Shape or Mesh.Mesh
        From ``source_geometry``.
    linear_deflection : float, mm
    angular_deflection_deg : float, degrees

    Returns
    -------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
    """
    all_vertices, all_faces, offset = [], [], 0
    for geometry in geometries:
        if isinstance(geometry, Mesh.Mesh):
            mesh = geometry
        else:
            mesh = MeshPart.meshFromShape(Shape=geometry, LinearDeflection=float(linear_deflection),
                                          AngularDeflection=math.radians(angular_deflection_deg), Relative=False)
        vertices, faces = mesh_arrays(mesh)
        all_vertices.append(vertices)
        all_faces.append(faces + offset)
        offset += len(vertices)
    return np.concatenate(all_vertices), np.concatenate(all_faces)


def mesh_from_arrays(vertices, faces):
    """A ``Mesh.Mesh`` of ``vertices`` (n, 3) mm and ``faces`` (m, 3), keeping the indices as they are.

    (``Mesh.Mesh(list of corner points)`` matches corners by coordinates and
    can split or merge vertices, which opens a closed mesh.)
    """
    points = list(itertools.starmap(FreeCAD.Vector, np.asarray(vertices, dtype=np.float64).tolist()))
    facets = list(map(tuple, np.asarray(faces, dtype=np.int64).tolist()))
    mesh = Mesh.Mesh()
    mesh.addFacets((points, facets))
    return mesh


def degenerate_count(mesh, voxel_size: float) -> int:
    """Triangles of ``mesh`` lower than ``DEGENERATE_HEIGHT_VOXELS`` voxels."""
    vertices, faces = mesh_arrays(mesh)
    corners = vertices[faces]
    edges = np.roll(corners, -1, axis=1) - corners
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    double_area = np.linalg.norm(np.cross(edges[:, 0], edges[:, 1]), axis=1)
    return int((double_area < DEGENERATE_HEIGHT_VOXELS * voxel_size * longest).sum())


def repaired_mesh(vertices, faces, voxel_size: float):
    """The mesh without needles and, where that helps, without caps; still closed.

    Edges shorter than ``NEEDLE_EDGE_VOXELS`` voxels are collapsed
    (``Mesh.removeNeedles``); then caps are swapped away (``Mesh.fixCaps``)
    unless that leaves more degenerate triangles than before (on flat regions a
    swap can make new ones).
    """
    mesh = mesh_from_arrays(vertices, faces)
    mesh.removeNeedles(NEEDLE_EDGE_VOXELS * voxel_size)
    before = degenerate_count(mesh, voxel_size)
    if before:
        swapped = mesh.copy()
        swapped.fixCaps(math.radians(CAP_ANGLE_DEG), 0.0)
        if swapped.isSolid() and degenerate_count(swapped, voxel_size) < before:
            mesh = swapped
    return mesh


def solid_from_mesh(vertices, faces, voxel_size: float) -> tuple:
    """The offset solid of a closed triangle mesh.

    Degenerate triangles go first (``repaired_mesh``): ``makeShapeFromMesh``
    drops triangles with very short edges, which opens the shell, and turns
    zero-area ones into self-intersecting wires. The triangles
    become planar faces that share their edges (vertex tolerance
    ``SEWING_TOLERANCE_VOXELS`` voxels, far below a quarter of the slit width,
    so the slits stay open), the faces of each connected piece a shell, each shell
    a solid, checked with ``isClosed()`` and ``isValid()``. No sewing: on offset
    meshes, whose slit walls lie a voxel apart, ``BRepBuilderAPI_Sewing`` takes
    many minutes at 100k triangles.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    voxel_size : float, mm

    Returns
    -------
    shape : Part.Solid, Part.Compound of solids, or None
    status : str
        What was built, or why nothing was.
    """
    mesh = repaired_mesh(vertices, faces, voxel_size)
    if not mesh.isSolid():
        return None, "not built: the offset mesh is not closed after collapsing its shortest edges"
    components = mesh.getSeparateComponents() if mesh.countComponents() > 1 else [mesh]
    solids, dropped = [], 0
    for component in components:
        planar = Part.Shape()
        planar.makeShapeFromMesh(component.Topology, SEWING_TOLERANCE_VOXELS * voxel_size, False)
        dropped += component.CountFacets - len(planar.Faces)
        solid = Part.Solid(Part.Shell(planar.Faces))
        if solid.Volume < 0:
            solid.reverse()
        solids.append(solid)
    if dropped:
        return None, f"not built: {dropped} degenerate triangle(s) could not become faces"
    if not all(s.isClosed() for s in solids):
        return None, "not built: a shell of the offset is open"
    result = solids[0] if len(solids) == 1 else Part.Compound(solids)
    if not result.isValid():
        return None, "not built: the solid is not valid (Part: Check geometry tells more)"
    return result, f"built: {len(solids)} solid(s), {len(result.Faces)} faces"
