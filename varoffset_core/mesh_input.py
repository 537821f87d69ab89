"""Reading the part and preparing it for the pipeline.

Units are millimetres. Units stored in the file (3MF, STEP) are honoured
first; ``scale`` then multiplies the coordinates (a part drawn in metres gets
``scale=1000``). The prepared part has every body wound consistently and
oriented outward, which the shape diameter rays and the sign of the distance
rely on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
import os
import warnings

import numpy as np

from .bvh import corner_bounds, triangle_centroids
from .errors import InputError, ParameterError
from .mesh_edges import edge_table

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".3mf")
STEP_SUFFIXES = (".step", ".stp")
STEP_LINEAR_TOLERANCE_MM = 0.01
STEP_RELATIVE_TOLERANCE = 1.0 / 2000.0
STEP_ANGULAR_TOLERANCE_RAD = 0.1
SMALL_PART_MM = 1.0
LARGE_PART_MM = 10_000.0
INCH_LIKE_MM = 10.0
FILE_UNITS_PREFIX = "mm (from "
MERGE_DIGITS = 8

_UNIT_TO_MM = {
    "micron": 1e-3, "microns": 1e-3, "micrometer": 1e-3, "micrometers": 1e-3,
    "millimeter": 1.0, "millimeters": 1.0, "millimetre": 1.0, "millimetres": 1.0, "mm": 1.0,
    "centimeter": 10.0, "centimeters": 10.0, "cm": 10.0,
    "meter": 1000.0, "meters": 1000.0, "metre": 1000.0, "m": 1000.0,
    "inch": 25.4, "inches": 25.4, "in": 25.4,
    "foot": 304.8, "feet": 304.8, "ft": 304.8,
}


class PartScaleWarning(UserWarning):
    """The part's size suggests its coordinates are not in millimetres."""


@dataclass
class PartMesh:
    """The part as the pipeline sees it.

    Attributes
    ----------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
        Counter-clockwise seen from outside, every body oriented outward.
    face_normals : (m, 3) float64
        Unit outward normals.
    body_of_face : (m,) int64
        Connected body (by shared edges) of each face.
    body_bounds : list of (2, 3) float64, mm
        Bounding box of each body.
    watertight : bool
        Every edge shared by exactly two consistently wound faces.
    boundary_edges : int
        Edges used by one face only.
    units : str
        Where the millimetres came from, e.g. ``"mm (assumed)"``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_normals: np.ndarray
    body_of_face: np.ndarray
    body_bounds: list
    watertight: bool
    boundary_edges: int
    units: str = "mm (assumed)"
    flipped_bodies: int = 0
    source: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def n_bodies(self) -> int:
        """Number of connected bodies."""
        return len(self.body_bounds)

    @cached_property
    def triangles(self) -> np.ndarray:
        """(m, 3, 3) float64 corner positions, mm (gathered once)."""
        return np.ascontiguousarray(self.vertices[self.faces])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64 bounding box of the vertices used by faces, mm."""
        used = self.vertices[used_vertices(self.faces, len(self.vertices))]
        return np.stack([used.min(axis=0), used.max(axis=0)])

    def to_trimesh(self):
        """The prepared part as a ``trimesh.Trimesh`` (no processing)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def load_part_file(path) -> tuple:
    """Read a part file into a ``trimesh.Trimesh`` in millimetres.

    Parameters
    ----------
    path : str or os.PathLike
        STL, OBJ, PLY, OFF, 3MF (through trimesh) or STEP (through build123d).

    Returns
    -------
    mesh : trimesh.Trimesh
    units : str
        E.g. ``"mm (from 3MF: inch)"`` or ``"mm (assumed)"``.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if not os.path.exists(path):
        raise InputError(f"input file {path!r} does not exist — check the path")
    if os.path.isdir(path):
        raise InputError(f"input {path!r} is a directory — give a mesh or STEP file")
    if os.path.getsize(path) == 0:
        raise InputError(f"input file {path!r} is empty — give a mesh with triangles")
    if suffix in STEP_SUFFIXES:
        return _load_step(path)
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"input {path!r} has an unknown extension {suffix or '(none)'!r} — use one of "
                         + ", ".join(MESH_SUFFIXES + STEP_SUFFIXES))
    import trimesh

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(path, force=None, process=False)
    except Exception as exc:
        raise InputError(f"cannot read {path!r} as {suffix[1:].upper()} ({type(exc).__name__}: {exc}) — "
                         "check that the file is a valid mesh") from exc
    units = "mm (assumed)"
    factor = 1.0
    file_units = (getattr(loaded, "metadata", {}) or {}).get("units") or getattr(loaded, "units", None)
    if suffix == ".3mf":
        name = str(file_units or "millimeter").lower()
        if name not in _UNIT_TO_MM:
            raise InputError(f"3MF file {path!r} declares unknown units {name!r} — re-export it in millimetres")
        factor = _UNIT_TO_MM[name]
        units = f"{FILE_UNITS_PREFIX}3MF: {name})"
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InputError(f"{path!r} holds no geometry — give a mesh with triangles")
        mesh = loaded.to_geometry()
    else:
        mesh = loaded
    if not isinstance(mesh, trimesh.Trimesh) or len(getattr(mesh, "faces", [])) == 0:
        raise InputError(f"{path!r} holds no triangles (a point cloud or empty mesh?) — give a surface mesh")
    if factor != 1.0:
        mesh = trimesh.Trimesh(mesh.vertices * factor, mesh.faces, process=False)
    return mesh, units


def _load_step(path):
    try:
        import build123d
    except ImportError as exc:
        raise InputError("reading STEP needs build123d, which is not installed — "
                         "install the extra: pip install 'varoffset[step]'") from exc
    import trimesh

    try:
        shape = build123d.import_step(path)
    except Exception as exc:
        raise InputError(f"cannot read {path!r} as STEP ({type(exc).__name__}: {exc}) — "
                         "check that the file is a valid STEP file") from exc
    solids = shape.solids()
    if not solids:
        raise InputError(f"STEP file {path!r} holds no solid — export the part as a solid body")
    meshes = []
    for solid in solids:
        box = solid.bounding_box()
        extent = max(box.size.X, box.size.Y, box.size.Z)
        tolerance = max(STEP_LINEAR_TOLERANCE_MM, STEP_RELATIVE_TOLERANCE * extent)
        vertices, triangles = solid.tessellate(tolerance, STEP_ANGULAR_TOLERANCE_RAD)
        if len(triangles) == 0:
            continue
        meshes.append(trimesh.Trimesh(np.array([tuple(v) for v in vertices], dtype=np.float64),
                                      np.asarray(triangles, dtype=np.int64), process=True))
    if not meshes:
        raise InputError(f"STEP file {path!r} tessellated to no triangles — check the solids")
    return trimesh.util.concatenate(meshes), f"{FILE_UNITS_PREFIX}STEP)"


def prepare_part(mesh, scale: float = 1.0, units: str = "mm (assumed)", source: str = "") -> PartMesh:
    """Validate, scale, clean and orient a mesh for the pipeline.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Vertices in mm before ``scale``.
    scale : float
        Multiplies the coordinates.
    units : str
        Description of the units, kept in the report; one that starts with
        ``FILE_UNITS_PREFIX`` (the file stated its units, which
        ``load_part_file`` has applied) gets a warning when ``scale`` is not 1.
    source : str
        Name of the input, for messages.

    Returns
    -------
    PartMesh

    Raises
    ------
    InputError
        No triangles, or coordinates that are not finite.

    Examples
    --------
    >>> import trimesh
    >>> part = prepare_part(trimesh.creation.box((10, 10, 10)))
    >>> part.n_bodies, part.watertight
    (1, True)
    """
    import trimesh

    if not (np.isfinite(scale) and scale > 0):
        raise ParameterError(f"--scale must be a positive number, got {scale}")
    name = source or "the input"
    if scale != 1.0 and units.startswith(FILE_UNITS_PREFIX):
        warnings.warn(f"{name} states its units, which are applied already ({units}), and --scale {scale:g} "
                      "multiplies them again — leave --scale out unless the file's units are wrong",
                      PartScaleWarning, stacklevel=2)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[0] == 0 or faces.shape[1] != 3:
        raise InputError(f"{name} has no triangles — give a surface mesh")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{name} has faces that index missing vertices — repair or re-export the mesh")
    bad = ~np.isfinite(vertices[used_vertices(faces, len(vertices))]).all(axis=1)
    if bad.any():
        raise InputError(f"{name} has {int(bad.sum())} vertices with NaN or infinite coordinates — "
                         "repair or re-export the mesh")
    vertices, faces = merge_coincident_vertices(vertices * float(scale), faces)
    clean = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    keep = clean.nondegenerate_faces(height=1e-12 * max(float(np.ptp(clean.vertices, axis=0).max()), 1e-300))
    if not keep.all():
        clean.update_faces(keep)
        clean.remove_unreferenced_vertices()
    if len(clean.faces) == 0:
        raise InputError(f"{name} has only degenerate (zero-area) triangles — give a surface mesh")
    faces = np.asarray(clean.faces, dtype=np.int64)
    vertices = np.asarray(clean.vertices, dtype=np.float64)

    edges = edge_table(faces, len(vertices))
    body_of_face = trimesh.graph.connected_component_labels(_face_pairs(edges), node_count=len(faces))
    n_bodies = int(body_of_face.max()) + 1
    faces, flipped = _orient_bodies(vertices, faces, body_of_face, n_bodies, edges)
    normals = np.asarray(trimesh.Trimesh(vertices, faces, process=False).face_normals, dtype=np.float64)
    boundary = int((edges.uses == 1).sum())
    face_lower, face_upper = corner_bounds(vertices[faces])
    by_body = np.argsort(body_of_face, kind="stable")
    starts = np.searchsorted(body_of_face[by_body], np.arange(n_bodies))
    lower = np.minimum.reduceat(face_lower[by_body], starts, axis=0)
    upper = np.maximum.reduceat(face_upper[by_body], starts, axis=0)
    bounds = [np.stack([lower[b], upper[b]]) for b in range(n_bodies)]
    extents = upper.max(axis=0) - lower.min(axis=0)
    warning = unit_warning(extents)
    if warning:
        warnings.warn(f"{name} {warning}", PartScaleWarning, stacklevel=2)
    return PartMesh(vertices=vertices, faces=faces, face_normals=normals, body_of_face=body_of_face,
                    body_bounds=bounds, watertight=bool((edges.uses == 2).all()), boundary_edges=boundary,
                    units=units, flipped_bodies=flipped, source=source)


def merge_coincident_vertices(vertices, faces, digits: int = MERGE_DIGITS):
    """One vertex for each group of vertices that agree to ``digits`` decimals; unreferenced ones dropped.

    The same result as trimesh's ``merge_vertices`` (kept vertices in order of first use, the
    first of each group), which ``Trimesh(process=True)`` runs; that sorts rows viewed as raw
    bytes, this ``lexsort``s the three integer columns: 0.46–0.60 s against 0.20 s for the
    606k corners of a 202k-triangle STL.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    vertices : (n', 3) float64, mm
    faces : (m, 3) int64

    Examples
    --------
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 1e-12], [5, 5, 5]], float)
    >>> merged_v, merged_f = merge_coincident_vertices(v, np.array([[0, 1, 2], [3, 2, 1]]))
    >>> len(merged_v), merged_f.tolist()
    (3, [[0, 1, 2], [1, 2, 1]])
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    kept = np.flatnonzero(used_vertices(faces, len(vertices)))
    key = np.round(vertices[kept] * 10.0 ** digits).astype(np.int64)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))
    key = key[order]
    starts = np.empty(len(key), bool)
    starts[:1] = True
    np.any(key[1:] != key[:-1], axis=1, out=starts[1:])
    group_sorted = np.cumsum(starts) - 1
    first = order[starts]
    by_first = np.argsort(first, kind="stable")
    rank = np.empty_like(by_first)
    rank[by_first] = np.arange(by_first.size)
    new_index = np.zeros(len(vertices), np.int64)
    new_index[kept[order]] = rank[group_sorted]
    return vertices[kept[first[by_first]]], new_index[faces]


def used_vertices(faces, n_vertices: int) -> np.ndarray:
    """(n,) bool: vertices referenced by a face."""
    used = np.zeros(int(n_vertices), bool)
    used[np.asarray(faces).ravel()] = True
    return used


def unit_warning(extents) -> str:
    """Why a part's size suggests it is not in millimetres, or an empty string.

    Parameters
    ----------
    extents : (3,) float
        Bounding box size in (assumed) mm.

    Returns
    -------
    str
        A message naming ``--scale`` when the largest extent is under 1 mm or
        over 10 000 mm, or when the part is under 10 mm and every extent is a
        whole number of sixteenths (it reads like inches); else ``""``.

    Examples
    --------
    >>> unit_warning([0.044, 0.014, 0.047])[:12]
    'is 0.047 mm '
    >>> unit_warning([145.3, 11.8, 129.8])
    ''
    """
    extents = np.asarray(extents, dtype=np.float64)
    largest = float(extents.max())
    if largest < SMALL_PART_MM:
        return (f"is {largest:.6g} mm across, which is unusual for a molded part — if its units are not "
                "millimetres, pass --scale (1000 if it is in metres, 25.4 if in inches)")
    if largest > LARGE_PART_MM:
        return (f"is {largest:.6g} mm across, which is unusual for a molded part — if its units are not "
                "millimetres, pass --scale (0.001 if it is in micrometres)")
    sixteenths = extents * 16.0
    if largest < INCH_LIKE_MM and np.all(np.abs(sixteenths - np.round(sixteenths)) <= 1e-4 * np.maximum(sixteenths, 1)):
        return (f"is {' x '.join(f'{e:g}' for e in extents)} mm, small and in whole sixteenths, which reads like "
                "inches — if it is in inches, pass --scale 25.4")
    return ""


def _face_pairs(edges) -> np.ndarray:
    """(k, 2) int64: the two faces of every edge used by exactly two faces."""
    corner_edge = edges.edge_of_corner.ravel()
    order = np.argsort(corner_edge, kind="stable")
    shared = edges.uses[corner_edge[order]] == 2
    return (order[shared] // 3).reshape(-1, 2)


def _orient_bodies(vertices, faces, body_of_face, n_bodies, edges):
    """Wind every body consistently and turn it outward (positive signed volume).

    ``edges`` is the edge table of ``faces``; flipping faces keeps their
    undirected edges, so it stays valid for the result."""
    import trimesh

    faces = faces.copy()
    same_direction = (edges.uses == 2) & (edges.forward_uses != 1)
    inconsistent_bodies = np.unique(body_of_face[same_direction[edges.edge_of_corner].any(axis=1)])
    for b in inconsistent_bodies:
        sel = np.flatnonzero(body_of_face == b)
        sub = trimesh.Trimesh(vertices, faces[sel], process=False)
        trimesh.repair.fix_winding(sub)
        faces[sel] = sub.faces
    corners = vertices[faces]
    face_centre = triangle_centroids(corners)
    centre = np.stack([np.bincount(body_of_face, face_centre[:, a], n_bodies) for a in range(3)], axis=1)
    centre /= np.maximum(np.bincount(body_of_face, minlength=n_bodies), 1)[:, None]
    tri = corners - centre[body_of_face][:, None, :]
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = np.bincount(body_of_face, weights=signed, minlength=n_bodies)
    inverted = np.flatnonzero(volume < 0)
    flip = np.isin(body_of_face, inverted)
    faces[flip] = faces[flip][:, ::-1]
    return faces, int(inverted.size)
