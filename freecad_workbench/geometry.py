"""Between FreeCAD objects and triangle arrays: tessellation, meshes, the offset solid.

Coordinates are FreeCAD's global millimetres throughout; arrays are
``vertices`` (n, 3) float64 mm and ``faces`` (m, 3) int64, counter-clockwise
seen from outside.
"""

from __future__ import annotations

import math

import numpy as np

import FreeCAD
import Mesh
import MeshPart
import Part

from .errors import SelectionError
from .parameters import AUTO_DEFLECTION_VOXELS, SEWING_TOLERANCE_VOXELS

DEGENERATE_EPSILON_VOXELS = 1e-6
"""Tolerance of ``Mesh.fixDegenerations``, in voxels: only triangles that are (nearly) lines or points go."""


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
    """A ``Mesh.Mesh`` of ``vertices`` (n, 3) mm and ``faces`` (m, 3)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    return Mesh.Mesh(vertices[faces].reshape(-1, 3).tolist())


def solid_from_mesh(vertices, faces, voxel_size: float) -> tuple:
    """The offset solid of a closed triangle mesh.

    Degenerate triangles are collapsed, the triangles become planar faces sewn
    with a tolerance of ``SEWING_TOLERANCE_VOXELS`` voxels (far below a quarter of
    the slit width, so slits stay open), and each closed shell becomes a solid.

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
    mesh = mesh_from_arrays(vertices, faces)
    mesh.fixDegenerations(DEGENERATE_EPSILON_VOXELS * voxel_size)
    mesh.removeDuplicatedFacets()
    if not mesh.isSolid():
        return None, "not built: the offset mesh is not closed after collapsing degenerate triangles"
    shape = Part.Shape()
    shape.makeShapeFromMesh(mesh.Topology, SEWING_TOLERANCE_VOXELS * voxel_size, True)
    solids = []
    for shell in shape.Shells:
        solid = Part.Solid(shell)
        if solid.Volume < 0:
            solid.reverse()
        solids.append(solid)
    if not solids:
        return None, "not built: sewing the triangles gave no shell"
    result = solids[0] if len(solids) == 1 else Part.Compound(solids)
    if not all(s.isClosed() for s in solids):
        return None, "not built: a sewn shell is open"
    if not result.isValid():
        return None, "not built: the sewn solid is not valid (Part: Check geometry tells more)"
    return result, f"built: {len(solids)} solid(s), {len(result.Faces)} faces"
