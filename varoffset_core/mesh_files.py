"""Triangle meshes as arrays, and STL files read and written without trimesh.

A run that reads an STL and writes an STL (the common case, and every run of
the MeshLab face and of the FreeCAD worker that writes STL) needs no mesh
library: the arrays here are what trimesh would give, to the bit — the same
vertex order, the same float64 values, the same face normals — so that the
offset does not depend on which reader took the file. Importing trimesh (it
pulls in scipy.spatial, scipy.optimize and networkx) is left to the formats
that need it (OBJ, PLY, OFF, 3MF, STEP, and writing OBJ, PLY, OFF).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os

import numpy as np

STL_HEADER = np.dtype([("header", np.void, 80), ("face_count", "<u4")])
"""The 84 bytes that open a binary STL: free text, then the number of triangles."""
STL_FACET = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attributes", "<u2")])
"""One 50-byte triangle of a binary STL (little-endian float32)."""
EDGE_ZERO_MM = 1e-8
"""An edge shorter than this has no height (trimesh's ``tol.merge``)."""
NORMAL_ZERO = float(np.finfo(np.float64).resolution * 100)
"""Cross products shorter than this (1e-13 mm²) give a zero normal (trimesh's ``TOL_ZERO``)."""
OWN_READER_SUFFIXES = (".stl",)
"""Files read here, without trimesh (``read_stl``); ``mesh_input`` reads the others through it."""


def as_trimesh(vertices: np.ndarray, faces: np.ndarray):
    """The mesh as a ``trimesh.Trimesh``, without processing (imports trimesh).

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    """
    import trimesh

    return trimesh.Trimesh(vertices, faces, process=False)


@dataclass
class LoadedMesh:
    """A mesh as read from a file or given to the API, before ``prepare_part``.

    Attributes
    ----------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
    notes : list of str
        What reading changed or left out (the report's ``input.notes``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    notes: list = field(default_factory=list)

    def to_trimesh(self):
        """The mesh as a ``trimesh.Trimesh`` (no processing)."""
        return as_trimesh(self.vertices, self.faces)


class StlFormatError(ValueError):
    """The bytes are neither a binary STL of the length its header gives nor an ASCII STL."""


def read_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The triangles of a binary or ASCII STL, one vertex per corner, as trimesh reads them.

    A file whose length is 84 + 50 × its header's triangle count is binary; anything else is
    read as ASCII, where every ``solid ... endsolid`` block is a body and the blocks follow
    each other in the file's order.

    Parameters
    ----------
    data : bytes
        The whole file.

    Returns
    -------
    vertices : (3m, 3) float64, mm
    faces : (m, 3) int64
        ``[[0, 1, 2], [3, 4, 5], ...]``; (0, 3) for a file without triangles.

    Raises
    ------
    StlFormatError
        A binary STL shorter or longer than its header says, or text that is not an ASCII STL (an
        ``endsolid`` before its ``solid``, a coordinate that is not a number, corners not in threes).
    """
    if len(data) >= STL_HEADER.itemsize:
        count = int(np.frombuffer(data, STL_HEADER, count=1)["face_count"][0])
        if len(data) - STL_HEADER.itemsize == count * STL_FACET.itemsize:
            facets = np.frombuffer(data, STL_FACET, count=count, offset=STL_HEADER.itemsize)
            vertices = facets["corners"].reshape(-1, 3).astype(np.float64)
            return vertices, np.arange(3 * count, dtype=np.int64).reshape(-1, 3)
        vertices, faces = _read_ascii_stl(data)
        if len(faces) == 0 and count > 0:
            raise StlFormatError(f"its header gives {count} triangles ({STL_HEADER.itemsize + count * STL_FACET.itemsize} "
                                 f"bytes) but the file has {len(data)} bytes, and it is no ASCII STL either: the file is "
                                 "truncated or not an STL")
        return vertices, faces
    return _read_ascii_stl(data)


def _read_ascii_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The corners of every ``solid`` block of an ASCII STL, in the file's order (see ``read_stl``)."""
    text = data.decode("utf-8", errors="ignore").strip().lower()
    blocks = []
    position = 0
    while True:
        start = text.find("solid", position)
        end = text.find("endsolid", position)
        if start < 0 or end < 0:
            break
        if start > end:
            raise StlFormatError("'endsolid' comes before its 'solid'")
        position = end + len("endsolid")
        # the three numbers after each "vertex", up to the end of its line, as trimesh takes them
        pieces = text[start:end].split("vertex")[1:]
        numbers = " ".join(piece[:piece.find("\n")] for piece in pieces)
        try:
            coordinates = np.array(numbers.split(), dtype=np.float64)
        except ValueError as exc:
            raise StlFormatError(f"a vertex coordinate is not a number ({exc})") from None
        if len(coordinates) < 3:
            continue
        if len(coordinates) % 9 != 0:
            raise StlFormatError(f"a solid has {len(coordinates)} vertex coordinates, not whole triangles")
        blocks.append(coordinates.reshape(-1, 3))
    if not blocks:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    vertices = np.concatenate(blocks)
    return vertices, np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)


def face_normals(corners: np.ndarray) -> np.ndarray:
    """Unit normals of triangles, right-handed about their corner order; zero for a degenerate one.

    The same bits as trimesh's ``Trimesh.face_normals``: the cross product of the first
    two edges, divided by a norm taken with the same dot product.

    Parameters
    ----------
    corners : (m, 3, 3) float64, mm

    Returns
    -------
    (m, 3) float64
    """
    corners = np.asarray(corners, dtype=np.float64)
    edges = corners[:, 1:, :] - corners[:, :2, :]
    crosses = np.cross(edges[:, 0], edges[:, 1])
    # a matrix-vector product as in trimesh.util.unitize, not a sum: its rounding is what it gives
    norm = np.sqrt(np.dot(crosses * crosses, [1.0, 1.0, 1.0]))
    valid = norm > NORMAL_ZERO
    normals = np.zeros_like(crosses)
    normals[valid] = crosses[valid] * (norm[valid] ** -1).reshape(-1, 1)
    return normals


def nondegenerate_faces(corners: np.ndarray, height: float) -> np.ndarray:
    """(m,) bool: triangles whose two heights, over their first and third edge, exceed ``height`` (mm).

    The test of trimesh's ``Trimesh.nondegenerate_faces``: a triangle with two corners on one
    point, or three on one line, has a zero height.

    Parameters
    ----------
    corners : (m, 3, 3) float64, mm
    height : float, mm
    """
    corners = np.asarray(corners, dtype=np.float64)
    edges = corners[:, 1:, :] - corners[:, :2, :]
    areas = np.sqrt((np.cross(edges[:, 0], edges[:, 1]) ** 2).sum(axis=1)) / 2.0
    heights = np.zeros((len(corners), 2))
    for column, edge in enumerate((edges[:, 0], corners[:, 2] - corners[:, 0])):
        length = (edge ** 2).sum(axis=1) ** 0.5
        long_enough = length > EDGE_ZERO_MM
        heights[long_enough, column] = areas[long_enough] * 2 / length[long_enough]
    return (heights > height).all(axis=1)


def stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A binary STL of the mesh: a zero header, the count, float32 normals and corners.

    The same bytes as trimesh's ``export_stl``.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    header = np.zeros(1, STL_HEADER)
    header["face_count"] = len(corners)
    facets = np.zeros(len(corners), STL_FACET)
    facets["normal"] = face_normals(corners)
    facets["corners"] = corners
    return header.tobytes() + facets.tobytes()


def write_mesh(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a mesh in the format its extension names: .stl here, .ply, .obj and .off through trimesh.

    Parameters
    ----------
    path : str or os.PathLike
        The file (its folder exists); an existing file is replaced.
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    """
    path = os.fspath(path)
    if os.path.splitext(path)[1].lower() == ".stl":
        with open(path, "wb") as fh:
            fh.write(stl_bytes(vertices, faces))
        return
    as_trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64)).export(path)
