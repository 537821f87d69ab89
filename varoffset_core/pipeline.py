"""``compute_offset``: the whole variable-offset pipeline, stage by stage."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
import os
import time
import warnings

import numpy as np

from .errors import AdviceWarning, InputError, ParameterError
from .grid import VoxelGrid, pack_mask, unpack_mask
from .inner_offset import inner_offset_surface
from .isosurface import cut_offset_field, marching_cubes_mesh
from .medial_axis import outer_medial_axis
from .memory import check_memory, estimate_input, estimate_run, peak_memory_mb, release_free_memory
from .mesh_files import as_trimesh
from .mesh_input import PartMesh, load_part_file, mesh_from_arrays, prepare_part, used_vertices
from .offset_field import sphere_union_field
from .params import MAX_ERROR_VOXELS, OffsetParams
from .postprocess import postprocess_mesh
from .progress import report
from .shape_diameter import shape_diameter, transfer_thickness
from .signed_distance import part_signed_distance
from .surface_samples import SurfaceSamples, sample_surface_on_grid_lines

MEDIAL_MIN_VOXELS = 2.0
REFINE_MARGIN_VOXELS = 4.0
INNER_VOXEL_SHARE = 2
INNER_MIN_VOXELS = 16_000_000
PART_MIN_VOXELS = 2.0
"""A part spanning fewer voxels than this along its longest axis is refused before the work."""
FEW_VOXELS = 8.0
"""When no node lies inside a part spanning fewer voxels than this, padded mostly by the radius, the radius is blamed."""


class MedialClampWarning(AdviceWarning):
    """The medial-axis clamp distance is at or above the smallest offset radius."""


class CoarseGridWarning(AdviceWarning):
    """The voxel size is at or above half the smallest offset radius."""


@dataclass
class OffsetResult:
    """What ``compute_offset`` returns.

    Attributes
    ----------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
        The offset solid, counter-clockwise seen from outside.
    inner : (vertices, faces) or None
        The inner offset, when ``inner_offset`` was given.
    mesh : trimesh.Trimesh
        The offset solid as a trimesh (made on first access).
    inner_mesh : trimesh.Trimesh or None
        The inner offset as a trimesh (made on first access).
    fields : dict
        ``origin``, ``voxel_size``, ``part_sdf``, ``medial_axis``, ``offset_field``,
        ``samples``, ``normals``, ``thickness``, ``radius`` (see the README). A
        constant radius map takes no surface samples; the first access to
        ``fields`` takes them then. A run with ``keep_grids=False`` has no
        ``part_sdf``, ``medial_axis`` or ``offset_field``.
    report : dict
        Figures of the run (see the README).
    grid : VoxelGrid
    part : PartMesh
    """

    vertices: np.ndarray
    faces: np.ndarray
    inner: tuple
    report: dict
    grid: VoxelGrid
    part: PartMesh
    _fields: dict = field(repr=False, default_factory=dict)
    _samples: SurfaceSamples = field(repr=False, default=None)
    _thickness: np.ndarray = field(repr=False, default=None)
    _radius: np.ndarray = field(repr=False, default=None)
    _rays: int = field(repr=False, default=25)
    _constant_radius: float = field(repr=False, default=None)

    @cached_property
    def mesh(self):
        """The offset solid as a ``trimesh.Trimesh`` (no processing)."""
        return as_trimesh(self.vertices, self.faces)

    @cached_property
    def inner_mesh(self):
        """The inner offset as a ``trimesh.Trimesh``, or None without ``inner_offset``."""
        return as_trimesh(*self.inner) if self.inner is not None else None

    @property
    def fields(self) -> dict:
        """The grids of the run and the per-sample arrays, in one dict (see the class docstring)."""
        if "samples" not in self._fields:
            samples = self.surface_samples()
            n = len(samples)
            self._fields.update(
                samples=samples.points, normals=samples.normals,
                thickness=self._thickness if self._thickness is not None else np.full(n, np.nan),
                radius=self._radius if self._radius is not None else np.full(n, self._constant_radius))
        return self._fields

    def surface_samples(self) -> SurfaceSamples:
        """The samples where the grid lines cross the part's surface (taken now if the run took none)."""
        if self._samples is None:
            self._samples = sample_surface_on_grid_lines(self.part.triangles, self.part.face_normals, self.grid)
        elif self._samples.normals is None:
            # the run let the normals go after the shape diameter: they are the hit triangles' normals
            s = self._samples
            self._samples = SurfaceSamples(s.points, np.asarray(self.part.face_normals, dtype=np.float64)[s.face],
                                           s.face, s.axis, s.line)
        return self._samples

    def thickness_at(self, points) -> np.ndarray:
        """Wall thickness (mm) at surface points, from the nearest samples.

        Parameters
        ----------
        points : (n, 3) or (3,) float, mm
            Finite; one point of shape (3,) gives a (1,) array.

        Returns
        -------
        (n,) float64, mm

        Raises
        ------
        ParameterError
            ``points`` not real numbers of shape (n, 3) or (3,), or not finite (``.parameter``: ``points``).
        """
        points = _check_points(points)
        samples = self.surface_samples()
        if self._thickness is None:
            self._thickness = shape_diameter(self.part, samples, self.grid.voxel_size, rays=self._rays).thickness
            self.fields["thickness"] = self._thickness
        return transfer_thickness(samples.points, self._thickness, points)


def _check_points(points) -> np.ndarray:
    """``points`` as an (n, 3) float64 array, or the ParameterError that says what is wrong with it."""
    try:
        array = np.asarray(points)
    except (ValueError, TypeError) as exc:
        raise ParameterError(f"points is not a rectangular array ({exc}) — give an (n, 3) array of positions in mm",
                             parameter="points") from None
    if array.dtype.kind not in "iuf":
        raise ParameterError(f"points must be real numbers, got dtype {array.dtype} — give an (n, 3) float array "
                             "of positions in mm", parameter="points")
    if array.shape == (3,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise ParameterError(f"points must have shape (n, 3) or (3,), got {array.shape} — give x, y, z in mm for "
                             "each point", parameter="points")
    array = array.astype(np.float64)
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        raise ParameterError(f"points has {int(bad.sum())} point(s) with NaN or infinite coordinates — give finite "
                             "positions in mm", parameter="points")
    return array


def _grid_coarse_error(part, extent, h, radius_map, params) -> ParameterError:
    """The error for a part that spans too few voxels: the radius, the voxel size or the resolution is the cause."""
    name = part.source or "the input"
    across = float(extent.max())
    largest = radius_map.largest
    needed = int(np.ceil((across + 2.0 * largest) / (across / FEW_VOXELS))) + 7
    if params.voxel_size is not None:
        return ParameterError(f"voxel_size {h:.3g} mm is too large for {name} ({across:.3g} mm across): the part spans "
                              f"{across / h:.2g} voxels — give a voxel_size of at most {across / FEW_VOXELS:.3g} mm",
                              parameter="voxel_size")
    if 2.0 * largest > across:
        clamp = " (after max_offset)" if params.max_offset is not None and params.max_offset <= largest else ""
        return ParameterError(f"radius_map gives radii up to {largest:.3g} mm{clamp}, too large for {name} "
                              f"({across:.3g} mm across): the grid pads the part by the largest radius on every side, "
                              f"so at resolution {params.resolution} a voxel is {h:.3g} mm and the part spans "
                              f"{across / h:.2g} voxels — give radii nearer the part's size (or a max_offset), or "
                              f"raise resolution to {needed} or more if memory allows", parameter="radius_map",
                              mentions=("max_offset", "resolution"))
    return ParameterError(f"resolution {params.resolution} is too coarse for {name}: the part spans "
                          f"{across / h:.2g} voxels — raise resolution to {needed} or more", parameter="resolution")


def _as_params(params) -> OffsetParams:
    """``params`` as ``OffsetParams``: None gives the defaults, a mapping goes through ``from_mapping``."""
    if params is None:
        return OffsetParams()
    if isinstance(params, OffsetParams):
        return params
    if isinstance(params, Mapping):
        return OffsetParams.from_mapping(params)
    raise ParameterError(f"params must be an OffsetParams or a mapping of its fields, got a {type(params).__name__} "
                         "— give OffsetParams(resolution=128, ...) or {'resolution': 128, ...}", parameter="params")


def _as_part(mesh_or_path, params: OffsetParams):
    """Load and prepare the input as a PartMesh."""
    import sys

    # a Trimesh exists only once trimesh is imported, so a run from a file never imports it here
    trimesh = sys.modules.get("trimesh")
    if isinstance(mesh_or_path, PartMesh):
        return mesh_or_path
    if isinstance(mesh_or_path, (str, os.PathLike)):
        mesh, units = load_part_file(mesh_or_path)
        source = os.fspath(mesh_or_path)
    elif trimesh is not None and isinstance(mesh_or_path, trimesh.Trimesh):
        mesh, units, source = mesh_or_path, "mm (assumed)", "the input mesh"
    elif isinstance(mesh_or_path, tuple) and len(mesh_or_path) == 2:
        mesh = mesh_from_arrays(*mesh_or_path)
        units, source = "mm (assumed)", "the input arrays"
    else:
        raise InputError(f"cannot use a {type(mesh_or_path).__name__} as input — give a path, a trimesh.Trimesh "
                         "or a (vertices, faces) pair")
    return prepare_part(mesh, scale=params.scale, units=units, source=source)


def compute_offset(mesh_or_path, params: OffsetParams | None = None, progress=None,
                   keep_grids: bool = True) -> OffsetResult:
    """Variable offset solid of a part, cut along its outer medial axis.

    Parameters
    ----------
    mesh_or_path : str, os.PathLike, trimesh.Trimesh or (vertices, faces)
        The part, in millimetres (before ``params.scale``). ``vertices`` (n, 3) real numbers,
        ``faces`` (m, 3) integers indexing them (see ``mesh_input.mesh_from_arrays``).
    params : OffsetParams or mapping, optional
        A mapping (``{"resolution": 128}``) goes through ``OffsetParams.from_mapping``; default
        ``OffsetParams()``.
    progress : callable, optional
        ``progress(stage, fraction)``; raising from it cancels the run.
    keep_grids : bool
        Keep the grids (``part_sdf``, ``medial_axis``, ``offset_field``) for ``result.fields``.
        False frees them once marching cubes has run, before the post-processing (which then has
        the memory to itself); ``fields`` then holds the samples and the grid's ``origin`` and
        ``voxel_size`` only.

    Returns
    -------
    OffsetResult

    Raises
    ------
    InputError, ParameterError, MemoryBudgetError, GeometryCheckError
        ``ParameterError`` and the ``InputError`` about ``(vertices, faces)`` name the parameter in
        ``.parameter``, and their message starts with it.

    Examples
    --------
    >>> import trimesh
    >>> plate = trimesh.creation.box((40, 30, 2))
    >>> result = compute_offset(plate, OffsetParams(resolution=64, radius_map="constant:4"))
    >>> result.mesh.is_watertight
    True
    """
    params = _as_params(params)
    radius_map = params.validate()
    timings = {}
    started = time.perf_counter()
    clock = [started]

    def lap(name):
        now = time.perf_counter()
        timings[name] = round(now - clock[0], 4)
        clock[0] = now

    report(progress, "input", 0.0)
    reading = estimate_input(mesh_or_path)
    check_memory(reading, params.max_memory_gb, "reading the input")
    part = _as_part(mesh_or_path, params)
    if part.boundary_edges == 3 * len(part.faces):
        raise InputError(f"{part.source or 'the input'} is a triangle soup (no two triangles share an edge), so it "
                         "has no inside — give a closed mesh of the part")
    bounds = part.bounds
    grid = VoxelGrid.around_bounds(bounds, radius_map.largest, resolution=params.resolution,
                                   voxel_size=params.voxel_size)
    h = grid.voxel_size
    extent = bounds[1] - bounds[0]
    if float(extent.max()) < PART_MIN_VOXELS * h:
        raise _grid_coarse_error(part, extent, h, radius_map, params)
    release_free_memory()
    inner_voxels = max(INNER_VOXEL_SHARE * grid.num_voxels, INNER_MIN_VOXELS)
    estimate = estimate_run(part, grid, params, radius_map, base=reading.base, input_stage=reading.peak,
                            inner_voxels=inner_voxels, keep_grids=keep_grids)
    check_memory(estimate, params.max_memory_gb, f"the run on a grid of {' x '.join(map(str, grid.shape))} voxels")
    report(progress, "input", 1.0)
    lap("input")

    sd = part_signed_distance(part, grid, refine_limit=radius_map.largest + REFINE_MARGIN_VOXELS * h,
                              progress=progress)
    part_sdf = sd.sdf
    del sd
    if not (part_sdf < 0).any():
        if 2.0 * radius_map.largest > float(extent.max()) and float(extent.max()) < FEW_VOXELS * h:
            raise _grid_coarse_error(part, extent, h, radius_map, params)
        raise InputError(f"no grid node lies inside {part.source or 'the input'}: it encloses no volume (an open "
                         f"surface, a triangle soup) or is thinner than a voxel ({h:.3g} mm) — give a closed mesh, "
                         "or raise resolution or give a smaller voxel_size", mentions=("resolution", "voxel_size"))
    lap("signed_distance")

    min_distance = max(params.medial_min_distance, MEDIAL_MIN_VOXELS * h)
    coarse = MEDIAL_MIN_VOXELS * h >= radius_map.smallest
    if coarse:
        warnings.warn(CoarseGridWarning(
            f"the voxel size ({h:.3g} mm) is at or above half the smallest offset radius "
            f"({radius_map.smallest:.3g} mm), so the grid is too coarse for this offset: it cannot follow "
            "the wall thickness, the medial-axis cut barely reaches into it and it may not contain the "
            "part — raise resolution or give a smaller voxel_size (and check the part's units)",
            mentions=("resolution", "voxel_size")), stacklevel=2)
    if params.medial_axis:
        if not coarse and min_distance >= radius_map.smallest:
            warnings.warn(MedialClampWarning(
                f"the medial-axis clamp ({min_distance:.3g} mm) is at or above the smallest offset radius "
                f"({radius_map.smallest:.3g} mm), so the cut barely reaches into the offset — lower "
                "medial_min_distance or raise min_offset", mentions=("medial_min_distance", "min_offset")),
                stacklevel=2)
        report(progress, "medial_axis", 0.0)
        medial = outer_medial_axis(part_sdf, h, params.medial_threshold, min_distance,
                                   connect_stairs=params.stair_connect)
        candidates = int(np.count_nonzero(medial))
        # held a bit a voxel until the cut: the offset field's label grids are the run's largest
        medial = pack_mask(medial)
        report(progress, "medial_axis", 1.0)
    else:
        medial, candidates = None, 0
    lap("medial_axis")

    samples = None
    thickness = None
    unresolved = 0
    if not radius_map.constant or params.inner_offset is not None:
        samples = sample_surface_on_grid_lines(part.triangles, part.face_normals, grid)
        if len(samples) == 0:
            raise InputError(f"{part.source or 'the input'} is smaller than a voxel ({h:.3g} mm) — raise resolution "
                             "or give a smaller voxel_size", mentions=("resolution", "voxel_size"))
        shdf = shape_diameter(part, samples, h, rays=params.rays, progress=progress)
        thickness, unresolved = shdf.thickness, shdf.unresolved
        # the rest of the run needs neither the unsmoothed thickness nor the normals (24 B a sample), which
        # OffsetResult takes again from the part's face normals when asked
        del shdf
        samples = SurfaceSamples(samples.points, None, samples.face, samples.axis, samples.line)
        # the rays' chunks were freed into the heap, below the grids to come (which are mapped apart)
        release_free_memory()
    lap("shape_diameter")

    report(progress, "offset_field", 0.0)
    if radius_map.constant:
        radius = None
        offset = part_sdf - np.float32(radius_map.largest)
    else:
        radius = radius_map(thickness)
        offset = sphere_union_field(grid, samples, radius, progress=progress)
        np.minimum(offset, part_sdf, out=offset)
    report(progress, "offset_field", 1.0)
    lap("offset_field")

    report(progress, "isosurface", 0.0)
    medial = unpack_mask(medial, grid.shape) if medial is not None else None
    # the cut works in place: the offset becomes the cut field and the medial voxels the slit
    cut = cut_offset_field(offset, medial, h, part_sdf=part_sdf, min_fill=min_distance - h,
                           slit_steps=params.stair_connect, overwrite=True)
    del offset
    medial_enabled = medial is not None
    del medial
    slit_voxels = int(np.count_nonzero(cut.slit)) if medial_enabled else 0
    field, slit = cut.field, cut.slit
    cut = cut._replace(field=None, slit=None)
    grids = {"part_sdf": part_sdf, "medial_axis": slit, "offset_field": field} if keep_grids else {}
    del part_sdf, slit
    vertices, faces = marching_cubes_mesh(field, grid, overwrite=True)
    del field
    check_memory(estimate_run(part, grid, params, radius_map, base=reading.base, faces=len(faces),
                              inner_voxels=inner_voxels, keep_grids=keep_grids).only("postprocess", "report", "inner_offset"),
                 params.max_memory_gb, "post-processing the offset")
    # the cut's and marching cubes' working arrays were freed into the heap, which the decimation reuses in part
    release_free_memory()
    report(progress, "isosurface", 1.0)
    lap("isosurface")

    max_error = params.max_error if params.max_error is not None else MAX_ERROR_VOXELS * h
    body_probes = part.vertices[part.faces[np.unique(part.body_of_face, return_index=True)[1], 0]]
    post = None
    if params.postprocess:
        report(progress, "postprocess", 0.0)
        post = postprocess_mesh(vertices, faces, part.vertices[used_vertices(part.faces, len(part.vertices))],
                                body_probes,
                                params.target_faces, max_error, params.smooth_iterations,
                                require_all_inside=part.watertight, progress=progress,
                                single_region=cut.inside_regions == 1)
        vertices, faces = post.vertices, post.faces
    lap("postprocess")

    result = OffsetResult(vertices=vertices, faces=faces, inner=None, report={}, grid=grid, part=part,
                          _samples=samples, _thickness=thickness, _radius=radius, _rays=params.rays,
                          _constant_radius=radius_map.largest if radius_map.constant else None)
    if params.inner_offset is not None:
        report(progress, "inner_offset", 0.0)
        thinnest = float(np.percentile(result._thickness, 25)) if result._thickness is not None else None
        iv, iface, _ = inner_offset_surface(part, params.inner_offset, result.thickness_at, h,
                                            max_voxels=max(INNER_VOXEL_SHARE * grid.num_voxels, INNER_MIN_VOXELS),
                                            target_faces=params.target_faces, max_error=0.5 * max_error,
                                            thinnest_wall=thinnest)
        result.inner = (iv, iface)
        report(progress, "inner_offset", 1.0)
        lap("inner_offset")
    timings["total"] = round(time.perf_counter() - started, 4)

    result._fields.update({"origin": grid.origin_array, "voxel_size": h, **grids})
    medial_counts = {"enabled": medial_enabled, "voxels": slit_voxels, "candidate_voxels": candidates}
    result.report = _report(part, grid, params, radius_map, min_distance, medial_counts, cut, samples, thickness,
                            radius, unresolved, timings, (vertices, faces), post, max_error, result.inner)
    return result


def _stats(values):
    if values is None or not np.isfinite(values).any():
        return {"min": None, "median": None, "max": None}
    v = values[np.isfinite(values)]
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def _report(part, grid, params, radius_map, min_distance, medial_counts, cut, samples, thickness, radius,
            unresolved, timings, mesh, post, max_error, inner):
    """The run's report (README); ``mesh`` and ``inner`` are (vertices, faces) pairs, ``inner`` may be None."""
    from .mesh_checks import shell_report

    vertices, faces = mesh
    shells = shell_report(vertices, faces)
    out = {
        "input": {"source": part.source, "triangles": int(len(part.faces)), "watertight": part.watertight,
                  "bodies": part.n_bodies, "boundary_edges": part.boundary_edges,
                  "flipped_bodies": part.flipped_bodies, "units": part.units, "scale": params.scale,
                  "bounds": part.bounds.tolist(), "notes": list(part.notes)},
        "grid": {**grid.as_dict(), "voxels": grid.num_voxels},
        "medial": {"enabled": medial_counts["enabled"], "min_distance": float(min_distance),
                   "threshold": float(params.medial_threshold),
                   "voxels": medial_counts["voxels"],
                   "candidate_voxels": medial_counts["candidate_voxels"],
                   "filled_voxels": int(cut.filled_voxels), "stair_connect": bool(params.stair_connect)},
        "thickness": {**_stats(thickness), "samples": int(len(samples)) if samples is not None else None,
                      "unresolved": int(unresolved)},
        "radius": {**(_stats(radius) if radius is not None else dict.fromkeys(("min", "median", "max"),
                                                                             float(radius_map.largest))),
                   "map": radius_map.spec},
        "timings_s": timings,
        "output": {"triangles": int(len(faces)), "vertices": int(len(vertices)),
                   "watertight": bool(shells.closed), "volume": float(shells.volumes.sum()),
                   "shells": int(shells.shells), "genus": [int(g) for g in shells.genus],
                   "severed_pieces": post.severed_pieces if post else 0,
                   "severed_volume": post.severed_volume if post else 0.0,
                   "max_error": float(max_error), "decimation_error": post.decimation_error if post else 0.0,
                   "part_inside_fraction": post.inside_fraction if post else None,
                   "self_intersections": post.self_intersections if post else None,
                   "notes": post.notes if post else []},
        "inner": ({"triangles": int(len(inner[1])), "depth": float(params.inner_offset)}
                  if inner is not None else None),
        "params": params.as_dict(),
    }
    out["peak_memory_mb"] = round(peak_memory_mb(), 1)
    return out
