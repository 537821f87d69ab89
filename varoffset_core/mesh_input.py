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
import stat
import warnings

import numpy as np

from .bvh import corner_bounds, triangle_centroids
from .errors import AdviceWarning, InputError
from .mesh_edges import connected_components, edge_table
from .mesh_files import (OWN_READER_SUFFIXES, LoadedMesh, StlFormatError, as_trimesh, face_normals,
                         nondegenerate_faces, read_stl)

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".3mf")
STEP_SUFFIXES = (".step", ".stp")
STEP_LINEAR_TOLERANCE_MM = 0.01
STEP_RELATIVE_TOLERANCE = 1.0 / 2000.0
STEP_ANGULAR_TOLERANCE_RAD = 0.1
SMALL_PART_MM = 1.0
LARGE_PART_MM = 10_000.0
INCH_LIKE_MM = 10.0
SMALLEST_PART_MM = 1e-3
"""Parts smaller than this (1 µm) are refused: the vertex merge rounds to 1e-8 mm (``MERGE_DIGITS``)."""
LARGEST_PART_MM = 1e7
"""Parts larger than this (10 km) are refused."""
LARGEST_COORDINATE_MM = 1e9
"""Coordinates farther from the origin than this are refused: the merge's integer keys (1e-8 mm) would overflow."""
STEP_RETRY_TOLERANCES = (0.25, 4.0)
"""Factors of the linear tolerance tried again when OCCT leaves a face of a STEP solid without triangles."""
OPTIONAL_PACKAGES = {"lxml": "pip install lxml", "networkx": "pip install networkx",
                     "build123d": "pip install 'varoffset[step]'", "OCP": "pip install 'varoffset[step]'"}
"""How to install a module a file format needs (3MF: lxml and networkx; STEP: build123d and its OCP)."""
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


class PartScaleWarning(AdviceWarning):
    """The part's size suggests its coordinates are not in millimetres (``.mentions``: ``scale``)."""


class UntriangulatedFaceWarning(UserWarning):
    """Faces of a STEP solid that OCCT did not triangulate were left out."""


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
    body_of_face : (m,) int32
        Connected body (by shared edges) of each face.
    body_bounds : list of (2, 3) float64, mm
        Bounding box of each body.
    watertight : bool
        Every edge shared by exactly two consistently wound faces.
    boundary_edges : int
        Edges used by one face only.
    units : str
        Where the millimetres came from, e.g. ``"mm (assumed)"``.
    notes : list of str
        What reading the input changed or left out (the report's ``input.notes``).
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
    notes: list = field(default_factory=list)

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
        return as_trimesh(self.vertices, self.faces)


def load_part_file(path) -> tuple:
    """Read a part file into arrays in millimetres.

    Parameters
    ----------
    path : str or os.PathLike
        STL (read here), OBJ, PLY, OFF, 3MF (through trimesh; 3MF needs lxml and networkx) or
        STEP (through build123d).

    Returns
    -------
    mesh : LoadedMesh
        Vertices as the file gives them (an STL: one per corner); what reading changed or left
        out is in ``mesh.notes`` (which ``prepare_part`` keeps as ``PartMesh.notes``).
    units : str
        E.g. ``"mm (from 3MF: inch)"`` or ``"mm (assumed)"``.

    Raises
    ------
    InputError
        A missing path, not a regular file (a folder, a device, a FIFO), an empty file, an unknown
        extension, a file that does not parse, or a module the format needs that is not installed
        (the message gives the install command).
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"input file {path!r} does not exist — check the path") from None
    except OSError as exc:
        raise InputError(f"cannot open input {path!r} ({exc.strerror or exc}) — check the path and its "
                         "permissions") from None
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"input {path!r} is not a regular file ({_file_kind(info.st_mode)}) — give a mesh "
                         "or STEP file")
    if info.st_size == 0:
        raise InputError(f"input file {path!r} is empty — give a mesh with triangles")
    if suffix in STEP_SUFFIXES:
        return _load_step(path)
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"input {path!r} has an unknown extension {suffix or '(none)'!r} — use one of "
                         + ", ".join(MESH_SUFFIXES + STEP_SUFFIXES))
    if suffix in OWN_READER_SUFFIXES:  # STL, the one format read here
        return _load_stl(path), "mm (assumed)"
    if suffix == ".3mf":
        for module in ("lxml.etree", "networkx"):
            _require(module, "3MF")
    import trimesh

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(path, force=None, process=False)
    except ImportError as exc:
        raise _missing_module(exc, suffix[1:].upper()) from exc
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
    return LoadedMesh(np.asarray(mesh.vertices, np.float64) * factor, np.asarray(mesh.faces, np.int64)), units


def _load_stl(path: str) -> LoadedMesh:
    """An STL file's triangles (``mesh_files.read_stl``), or the InputError that says why there are none."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise InputError(f"cannot open input {path!r} ({exc.strerror or exc}) — check the path and its "
                         "permissions") from None
    try:
        vertices, faces = read_stl(data)
    except StlFormatError as exc:
        raise InputError(f"cannot read {path!r} as STL ({exc}) — check that the file is a valid mesh") from None
    if len(faces) == 0:
        raise InputError(f"{path!r} holds no triangles (a point cloud or empty mesh?) — give a surface mesh")
    return LoadedMesh(vertices, faces)


def _file_kind(mode: int) -> str:
    """What a non-regular file is, in words."""
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a plain file"


def _missing_module(exc: ImportError, fmt: str) -> InputError:
    """The InputError for a module that reading ``fmt`` needs and that is not installed."""
    import re

    found = re.search(r"No module named '([^']+)'", str(exc))
    name = getattr(exc, "name", None) or (found.group(1) if found else "")
    top = name.split(".")[0] or "(unknown)"
    install = OPTIONAL_PACKAGES.get(top, f"pip install {top}")
    return InputError(f"reading {fmt} needs the Python package {top}, which is not installed — install it: "
                      f"{install}")


def _require(module: str, fmt: str):
    """Import ``module`` for reading ``fmt``, or raise the InputError that names its install command."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if not getattr(exc, "name", None):
            exc.name = module
        raise _missing_module(exc, fmt) from exc


def _face_triangulation(face):
    """OCCT's triangulation of a ``TopoDS_Face`` and its location, or ``(None, None)`` when it has none."""
    from OCP.BRep import BRep_Tool
    from OCP.TopLoc import TopLoc_Location

    location = TopLoc_Location()
    poly = BRep_Tool.Triangulation_s(face, location)
    return (poly, location) if poly is not None else (None, None)


def _mesh_solid(solid, tolerance: float, angular_tolerance: float, fresh: bool) -> None:
    """Triangulate every face of a ``TopoDS_Shape`` (``fresh``: drop the triangulation it has first)."""
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepTools import BRepTools

    if fresh:
        BRepTools.Clean_s(solid)
    BRepMesh_IncrementalMesh(solid, tolerance, True, angular_tolerance, True)


def _tessellate_solid(solid, tolerance: float):
    """Triangles of a build123d solid; faces OCCT leaves without triangles are meshed again at other tolerances.

    Returns
    -------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
    missing : int
        Faces that still have no triangulation (left out).
    """
    from OCP.TopAbs import TopAbs_REVERSED

    faces = [face.wrapped for face in solid.faces()]
    solid = solid.wrapped
    _mesh_solid(solid, tolerance, STEP_ANGULAR_TOLERANCE_RAD, fresh=False)
    found = [_face_triangulation(f) for f in faces]
    for factor in STEP_RETRY_TOLERANCES:
        if all(poly is not None for poly, _ in found):
            break
        _mesh_solid(solid, tolerance * factor, STEP_ANGULAR_TOLERANCE_RAD * min(factor, 1.0), fresh=True)
        again = [_face_triangulation(f) for f in faces]
        if sum(p is None for p, _ in again) <= sum(p is None for p, _ in found):
            found = again
    vertices, triangles, offset = [], [], 0
    for face, (poly, location) in zip(faces, found):
        if poly is None:
            continue
        trsf = location.Transformation()
        nodes = np.array([(p.X(), p.Y(), p.Z()) for p in
                          (poly.Node(i).Transformed(trsf) for i in range(1, poly.NbNodes() + 1))], np.float64)
        tri = np.array([(t.Value(1), t.Value(2), t.Value(3)) for t in
                        (poly.Triangle(i) for i in range(1, poly.NbTriangles() + 1))], np.int64).reshape(-1, 3) - 1
        if face.Orientation() == TopAbs_REVERSED:
            tri = tri[:, ::-1]
        vertices.append(nodes.reshape(-1, 3))
        triangles.append(tri + offset)
        offset += len(nodes)
    missing = sum(poly is None for poly, _ in found)
    if not triangles:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), missing
    return np.concatenate(vertices), np.concatenate(triangles), missing


def closed_within(vertices, faces, tolerance: float) -> bool:
    """Whether a mesh is closed once vertices nearer than ``tolerance`` are one (every edge used twice).

    A face OCCT could not triangulate leaves a hole in its solid; a face smaller than the
    tessellation's own tolerance leaves one that closes at that tolerance.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    tolerance : float, mm

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box((10, 10, 10))
    >>> closed_within(box.vertices, box.faces, 0.01), closed_within(box.vertices, box.faces[1:], 0.01)
    (True, False)
    """
    from scipy.spatial import cKDTree

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    pairs = cKDTree(vertices).query_pairs(float(tolerance), output_type="ndarray")
    _, label = connected_components(len(vertices), pairs[:, 0], pairs[:, 1])
    merged = label[faces]
    keep = (merged[:, 0] != merged[:, 1]) & (merged[:, 1] != merged[:, 2]) & (merged[:, 0] != merged[:, 2])
    if not keep.any():
        return False
    return bool((edge_table(merged[keep], int(label.max()) + 1).uses == 2).all())


def _load_step(path):
    build123d = _require("build123d", "STEP")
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
    left_out = 0
    for number, solid in enumerate(solids, 1):
        box = solid.bounding_box()
        extent = max(box.size.X, box.size.Y, box.size.Z)
        tolerance = max(STEP_LINEAR_TOLERANCE_MM, STEP_RELATIVE_TOLERANCE * extent)
        vertices, triangles, missing = _tessellate_solid(solid, tolerance)
        if len(triangles) == 0:
            continue
        mesh = trimesh.Trimesh(vertices, triangles, process=True)
        if missing:
            if not closed_within(vertices, triangles, tolerance):
                raise InputError(f"STEP file {path!r}: OCCT could not triangulate {missing} face(s) of solid "
                                 f"{number} of {len(solids)} (also at other tolerances), and without them the solid "
                                 "is not closed — repair those faces in the CAD program, or export the part as "
                                 "STL from it")
            left_out += missing
        meshes.append(mesh)
    if not meshes:
        raise InputError(f"STEP file {path!r} tessellated to no triangles — check the solids")
    mesh = trimesh.util.concatenate(meshes)
    notes = []
    if left_out:
        note = (f"{left_out} face(s) of the STEP file that OCCT could not triangulate (also at other tolerances) "
                "were left out; the rest is closed to within the tessellation's tolerance")
        warnings.warn(f"{path}: {note} — check the offset near small faces of the part", UntriangulatedFaceWarning,
                      stacklevel=3)
        notes.append(note)
    return (LoadedMesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), notes),
            f"{FILE_UNITS_PREFIX}STEP)")


def mesh_from_arrays(vertices, faces):
    """Check a ``(vertices, faces)`` pair given to the API and make a ``LoadedMesh`` of it.

    Parameters
    ----------
    vertices : (n, 3) array of real numbers, mm
        Those used by faces must be finite.
    faces : (m, 3) array of integers
        Indices into ``vertices``, 0 to n - 1. Floating-point indices are refused (they would be
        truncated), integral or not.

    Returns
    -------
    LoadedMesh

    Raises
    ------
    InputError
        Its message starts with ``vertices`` or ``faces`` (``.parameter``) and says what to give.

    Examples
    --------
    >>> mesh_from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).faces.tolist()
    [[0, 1, 2]]
    >>> mesh_from_arrays([[0, 0], [1, 0], [0, 1]], [[0, 1, 2]])
    Traceback (most recent call last):
    ...
    varoffset_core.errors.InputError: vertices must be an (n, 3) array of coordinates in mm, got shape (3, 2) — ...
    """
    v = _as_array(vertices, "vertices")
    f = _as_array(faces, "faces")
    if v.dtype.kind not in "iuf":
        raise InputError(f"vertices must be real numbers, got an array of {_dtype_words(v)} — give an (n, 3) "
                         "float array of coordinates in mm", parameter="vertices")
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise InputError(f"vertices must be an (n, 3) array of coordinates in mm, got shape {v.shape} — give "
                         "x, y, z for each vertex", parameter="vertices")
    if f.dtype.kind not in "iu":
        raise InputError(f"faces must be integer vertex indices, got an array of {_dtype_words(f)} — give an "
                         "(m, 3) integer array (float indices would be truncated)", parameter="faces")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InputError(f"faces must be an (m, 3) array of vertex indices, got shape {f.shape} — give three "
                         "indices for each triangle", parameter="faces")
    if int(f.min()) < 0 or int(f.max()) >= len(v):
        raise InputError(f"faces index vertices {int(f.min())} to {int(f.max())}, outside 0 to {len(v) - 1} — "
                         "give indices into vertices (0-based)", parameter="faces")
    v = v.astype(np.float64)
    f = f.astype(np.int64)
    bad = ~np.isfinite(v[used_vertices(f, len(v))]).all(axis=1)
    if bad.any():
        raise InputError(f"vertices has {int(bad.sum())} vertex(es) used by faces with NaN or infinite "
                         "coordinates — give finite coordinates in mm", parameter="vertices")
    return LoadedMesh(v, f)


def _as_array(value, name: str) -> np.ndarray:
    try:
        array = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{name} is not a rectangular array ({exc}) — give an (n, 3) array",
                         parameter=name) from None
    return array


def _dtype_words(array: np.ndarray) -> str:
    return {"U": "strings", "S": "bytes", "O": "Python objects", "b": "booleans", "c": "complex numbers",
            "f": "floats", "M": "dates", "m": "time spans", "V": "records"}.get(array.dtype.kind, str(array.dtype))


def prepare_part(mesh, scale: float = 1.0, units: str = "mm (assumed)", source: str = "") -> PartMesh:
    """Validate, scale, clean and orient a mesh for the pipeline.

    Parameters
    ----------
    mesh : LoadedMesh or trimesh.Trimesh
        Anything with ``vertices`` ((n, 3), mm before ``scale``) and ``faces`` ((m, 3) indices);
        a ``LoadedMesh``'s ``notes`` are kept.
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
        No triangles, coordinates that are not finite, or a part too large or too small
        (``SMALLEST_PART_MM``, ``LARGEST_PART_MM``, ``LARGEST_COORDINATE_MM``) after ``scale``.
    ParameterError
        ``scale`` not a positive finite number.

    Examples
    --------
    >>> import trimesh
    >>> part = prepare_part(trimesh.creation.box((10, 10, 10)))
    >>> part.n_bodies, part.watertight
    (1, True)
    """
    from .params import RANGES

    scale = RANGES["scale"].check("scale", scale)
    name = source or "the input"
    if scale != 1.0 and units.startswith(FILE_UNITS_PREFIX):
        warnings.warn(PartScaleWarning(f"{name} states its units, which are applied already ({units}), and scale "
                                       f"{scale:g} multiplies them again — leave scale at 1 unless the file's units "
                                       "are wrong", mentions=("scale",)), stacklevel=2)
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
    _check_size(vertices[used_vertices(faces, len(vertices))], scale, name)
    vertices, faces = merge_coincident_vertices(float32_coordinates(vertices * scale), faces)
    keep = nondegenerate_faces(vertices[faces], height=1e-12 * max(float(np.ptp(vertices, axis=0).max()), 1e-300))
    if not keep.any():
        raise InputError(f"{name} has only degenerate (zero-area) triangles — give a surface mesh")
    if not keep.all():
        faces = faces[keep]
        kept = used_vertices(faces, len(vertices))
        vertices = vertices[kept]
        faces = (np.cumsum(kept) - 1)[faces]

    edges = edge_table(faces, len(vertices))
    pairs = _face_pairs(edges)
    n_bodies, body_of_face = connected_components(len(faces), pairs[:, 0], pairs[:, 1])
    faces, flipped = _orient_bodies(vertices, faces, body_of_face, n_bodies, edges)
    normals = face_normals(vertices[faces])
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
        warnings.warn(PartScaleWarning(f"{name} {warning}", mentions=("scale",)), stacklevel=2)
    notes = list(getattr(mesh, "notes", []))
    return PartMesh(vertices=vertices, faces=faces, face_normals=normals, body_of_face=body_of_face,
                    body_bounds=bounds, watertight=bool((edges.uses == 2).all()), boundary_edges=boundary,
                    units=units, flipped_bodies=flipped, source=source, notes=notes)


FLOAT32_MOVE_LIMIT = 1e-6
"""Coordinates are rounded to float32 only if no corner moves by more than this share of the part's extent."""


def float32_coordinates(vertices: np.ndarray) -> np.ndarray:
    """The coordinates rounded to float32 (kept in float64), unless that moves a corner too far for the part.

    Binary STL stores float32 and MeshLab's STL reader rounds text to float32, while trimesh reads text as
    float64; the medial-axis cut can move by whole voxels when a corner moves by 1e-8 mm (the ASCII
    ``trimesh_multibody.stl``), so every face rounds the same way to give the same offset for the same file.
    A part far from the origin for its size (a corner would move by more than ``FLOAT32_MOVE_LIMIT`` of the
    extent) keeps its float64 coordinates.

    Parameters
    ----------
    vertices : (n, 3) float64
        Millimetres, finite.

    Returns
    -------
    (n, 3) float64
    """
    if len(vertices) == 0:
        return vertices
    with np.errstate(all="ignore"):  # unused corners may be huge or not finite: then nothing is rounded
        rounded = vertices.astype(np.float32).astype(np.float64)
        extent = float(np.ptp(vertices, axis=0).max())
        moved = float(np.abs(rounded - vertices).max())
    return rounded if moved <= FLOAT32_MOVE_LIMIT * extent else vertices


def _check_size(points, scale: float, name: str) -> None:
    """InputError unless the (scaled) corners are finite and the part's size is within what the grid takes.

    Parameters
    ----------
    points : (k, 3) float64
        The corners used by faces, before ``scale``.
    """
    after = f" after scale {scale:g}" if scale != 1.0 else ""
    units = ("check its units: if they are not millimetres, set scale to the factor to mm "
             "(1000 for metres, 25.4 for inches, 0.001 for micrometres)")
    with np.errstate(all="ignore"):
        points = points * scale
        far = float(np.abs(points).max())
        extent = float(np.ptp(points, axis=0).max())
    if not np.isfinite(far):
        raise InputError(f"the part ({name}) has coordinates too large for floating point{after} — {units}",
                         mentions=("scale",))
    if far > LARGEST_COORDINATE_MM:
        raise InputError(f"the part ({name}) reaches {far:.3g} mm from the origin{after}, too far for the grid (at most "
                         f"{LARGEST_COORDINATE_MM:g} mm) — {units}, or move the part near the origin",
                         mentions=("scale",))
    if extent > LARGEST_PART_MM:
        raise InputError(f"the part ({name}) is {extent:.3g} mm across{after}, too large for the grid (at most "
                         f"{LARGEST_PART_MM:g} mm) — {units}", mentions=("scale",))
    if extent < SMALLEST_PART_MM:
        raise InputError(f"the part ({name}) is {extent:.3g} mm across{after}, too small for the grid (at least "
                         f"{SMALLEST_PART_MM:g} mm) — {units}", mentions=("scale",))


def merge_coincident_vertices(vertices, faces, digits: int = MERGE_DIGITS):
    """One vertex for each group of vertices that agree to ``digits`` decimals; unreferenced ones dropped.

    The same result as trimesh's ``merge_vertices`` (kept vertices in order of first use, the
    first of each group), which ``Trimesh(process=True)`` runs; that sorts rows viewed as raw
    bytes, this ``lexsort``s the three integer columns, in less time (docs/performance.md,
    History).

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
    # integer keys, so that "agree to ``digits`` decimals" is equality; sorted, each group is one run
    key = np.round(vertices[kept] * 10.0 ** digits).astype(np.int64)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))
    key = key[order]
    starts = np.empty(len(key), bool)
    starts[:1] = True
    np.any(key[1:] != key[:-1], axis=1, out=starts[1:])
    group_sorted = np.cumsum(starts) - 1
    # lexsort is stable, so a run starts with its first vertex in input order; the groups are then
    # numbered in the order of those first vertices, as trimesh numbers them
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
        A message naming ``scale`` when the largest extent is under 1 mm or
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
                "millimetres, set scale (1000 if it is in metres, 25.4 if in inches)")
    if largest > LARGE_PART_MM:
        return (f"is {largest:.6g} mm across, which is unusual for a molded part — if its units are not "
                "millimetres, set scale (0.001 if it is in micrometres)")
    sixteenths = extents * 16.0
    if largest < INCH_LIKE_MM and np.all(np.abs(sixteenths - np.round(sixteenths)) <= 1e-4 * np.maximum(sixteenths, 1)):
        return (f"is {' x '.join(f'{e:g}' for e in extents)} mm, small and in whole sixteenths, which reads like "
                "inches — if it is in inches, set scale to 25.4")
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
    faces = faces.copy()
    same_direction = (edges.uses == 2) & (edges.forward_uses != 1)
    inconsistent_bodies = np.unique(body_of_face[same_direction[edges.edge_of_corner].any(axis=1)])
    if inconsistent_bodies.size:
        import trimesh  # only for a body wound inconsistently, which is rare
    for b in inconsistent_bodies:
        sel = np.flatnonzero(body_of_face == b)
        sub = trimesh.Trimesh(vertices, faces[sel], process=False)
        trimesh.repair.fix_winding(sub)
        faces[sel] = sub.faces
    corners = vertices[faces]
    # the signed volume about each body's own centre rather than the world origin: the same for a closed
    # body, with less cancellation far from the origin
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
