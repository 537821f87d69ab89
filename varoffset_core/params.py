"""The options of a run, shared by the command line, the Python API and the host faces."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math

from .errors import ParameterError
from .radius_map import RadiusMap, parse_radius_map

MAX_ERROR_VOXELS = 0.2


@dataclass(frozen=True)
class OffsetParams:
    """Parameters of ``compute_offset``; lengths in mm.

    Attributes
    ----------
    resolution : int
        Voxels along the grid's longest axis (the part's box padded by the
        largest radius plus 3 voxels per side).
    voxel_size : float or None
        Voxel size in mm; overrides ``resolution``.
    radius_map : str
        ``paper``, ``constant:R`` or ``table:t1=r1,...`` (see ``radius_map.py``).
    min_offset, max_offset : float or None
        Clamp every radius.
    medial_axis : bool
        Cut the offset along the outer medial axis (False: the conventional offset).
    medial_threshold : float
        Laplacian threshold of the outside distance, in voxel units.
    medial_min_distance : float
        Medial voxels closer to the part are not cut (raised to 2 voxels).
    stair_connect : bool
        Make the medial layer face-connected (paper Figure 13); off only for experiments.
    rays : int
        Shape diameter rays per sample.
    target_faces : int
        Decimation target.
    max_error : float or None
        Largest surface deviation of decimation plus smoothing; default 0.2 voxel.
    smooth_iterations : int
        Laplacian smoothing iterations after decimation.
    inner_offset : float or None
        Depth of the inner offset surface (capped at 0.4 of the local thickness); None: not made.
    scale : float
        Multiplies the input coordinates.
    max_memory_gb : float or None
        Refuse runs estimated above this (default: 80% of available memory).
    postprocess : bool
        Drop severed pieces, decimate, smooth and check (False: the raw marching cubes mesh).
    """

    resolution: int = 256
    voxel_size: float | None = None
    radius_map: str = "paper"
    min_offset: float | None = None
    max_offset: float | None = None
    medial_axis: bool = True
    medial_threshold: float = -0.5
    medial_min_distance: float = 2.0
    stair_connect: bool = True
    rays: int = 25
    target_faces: int = 30000
    max_error: float | None = None
    smooth_iterations: int = 1
    inner_offset: float | None = None
    scale: float = 1.0
    max_memory_gb: float | None = None
    postprocess: bool = True

    def __post_init__(self):
        self.validate()

    def validate(self) -> RadiusMap:
        """Check every field; return the parsed radius map.

        Raises
        ------
        ParameterError
            Naming the option, the value and what to do.
        """
        def positive(name, value, integer=False, allow_none=False):
            if value is None and allow_none:
                return
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
            if integer:
                ok = ok and float(value).is_integer()
            if not ok:
                kind = "a positive integer" if integer else "a positive number"
                raise ParameterError(f"--{name.replace('_', '-')} must be {kind}, got {value!r}")

        positive("resolution", self.resolution, integer=True)
        if self.resolution < 16:
            raise ParameterError(f"--resolution must be at least 16, got {self.resolution} — use 128 to 512")
        positive("voxel_size", self.voxel_size, allow_none=True)
        positive("rays", self.rays, integer=True)
        positive("target_faces", self.target_faces, integer=True)
        positive("max_error", self.max_error, allow_none=True)
        positive("scale", self.scale)
        positive("max_memory_gb", self.max_memory_gb, allow_none=True)
        positive("inner_offset", self.inner_offset, allow_none=True)
        if not (isinstance(self.smooth_iterations, int) and self.smooth_iterations >= 0):
            raise ParameterError(f"--smooth-iterations must be an integer >= 0, got {self.smooth_iterations!r}")
        if not (isinstance(self.medial_threshold, (int, float)) and math.isfinite(self.medial_threshold)
                and self.medial_threshold < 0):
            raise ParameterError(f"--medial-threshold must be negative (the Laplacian is negative on the medial "
                                 f"axis), got {self.medial_threshold!r} — the default is -0.5")
        if not (isinstance(self.medial_min_distance, (int, float)) and math.isfinite(self.medial_min_distance)
                and self.medial_min_distance >= 0):
            raise ParameterError(f"--medial-min-distance must be >= 0 mm, got {self.medial_min_distance!r}")
        if self.rays > 1000:
            raise ParameterError(f"--rays {self.rays} is far more than useful — use 10 to 100")
        return parse_radius_map(self.radius_map, self.min_offset, self.max_offset)

    @property
    def radius_function(self) -> RadiusMap:
        """The parsed ``radius_map`` with the clamps."""
        return parse_radius_map(self.radius_map, self.min_offset, self.max_offset)

    def as_dict(self) -> dict:
        """JSON-ready field values."""
        return asdict(self)

    @classmethod
    def from_mapping(cls, values: dict) -> "OffsetParams":
        """Build from a dict, rejecting unknown names with the list of known ones."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(f"unknown parameter(s) {', '.join(unknown)} — known: {', '.join(sorted(known))}")
        return cls(**values)
