"""The benchmark's input parts: two build123d parts written to STL, and the shared real meshes.

Every part is a closed or open triangle mesh in millimetres. The build123d parts
are written into a work folder; the real meshes are read from ``../shared/meshes``
(next to the repository) and never copied.
"""

from __future__ import annotations

import dataclasses
import pathlib

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO_ROOT.parent / "shared" / "meshes"


@dataclasses.dataclass(frozen=True)
class BenchmarkPart:
    """One input of the benchmark.

    Attributes
    ----------
    name : str
        Short name used in tables and file names.
    label : str
        What the part is, for the table.
    path : pathlib.Path or None
        The mesh file (STL, mm); None when the part could not be had.
    triangles : int
        Triangles of the input mesh (0 when missing).
    watertight : bool
        Whether the input mesh is closed.
    missing : str
        Why the part is absent ('' when present).
    """

    name: str
    label: str
    path: pathlib.Path | None
    triangles: int = 0
    watertight: bool = False
    missing: str = ""


def u_shape_mesh():
    """The paper's U-shape (28 triangles, ``trimesh.Trimesh``, mm): the fixture of ``tests/fixtures.py``."""
    import sys

    if str(REPO_ROOT) not in sys.path:
        sys.path.insert(0, str(REPO_ROOT))
    from tests.fixtures import u_shape

    return u_shape()[0]


def complex_box_mesh(length: float = 100.0, width: float = 70.0, height: float = 35.0, wall: float = 2.0,
                     rib: float = 1.5, rib_height: float = 20.0):
    """A box-shaped shell open at the top, with a grid of ribs and two screw bosses inside (412 triangles).

    Parameters
    ----------
    length, width, height : float, mm
        Outside dimensions along x, y, z; the floor lies at z in [0, ``wall``].
    wall : float, mm
        Wall and floor thickness.
    rib : float, mm
        Rib thickness; two ribs run along x, three along y, ``rib_height`` tall above the floor.

    Returns
    -------
    trimesh.Trimesh
        Closed, in mm, floor bottom at z = 0, centred on the z axis.
    """
    import numpy as np
    import trimesh
    from build123d import Box, Cylinder, Pos

    solid = Pos(0, 0, height / 2) * Box(length, width, height) \
        - Pos(0, 0, wall + height / 2) * Box(length - 2 * wall, width - 2 * wall, height)
    overlap = 0.5  # ribs reach into the walls so that the union is one body
    for y in (-15.0, 15.0):
        solid = solid + Pos(0, y, wall + rib_height / 2) * Box(length - 2 * wall + overlap, rib, rib_height)
    for x in (-25.0, 0.0, 25.0):
        solid = solid + Pos(x, 0, wall + rib_height / 2) * Box(rib, width - 2 * wall + overlap, rib_height)
    boss_height = 25.0
    for x, y in ((-40.0, -25.0), (40.0, 25.0)):
        solid = solid + Pos(x, y, wall + boss_height / 2) * Cylinder(4.0, boss_height) \
            - Pos(x, y, wall + 1.0 + boss_height / 2) * Cylinder(1.5, boss_height)
    vertices, triangles = solid.tessellate(0.1, 1.0)
    mesh = trimesh.Trimesh(np.array([tuple(v) for v in vertices], dtype=np.float64),
                           np.asarray(triangles, dtype=np.int64), process=True)
    if not mesh.is_watertight:
        raise RuntimeError("complex box tessellation is not watertight — check the build123d version")
    return mesh


BUILT_PARTS = {
    "u_shape": ("paper's U-shape (build123d)", u_shape_mesh),
    "complex_box": ("ribbed box shell (build123d)", complex_box_mesh),
}
SHARED_PARTS = {
    "rpi3b_case_36k": ("shymel_rpi3b_case_base.stl", "RPi 3B case base"),
    "rpi_case_88k_open": ("awg_rpi_case_main_88k.stl", "RPi case main (open)"),
    "fw13_cover_202k": ("fw13_mainboard_case_top_cover_202k.stl", "FW13 mainboard cover"),
}
ALL_PARTS = tuple(BUILT_PARTS) + tuple(SHARED_PARTS)


def _described(name: str, label: str, path: pathlib.Path) -> BenchmarkPart:
    import trimesh

    mesh = trimesh.load_mesh(path, process=True)
    return BenchmarkPart(name, label, path, triangles=len(mesh.faces), watertight=bool(mesh.is_watertight))


def prepare_parts(names, workdir: pathlib.Path, meshes_dir: pathlib.Path = SHARED_MESHES) -> list[BenchmarkPart]:
    """Build or locate the named parts.

    Parameters
    ----------
    names : sequence of str
        Names from ``ALL_PARTS``.
    workdir : pathlib.Path
        Folder where the build123d parts are written as STL.
    meshes_dir : pathlib.Path
        Folder of the shared real meshes.

    Returns
    -------
    list of BenchmarkPart
        In the order given; a shared mesh that is absent comes back with ``path=None`` and ``missing`` set.
    """
    parts = []
    for name in names:
        if name in BUILT_PARTS:
            label, build = BUILT_PARTS[name]
            path = workdir / f"{name}.stl"
            build().export(path)
            parts.append(_described(name, label, path))
        elif name in SHARED_PARTS:
            filename, label = SHARED_PARTS[name]
            path = meshes_dir / filename
            if path.is_file():
                parts.append(_described(name, label, path))
            else:
                parts.append(BenchmarkPart(name, label, None, missing=f"{path} not found"))
        else:
            raise ValueError(f"unknown part {name!r} — choose from {', '.join(ALL_PARTS)}")
    return parts


def main(argv=None) -> int:
    """``python inputs.py WORKDIR MESHES_DIR NAME...``: prepare the parts and print them as JSON.

    ``run.py`` calls this in a child process, so that build123d and trimesh never load into the
    process that launches and measures the runs (a child's kernel-counted peak memory starts from its
    parent's at fork time).
    """
    import json
    import sys

    args = sys.argv[1:] if argv is None else argv
    workdir, meshes_dir, names = pathlib.Path(args[0]), pathlib.Path(args[1]), args[2:]
    parts = prepare_parts(names, workdir, meshes_dir)
    print(json.dumps([{**dataclasses.asdict(p), "path": str(p.path) if p.path else None} for p in parts]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
