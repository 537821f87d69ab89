"""Memory planning: estimate a run's peak before it allocates, refuse it above the limit, measure the peak.

``max_memory_gb`` (``--max-memory-gb``) limits the process's peak resident
memory: a run is refused (``MemoryBudgetError``, before the allocations it is
about) when its estimate is above the limit, and an accepted run peaks at no
more than ``LIMIT_TOLERANCE`` times it. Without a limit, the run may use 80% of
the memory available (``MemAvailable``, within the cgroup's limit) on top of
what the process holds. ``compute_offset`` checks three times: before reading
the input (its triangles are known from the size of a binary STL, or from the
mesh given), once the part is prepared and the grid known (before the signed
distance, the ray scene and the grids), and after marching cubes with the real
face count (before decimation). Reading checks only where the count is in the
file's header (binary and ASCII STL, PLY, OFF; ``file_triangles``); OBJ, 3MF
and STEP are checked once read.

The estimate is a maximum over the stages, since each frees its working
arrays before the next allocates; each stage costs

    base + a·T + b·V + c·S + d·F (+ e·rays in flight)

with a table of sizes in bytes per count (``STAGE_COSTS``, what the earlier
stages keep included):

* ``base``: the interpreter, numpy, numba, Embree, the kernels, and
  trimesh for inputs other than STL; measured in the running process (its resident memory now, plus what
  the run has yet to import, load and, for kernels with no cache, compile);
* ``T``, the input triangles: reading a file and preparing the part peaks at
  ``READ_FILE_BYTES_PER_TRIANGLE`` (550–770 B); the prepared part is kept (about 230 B per
  triangle), the signed distance adds its pseudonormals and triangle lists,
  the shape diameter Embree's scene and BVH;
* ``V``, the grid nodes: each stage's grids and those kept, and for a part that
  is not closed the winding numbers of the signed distance's band
  (``OPEN_SIGN_BYTES_PER_VOXEL``);
* ``S``, the grid lines' crossings of the surface (``predicted_samples``: the
  part's area projected on the three axis planes over h²): the signed
  distance's band, the samples with their thickness and radius;
* ``F``, the marching cubes faces (``predicted_faces``: ``FACES_PER_AREA`` per
  h² of the part's convex hull grown by the largest radius; the real count at
  the last check): the raw mesh and the decimation's working arrays.

``benchmarks/memory_estimate.py`` measures the real peak of cold command-line
runs on the shared meshes and on a generated input of 1.3M triangles and prints
the estimate against it; the sizes come from such runs and from per-stage peaks
(``VmHWM`` reset at each stage) of the same inputs at N = 16–384.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
import gc
import math
import os
import resource
import sys

import numpy as np
from numba import njit

from .errors import MemoryBudgetError
from .mesh_files import OWN_READER_SUFFIXES

MIB = 2 ** 20
GIB = 2 ** 30
AVAILABLE_SHARE = 0.8
"""Share of the available memory a run may use when no limit is given."""
LIMIT_TOLERANCE = 1.1
"""A run accepted under a limit ``G`` peaks at no more than this times ``G`` (the estimate's calibrated error)."""

# Base: a fresh `python -m varoffset_core` process reading an STL (interpreter, numpy, numba, embreex, kernels).
BASELINE_BYTES = 241 * MIB
TRIMESH_IMPORTS_BYTES = 35 * MIB
"""trimesh, which reading any format but STL imports, when not imported yet."""
KERNELS_BYTES = 48 * MIB
"""The project's numba kernels loaded from the cache (pro rata for those not loaded yet), after the input stage."""
COMPILE_BYTES = 360 * MIB
"""Compiling the kernels when their cache is missing (pro rata for the uncached ones)."""

READ_FILE_BYTES_PER_TRIANGLE = {".stl": 550, ".ply": 600, ".off": 770, ".obj": 600}
"""Peak of reading a mesh file and preparing the part, per triangle of the file, by format (STL ours, the rest
trimesh's readers)."""
READ_OTHER_BYTES_PER_TRIANGLE = 770
"""The same for other formats (3MF, STEP: their triangles are known only once read)."""
PREPARE_MESH_BYTES_PER_TRIANGLE = 500
"""Peak of preparing a mesh given in memory (already resident), per triangle."""


@dataclass(frozen=True)
class StageCost:
    """Bytes a stage holds at its peak per count, on top of the base (what earlier stages keep included).

    Attributes
    ----------
    triangle : float
        Per input triangle: the prepared part (about 230 B), plus the stage's tables (the
        signed distance's pseudonormals and triangle lists, Embree's scene and BVH).
    voxel : float
        Per grid node: the stage's grids and those kept from earlier stages.
    surface : float
        Per grid-line crossing of the part's surface (``predicted_samples``): the signed
        distance's band, the samples with their thickness and radius.
    face : float
        Per marching cubes face (``predicted_faces``): the raw mesh and the decimation's work.
    ray : float
        Per ray in flight in the shape diameter (``rays`` per sample, at most RAY_CHUNK at once).
    """

    triangle: float
    voxel: float
    surface: float
    face: float = 0.0
    ray: float = 0.0


STAGE_COSTS = {
    "signed_distance": StageCost(triangle=590, voxel=11.0, surface=250),
    "medial_axis": StageCost(triangle=420, voxel=5.0, surface=600),
    "shape_diameter": StageCost(triangle=390, voxel=5.0, surface=600, ray=24),
    "offset_field": StageCost(triangle=330, voxel=11.5, surface=268),
    "isosurface": StageCost(triangle=330, voxel=8.0, surface=268, face=60),
    "postprocess": StageCost(triangle=330, voxel=0.0, surface=303, face=180),
    "report": StageCost(triangle=330, voxel=0.0, surface=448, face=400),
}
"""Calibrated on the shared meshes at N = 64–384 and icospheres of 20k–1.3M triangles
(``benchmarks/memory_estimate.py``), the voxel terms again on the U-shape and the 202k FW13 cover at
N = 256–1024 after the grids were slimmed (#17): the signed distance's sweeps in place, the offset
field on labels alone and written over them (two int32 grids, the part's distance, the medial mask a
bit a voxel), the cut in place with floods instead of label grids, the decimation in place on its
input, the samples' normals and unsmoothed thickness (32 B) let go after the shape diameter; and on
the ribbed box and the RPi cases at N = 256–1024. ``report`` is the end of a run without
post-processing: the checks of the raw marching cubes mesh. The grids kept for ``fields`` after
marching cubes are ``KEPT_GRID_BYTES_PER_VOXEL``, on top. The signed distance's and the offset field's voxel
terms (11 and 11.5 B, from 12) were refitted on the FW13 cover and the U-shape at N = 1024 once a run no
longer imported scipy.sparse and scipy.spatial (the cover peaked 2650 MiB instead of 2723)."""
OPEN_SIGN_BYTES_PER_VOXEL = 18.0
"""Added to the signed distance of a part that is not closed: the band nodes of its open bodies take their sign
from winding numbers (their positions and values), and the band is most of the grid (34 B a voxel in all on the
open teapot at N = 512, 32.5 on the open RPi case at N = 1024)."""
RAY_CHUNK = 1 << 21
FACES_PER_AREA = 3.4
"""Marching cubes faces per voxel area (h²) of the part's convex hull grown by the largest radius."""
HULL_POINTS = 5000
"""Vertices the convex hull is taken of when there are more (a seeded random subset and the extreme ones):
enough for the hull's area to be within 1% even for a sphere, all of whose points are on its hull."""
HULL_VIEWS = 128
"""Directions the grown hull's projected area is averaged over (``dilated_hull_area``)."""
HULL_DIRECTIONS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1],
                            [0, 1, 1], [0, 1, -1], [1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]], float)
"""The extreme vertices along these (and their opposites) join the subset: a flat part keeps its rim."""
KEPT_GRID_BYTES_PER_VOXEL = 9.0
"""The grids a run keeps for ``fields`` after marching cubes: the part's distance and the cut field
(float32 each) and the slit (bool)."""
INNER_BYTES_PER_VOXEL = 60
"""The inner offset's own grid (signed distance, field, marching cubes), per node of its voxel budget."""


@dataclass(frozen=True)
class MemoryEstimate:
    """Estimated peak resident memory of a run, by stage.

    Attributes
    ----------
    stages : dict of str to int
        Peak of the process during each stage, bytes (``base`` included).
    base : int
        Interpreter, libraries and kernels, bytes.
    counts : dict
        What the estimate was computed from (``triangles``, ``voxels``, ``samples``,
        ``faces`` of marching cubes), for messages and reports.
    """

    stages: dict
    base: int
    counts: dict = field(default_factory=dict)

    def only(self, *names) -> "MemoryEstimate":
        """The estimate of the named stages alone (those still to come, for a check during the run)."""
        return MemoryEstimate({k: v for k, v in self.stages.items() if k in names}, self.base, self.counts)

    @property
    def peak(self) -> int:
        """Largest stage, bytes."""
        return max(self.stages.values()) if self.stages else self.base

    @property
    def peak_stage(self) -> str:
        """Name of the largest stage."""
        return max(self.stages, key=self.stages.get) if self.stages else "base"

    def describe(self) -> str:
        """E.g. ``about 1.90 GiB (most in the postprocess stage; 8.3M voxels, 2.6M input triangles)``."""
        counts = [f"{_count(self.counts[key])} {label}" for key, label in (("voxels", "voxels"),
                                                                          ("triangles", "input triangles"))
                  if self.counts.get(key)]
        detail = [f"most in the {self.peak_stage.replace('_', ' ')} stage"] if len(self.stages) > 1 else []
        detail += [", ".join(counts)] if counts else []
        return f"about {_gib(self.peak)}" + (f" ({'; '.join(detail)})" if detail else "")


def _count(n) -> str:
    n = float(n)
    if n >= 1e6:
        return f"{n / 1e6:.1f}M"
    if n >= 1e3:
        return f"{n / 1e3:.0f}k"
    return f"{n:.0f}"


def _gib(nbytes) -> str:
    return f"{nbytes / GIB:.2f} GiB" if nbytes < 10 * GIB else f"{nbytes / GIB:.0f} GiB"


# --- the process ---------------------------------------------------------------------------------------------

def resident_bytes() -> int:
    """Resident memory of this process now, bytes (``VmRSS``; else the peak so far)."""
    value = _status_bytes("VmRSS:")
    return value if value is not None else int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def _status_bytes(key: str):
    try:
        with open("/proc/self/status", "rb") as fh:
            for line in fh:
                if line.startswith(key.encode()):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far, MiB.

    ``VmHWM`` (the high-water mark of this program's memory, which starts at
    ``exec``), else ``getrusage``'s ``ru_maxrss`` — which, for a process started
    by ``vfork`` from a large parent, can be the parent's.
    """
    value = _status_bytes("VmHWM:")
    if value is None:
        value = int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024
    return value / MIB


def release_free_memory() -> None:
    """Collect garbage cycles and hand freed heap pages back to the system.

    Called where a stage has let go of large arrays: after reading a mesh (reference cycles of
    trimesh's caches and freed heap memory, 300–400 bytes per input triangle), after the shape
    diameter (the rays' batches and the samples' normals) and after marching cubes (the cut's and
    marching cubes' working arrays); the later stages would otherwise start from what glibc keeps.
    """
    gc.collect()
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).malloc_trim(0)
        except (OSError, AttributeError):
            pass


def available_memory_bytes() -> int:
    """Memory available to new allocations: ``MemAvailable``, within the cgroup's limit if one is set."""
    available = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    room = _cgroup_room_bytes()
    return min(available, room) if room is not None else available


def _read_int(path):
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _stat_value(path, key):
    try:
        with open(path) as fh:
            for line in fh:
                name, _, value = line.partition(" ")
                if name == key:
                    return int(value)
    except (OSError, ValueError):
        pass
    return 0


def _cgroup_room_bytes():
    """Limit minus usage (reclaimable page cache counted as free) of this process's memory cgroup, or None."""
    if not sys.platform.startswith("linux"):
        return None
    own = ""
    try:
        with open("/proc/self/cgroup") as fh:
            for line in fh:
                if line.startswith("0::"):
                    own = line[3:].strip().lstrip("/")
    except OSError:
        pass
    v2 = os.path.join("/sys/fs/cgroup", own)
    limit = _read_int(os.path.join(v2, "memory.max"))
    if limit is not None:
        usage = _read_int(os.path.join(v2, "memory.current")) or 0
        cache = _stat_value(os.path.join(v2, "memory.stat"), "inactive_file")
        return max(limit - usage + cache, 0)
    v1 = "/sys/fs/cgroup/memory"
    limit = _read_int(os.path.join(v1, "memory.limit_in_bytes"))
    if limit is None or limit >= 1 << 60:
        return None
    usage = _read_int(os.path.join(v1, "memory.usage_in_bytes")) or 0
    cache = _stat_value(os.path.join(v1, "memory.stat"), "total_inactive_file")
    return max(limit - usage + cache, 0)


def _project_kernels():
    """The compiled (not inlined) numba dispatchers of the loaded ``varoffset_core`` modules."""
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:
        return []
    found = {}
    for name, module in list(sys.modules.items()):
        if module is None or not (name == "varoffset_core" or name.startswith("varoffset_core.")):
            continue
        for value in list(vars(module).values()):
            if isinstance(value, CPUDispatcher) and value.targetoptions.get("inline") != "always":
                found[id(value)] = value
    return list(found.values())


def _kernel_shares():
    """(share of the kernels not loaded yet, share without a cache entry for their current source)."""
    kernels = _project_kernels()
    if not kernels:
        return 1.0, 0.0
    pending = [k for k in kernels if not k.overloads]
    uncached = 0
    for k in pending:
        try:
            if not k._cache._cache_file._load_index():
                uncached += 1
        except Exception:  # numba's internals: another version must not break a run
            pass
    return len(pending) / len(kernels), uncached / len(kernels)


def process_base_bytes(needs_trimesh: bool = False) -> tuple:
    """What this process holds now plus what the run has yet to import, load and compile.

    Parameters
    ----------
    needs_trimesh : bool
        The input is a file read through trimesh (not in ``mesh_files.OWN_READER_SUFFIXES``).

    Returns
    -------
    base : int
        Bytes, the base of every stage.
    later : int
        Bytes of it that only come after the input stage (loading and compiling kernels).
    """
    pending, uncached = _kernel_shares()
    to_import = TRIMESH_IMPORTS_BYTES if needs_trimesh and "trimesh" not in sys.modules else 0
    later = int(pending * KERNELS_BYTES + uncached * COMPILE_BYTES)
    return int(resident_bytes() + to_import + later), later


# --- the counts --------------------------------------------------------------------------------------------

STL_HEADER = 84
STL_RECORD = 50
ASCII_STL_BYTES_PER_TRIANGLE = 300
"""A facet of an ASCII STL with full-precision numbers; files with shorter numbers hold more (undercounted)."""
HEADER_BYTES = 1 << 16


def file_triangles(path):
    """Triangles of a mesh file known without reading it (from its size or header), or None.

    A binary STL states its count in the header (and its size confirms it);
    an ASCII STL is estimated at ``ASCII_STL_BYTES_PER_TRIANGLE`` per facet; a
    PLY's header and an OFF's first line state the faces (polygons count as
    one). Other formats: None.

    Examples
    --------
    >>> import io, os, tempfile
    >>> folder = tempfile.mkdtemp()
    >>> with open(os.path.join(folder, "a.off"), "w") as fh:
    ...     _ = fh.write("OFF\\n# a comment\\n4 2 0\\n")
    >>> file_triangles(os.path.join(folder, "a.off"))
    2
    """
    try:
        path = os.fspath(path)
        suffix = os.path.splitext(path)[1].lower()
        if suffix not in (".stl", ".ply", ".off") or not os.path.isfile(path):
            return None
        size = os.path.getsize(path)
        with open(path, "rb") as fh:
            head = fh.read(HEADER_BYTES)
    except (OSError, TypeError, ValueError):
        return None
    if suffix == ".ply":
        return _ply_faces(head)
    if suffix == ".off":
        return _off_faces(head)
    if len(head) >= STL_HEADER:
        count = int.from_bytes(head[80:84], "little")
        if STL_HEADER + STL_RECORD * count == size:
            return count
    if head.lstrip()[:5].lower() == b"solid":
        return size // ASCII_STL_BYTES_PER_TRIANGLE
    return None


def _ply_faces(head: bytes):
    if not head.startswith(b"ply"):
        return None
    for line in head.split(b"\n"):
        words = line.split()
        if words[:2] == [b"element", b"face"] and len(words) == 3 and words[2].isdigit():
            return int(words[2])
        if words[:1] == [b"end_header"]:
            break
    return None


def _off_faces(head: bytes):
    words = []
    for line in head.split(b"\n"):
        words += line.split(b"#")[0].split()
        if len(words) >= 4 or (words and not words[0].endswith(b"OFF")):
            break
    if not words or not words[0].endswith(b"OFF") or len(words) < 3 or not words[2].isdigit():
        return None
    return int(words[2])


def predicted_samples(triangles, voxel_size: float) -> float:
    """Grid-line crossings of the surface: its area projected on the three axis planes over h².

    Parameters
    ----------
    triangles : (m, 3, 3) float, mm
    voxel_size : float, mm

    Examples
    --------
    >>> square = np.array([[[0, 0, 0], [2, 0, 0], [2, 2, 0]], [[0, 0, 0], [2, 2, 0], [0, 2, 0]]], float)
    >>> predicted_samples(square, 0.5)
    16.0
    """
    tri = np.asarray(triangles, dtype=np.float64)
    projected = 0.0
    step = 1 << 16
    for lo in range(0, len(tri), step):
        t = tri[lo:lo + step]
        projected += 0.5 * float(np.abs(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum())
    return projected / voxel_size ** 2


def dilated_hull_area(vertices, radius: float) -> float:
    """Area of the convex hull of ``vertices`` grown by ``radius``, mm² (Cauchy's formula).

    Four times the mean projected area of the grown hull over the directions: the
    projected hull's area, plus ``radius`` times its perimeter, plus πr², averaged
    over ``HULL_VIEWS`` directions spread evenly over a hemisphere (a projection
    and its opposite are the same). Against the exact area (Steiner's formula on
    the hull) that is within 0.1% on the shared meshes and 0.5% for a needle 100
    times longer than wide, well inside the spread of ``FACES_PER_AREA``. Of at most
    ``HULL_POINTS`` vertices (a seeded random subset and the extreme ones along
    ``HULL_DIRECTIONS``). Needs no 3-D hull, so no scipy (whose import is a large
    share of a short run); flat and degenerate point sets need no special case.

    Examples
    --------
    >>> cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    >>> exact = 6 + 12 * math.pi / 2 + 4 * math.pi
    >>> abs(dilated_hull_area(cube, 1.0) / exact - 1) < 2e-3
    True
    """
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    r = float(radius)
    if len(points) > HULL_POINTS:
        extreme = []
        for direction in HULL_DIRECTIONS:
            along = points @ direction
            extreme += [int(np.argmin(along)), int(np.argmax(along))]
        chosen = np.random.default_rng(0).choice(len(points), HULL_POINTS, replace=False)
        points = points[np.unique(np.concatenate([chosen, extreme]))]
    if len(points) == 0:
        return 4.0 * math.pi * r * r
    # about the centre: the projections' cross products then cancel less
    points = np.ascontiguousarray(points - points.mean(axis=0))
    area, perimeter = _mean_projected_hull(points, _hemisphere_directions(HULL_VIEWS))
    return 4.0 * (area + r * perimeter + math.pi * r * r)


_GENERIC = ((0.5210508, 0.6514134, 0.5514437), (-0.7439871, 0.1937153, 0.6395003))
_OCTAGON = ((1.0, 0.0), (0.7071067811865476, 0.7071067811865476), (0.0, 1.0),
            (-0.7071067811865476, 0.7071067811865476), (-1.0, 0.0), (-0.7071067811865476, -0.7071067811865476),
            (0.0, -1.0), (0.7071067811865476, -0.7071067811865476))


def _hemisphere_directions(count: int) -> np.ndarray:
    """(count, 3) unit vectors of a Fibonacci lattice on the upper hemisphere, each standing for equal area."""
    i = np.arange(count) + 0.5
    z = i / count  # uniform in z: equal areas (Archimedes)
    turn = i * math.pi * (3.0 - math.sqrt(5.0))
    ring = np.sqrt(1.0 - z * z)
    return np.stack([ring * np.cos(turn), ring * np.sin(turn), z], axis=1)


@njit(cache=True)
def _mean_projected_hull(points, directions):
    """Mean area (mm²) and perimeter (mm) of the 2-D convex hulls of ``points`` (n, 3) projected along each
    of ``directions`` (d, 3).

    Per direction: the points strictly inside the octagon of the extreme ones along eight directions of
    the plane are dropped (Akl and Toussaint's heuristic: most of a part's points), and Andrew's monotone
    chain runs on the rest, sorted by x.
    """
    n = points.shape[0]
    px = np.empty(n)
    py = np.empty(n)
    kept = np.empty(n, np.int64)
    chain = np.empty(2 * n + 1, np.int64)
    octagon = np.empty(9, np.int64)
    area_sum = 0.0
    perimeter_sum = 0.0
    for d in range(directions.shape[0]):
        ux, uy, uz = directions[d, 0], directions[d, 1], directions[d, 2]
        # e1 = g × u for whichever of two generic vectors g is far from u, e2 = u × e1: not the coordinate
        # axes, whose cross products with u lie in a coordinate plane, where the vertices of an
        # axis-aligned part would tie in x
        gx, gy, gz = _GENERIC[0] if abs(ux * _GENERIC[0][0] + uy * _GENERIC[0][1] + uz * _GENERIC[0][2]) < 0.9 \
            else _GENERIC[1]
        e1x, e1y, e1z = gy * uz - gz * uy, gz * ux - gx * uz, gx * uy - gy * ux
        length = np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        e1x, e1y, e1z = e1x / length, e1y / length, e1z / length
        e2x, e2y, e2z = uy * e1z - uz * e1y, uz * e1x - ux * e1z, ux * e1y - uy * e1x
        for k in range(8):
            octagon[k] = 0
        for i in range(n):
            x = points[i, 0] * e1x + points[i, 1] * e1y + points[i, 2] * e1z
            y = points[i, 0] * e2x + points[i, 1] * e2y + points[i, 2] * e2z
            px[i] = x
            py[i] = y
            # the extremes along 0°, 45°, ..., 315°, in counter-clockwise order round the hull
            for k in range(8):
                cx, cy = _OCTAGON[k]
                j = octagon[k]
                if x * cx + y * cy > px[j] * cx + py[j] * cy:
                    octagon[k] = i
        octagon[8] = octagon[0]
        m = 0
        for i in range(n):
            inside = True
            for k in range(8):
                o, e = octagon[k], octagon[k + 1]
                if o == e:
                    continue
                if (px[e] - px[o]) * (py[i] - py[o]) - (py[e] - py[o]) * (px[i] - px[o]) <= 0.0:
                    inside = False
                    break
            if not inside:
                kept[m] = i
                m += 1
        # ordered by x alone: with e1 generic, points tie in x (where the chain would need y to order them)
        # only where they project to one spot, whose order does not change the hull, or by chance
        order = kept[:m][np.argsort(px[kept[:m]])]
        k = 0
        floor = 2
        # the lower chain left to right, then the upper one back (2m - 1 points, the first one closing it);
        # a left turn is kept, a right turn or a straight continuation drops the middle point
        for s in range(2 * m - 1):
            if s == m:
                floor = k + 1
            i = order[s] if s < m else order[2 * m - 2 - s]
            while k >= floor:
                o, c = chain[k - 2], chain[k - 1]
                if (px[c] - px[o]) * (py[i] - py[o]) - (py[c] - py[o]) * (px[i] - px[o]) > 0.0:
                    break
                k -= 1
            chain[k] = i
            k += 1
        twice_area = 0.0
        perimeter = 0.0
        for s in range(k - 1):
            i, j = chain[s], chain[s + 1]
            twice_area += px[i] * py[j] - px[j] * py[i]
            perimeter += np.sqrt((px[j] - px[i]) ** 2 + (py[j] - py[i]) ** 2)
        area_sum += 0.5 * abs(twice_area)
        perimeter_sum += perimeter
    return area_sum / directions.shape[0], perimeter_sum / directions.shape[0]


def predicted_faces(vertices, radius: float, voxel_size: float) -> float:
    """Marching cubes faces of the offset surface: ``FACES_PER_AREA`` per h² of the hull grown by ``radius``.

    Parameters
    ----------
    vertices : (n, 3) float, mm
        The part's vertices.
    radius : float, mm
        Largest offset radius.
    voxel_size : float, mm
    """
    return FACES_PER_AREA * dilated_hull_area(vertices, radius) / voxel_size ** 2


# --- the estimates -----------------------------------------------------------------------------------------

def estimate_input(mesh_or_path, base: int | None = None) -> MemoryEstimate:
    """Peak of reading and preparing the input, before it is read.

    Parameters
    ----------
    mesh_or_path : path, trimesh.Trimesh, (vertices, faces) or PartMesh
        The input as ``compute_offset`` takes it. A file counts only when its
        triangles are known from its size (``file_triangles``); a PartMesh is
        prepared already.
    base : int, optional
        Bytes of the interpreter, libraries and kernels, for a process other than
        this one (``BASELINE_BYTES``: a fresh command line reading an STL, to which
        ``TRIMESH_IMPORTS_BYTES`` is added for other files); default this process's
        (``process_base_bytes``).

    Returns
    -------
    MemoryEstimate
        One stage, ``input``, and the ``base`` of the later stages.
    """
    is_file = isinstance(mesh_or_path, (str, os.PathLike))
    suffix = os.path.splitext(os.fspath(mesh_or_path))[1].lower() if is_file else None
    # a file the core does not read itself goes through trimesh, which may not be imported yet
    uses_trimesh = is_file and suffix not in OWN_READER_SUFFIXES
    if base is None:
        base, later = process_base_bytes(uses_trimesh)
    else:
        base, later = int(base) + (TRIMESH_IMPORTS_BYTES if uses_trimesh else 0), KERNELS_BYTES
    faces = getattr(mesh_or_path, "faces", None)
    if is_file:
        triangles = file_triangles(mesh_or_path) or 0
        per = READ_FILE_BYTES_PER_TRIANGLE.get(suffix, READ_OTHER_BYTES_PER_TRIANGLE)
    elif faces is not None and hasattr(mesh_or_path, "body_of_face"):
        triangles, per = len(faces), 0
    elif faces is not None:
        triangles, per = len(faces), PREPARE_MESH_BYTES_PER_TRIANGLE
    elif isinstance(mesh_or_path, tuple) and len(mesh_or_path) == 2:
        triangles, per = int(np.size(mesh_or_path[1])) // 3, PREPARE_MESH_BYTES_PER_TRIANGLE
    else:
        triangles, per = 0, 0
    return MemoryEstimate({"input": base - later + per * triangles}, base, {"triangles": triangles})


def estimate_run(part, grid, params, radius_map, base: int | None = None, input_stage: int = 0,
                 samples: float | None = None, faces: float | None = None, inner_voxels: int = 0,
                 keep_grids: bool = True) -> MemoryEstimate:
    """Peak of the run from the prepared part on, by stage.

    Parameters
    ----------
    part : PartMesh
    grid : VoxelGrid
    params : OffsetParams
    radius_map : RadiusMap
        ``params.validate()``.
    base : int, optional
        Bytes of the interpreter and libraries (``estimate_input(...).base``);
        default ``BASELINE_BYTES``, a fresh command-line process.
    input_stage : int, optional
        Bytes of the input stage (``estimate_input(...).peak``), kept as the ``input`` stage.
    samples, faces : int, optional
        The surface samples and marching cubes faces when they are known; default predicted
        (``predicted_samples``, ``predicted_faces``).
    inner_voxels : int, optional
        The inner offset's voxel budget (its ``max_voxels``), counted whole when
        ``params.inner_offset`` is set: the grid it takes depends on the thinnest
        walls, known only later, and is at most that.
    keep_grids : bool, optional
        The run keeps its grids for ``fields`` (``compute_offset(keep_grids=True)``): the stages
        after marching cubes hold ``KEPT_GRID_BYTES_PER_VOXEL`` more.

    Returns
    -------
    MemoryEstimate
    """
    base = BASELINE_BYTES if base is None else int(base)
    t = len(part.faces)
    v = grid.num_voxels
    h = grid.voxel_size
    surface = predicted_samples(part.triangles, h) if samples is None else float(samples)
    f = predicted_faces(part.vertices, radius_map.largest, h) if faces is None else float(faces)
    sampled = not radius_map.constant or params.inner_offset is not None

    def cost(stage, surface_count=surface, faces_count=0.0, rays=0.0):
        c = STAGE_COSTS[stage]
        kept = KEPT_GRID_BYTES_PER_VOXEL if keep_grids and stage in ("postprocess", "report") else 0.0
        return (base + c.triangle * t + (c.voxel + kept) * v + c.surface * surface_count + c.face * faces_count
                + c.ray * rays)

    stages = {"input": int(input_stage)} if input_stage else {}
    stages["signed_distance"] = cost("signed_distance")
    if not getattr(part, "watertight", True):
        stages["signed_distance"] += OPEN_SIGN_BYTES_PER_VOXEL * v
    if params.medial_axis:
        stages["medial_axis"] = cost("medial_axis")
    kept = surface if sampled else 0.0
    if sampled:
        stages["shape_diameter"] = cost("shape_diameter", rays=min(surface * params.rays, RAY_CHUNK))
    stages["offset_field"] = cost("offset_field", kept)
    stages["isosurface"] = cost("isosurface", kept, f)
    stages["postprocess" if params.postprocess else "report"] = cost(
        "postprocess" if params.postprocess else "report", kept, f)
    if params.inner_offset is not None:
        stages["inner_offset"] = cost("postprocess", kept, 0.0) + INNER_BYTES_PER_VOXEL * int(inner_voxels)
    counts = {"triangles": t, "voxels": v, "samples": int(surface), "faces": int(f)}
    return MemoryEstimate({k: int(x) for k, x in stages.items()}, base, counts)


# --- the check ---------------------------------------------------------------------------------------------

def memory_limit(max_memory_gb: float | None):
    """The limit a run's estimated peak is held to, bytes, and where it comes from (for messages).

    ``max_memory_gb`` GiB when given; else what this process holds now plus
    ``AVAILABLE_SHARE`` of the memory available (the estimate counts what the
    process holds, the available memory does not).
    """
    if max_memory_gb is not None:
        return float(max_memory_gb) * GIB, f"max_memory_gb {max_memory_gb:g}"
    available = available_memory_bytes()
    return (resident_bytes() + AVAILABLE_SHARE * available,
            f"{AVAILABLE_SHARE:.0%} of the {available / GIB:.1f} GiB available")


def check_memory(estimate: MemoryEstimate, max_memory_gb: float | None, what: str = "the run") -> None:
    """Refuse a run whose estimated peak is above the limit.

    Parameters
    ----------
    estimate : MemoryEstimate
    max_memory_gb : float or None
        The limit on the process's peak resident memory, GiB; None: 80% of the
        available memory (on top of what the process holds).
    what : str
        What is refused, for the message ("the run", "reading the input").

    Raises
    ------
    MemoryBudgetError
        Naming the estimate, the limit and what to do.
    """
    limit, source = memory_limit(max_memory_gb)
    if estimate.peak <= limit:
        return
    stage = estimate.peak_stage
    if stage == "input":
        advice = "decimate the input (fewer triangles)"
    else:
        advice = "lower resolution or raise voxel_size"
        if STAGE_COSTS["postprocess"].triangle * estimate.counts.get("triangles", 0) > 0.25 * estimate.peak:
            advice += ", decimate the input"
        if stage == "inner_offset":
            advice = "leave out inner_offset, " + advice
    raise MemoryBudgetError(f"{what} would need {estimate.describe()}, more than {source} ({_gib(limit)}) — "
                            f"{advice}, or raise max_memory_gb if the memory is there",
                            mentions=("resolution", "voxel_size", "max_memory_gb", "inner_offset"))
