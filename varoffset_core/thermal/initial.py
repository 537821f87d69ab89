"""Initial temperature fields of the cooling run (°C, one value per active cell).

Four kinds:

* ``uniform``: the part at the melt temperature, the steel at the mold
  temperature (the default);
* ``cyclic``: the periodic state of shot after shot with the design boundary
  held at the mold temperature, each shot starting with the part at the melt
  temperature and the steel as the previous shot left it at t_c (no mold-open
  time), until the steel repeats to a tolerance;
* ``production``: the same periodic state, but with the design boundary at the
  optimised patch temperatures themselves — the mold running at its own
  optimum (``optimize.Problem.settle_production``);
* a field given by the user on a regular grid (origin, voxel size, the same
  convention as the core's ``--fields``), sampled trilinearly at the cell
  centres.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from .grid import POLYMER, ThermalGrid, _trilinear

CYCLE_TOLERANCE = 0.01  # °C, largest change of the steel from one shot to the next
MAX_CYCLES = 60


def uniform_initial(grid: ThermalGrid, melt_temp: float, mold_temp: float) -> np.ndarray:
    """Part at ``melt_temp``, steel at ``mold_temp`` (°C); returns (n,) float64."""
    poly = grid.material_of_active() == POLYMER
    return np.where(poly, melt_temp, mold_temp).astype(np.float64)


def cyclic_initial(system, grid: ThermalGrid, melt_temp: float, boundary_temps, n_tc: int, start=None,
                   tolerance: float = CYCLE_TOLERANCE, max_cycles: int = MAX_CYCLES):
    """Periodic state of repeated shots with the design boundary at fixed temperatures.

    Parameters
    ----------
    system : solver.System
        The factorised system of the grid.
    grid : ThermalGrid
    melt_temp : float, °C
    boundary_temps : float or (P,) float, °C
        Temperature of every patch (a float: all the same, e.g. the mold temperature).
    n_tc : int
        Time steps per shot (to t_c).
    tolerance : float, °C
        Stop when no steel cell changes by more than this from one shot to the next.
    start : (n,) float, optional
        State to start the first shot from (default: the steel at the mean of
        ``boundary_temps``, the part at the melt temperature).
    max_cycles : int

    Returns
    -------
    T0 : (n,) float64, °C
        The state at the start of a shot.
    cycles : int
        Shots simulated.
    change : float, °C
        Largest steel change in the last shot (above ``tolerance`` only when
        ``max_cycles`` ran out).
    """
    poly = grid.material_of_active() == POLYMER
    u = np.broadcast_to(np.asarray(boundary_temps, dtype=np.float64), (system.B.shape[1],))
    T0 = uniform_initial(grid, melt_temp, float(u.mean())) if start is None else np.where(poly, melt_temp, start)
    Bu = system.B @ u
    change = np.inf
    cycles = 0
    while cycles < max_cycles and change > tolerance:
        T = T0
        for _ in range(n_tc):
            T = system.step(T, Bu)
        following = np.where(poly, melt_temp, T)
        change = float(np.max(np.abs(following - T0)))
        T0 = following
        cycles += 1
    return T0, cycles, change


def read_npz(source, what: str, option: str, expected: str):
    """The arrays of an NPZ file as a dict; a dict is passed through.

    ``what`` names the file in messages ("the initial field"), ``option`` the
    command-line option that gave it, ``expected`` what it should hold.
    """
    if not (isinstance(source, (str, bytes)) or hasattr(source, "__fspath__")):
        return source
    try:
        with np.load(source) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise InputError(f"{what} {os.fspath(source)!r} does not exist — check {option}") from None
    except (ValueError, OSError) as exc:
        raise InputError(f"cannot read {what} {os.fspath(source)!r} as NPZ ({exc}) — give an NPZ with "
                         f"{expected}") from None


def load_initial_field(source) -> dict:
    """Read a user's initial field: an NPZ path or a dict with ``temperature``
    ((nx, ny, nz) °C), ``origin`` ((3,) mm, the centre of voxel (0, 0, 0)) and
    ``voxel_size`` (mm)."""
    source = read_npz(source, "the initial field", "--initial", "temperature, origin and voxel_size")
    missing = [k for k in ("temperature", "origin", "voxel_size") if k not in source]
    if missing:
        raise InputError(f"the initial field lacks {', '.join(missing)} — give temperature (a 3D array, °C), "
                         "origin (mm) and voxel_size (mm)")
    temperature = np.asarray(source["temperature"], dtype=np.float64)
    origin = np.asarray(source["origin"], dtype=np.float64).reshape(-1)
    voxel = float(np.asarray(source["voxel_size"]).reshape(-1)[0])
    if temperature.ndim != 3 or origin.size != 3 or not voxel > 0:
        raise InputError(f"the initial field needs a 3D temperature array, a 3-vector origin and a positive "
                         f"voxel_size, got shapes {temperature.shape} and {origin.shape}, voxel {voxel}")
    if not np.isfinite(temperature).all():
        raise InputError("the initial field has NaN or infinite temperatures — give finite values")
    return {"temperature": temperature, "origin": origin, "voxel_size": voxel}


def field_initial(grid: ThermalGrid, field: dict) -> np.ndarray:
    """A user's field (see ``load_initial_field``) at the active cell centres, (n,) float64 °C.

    Raises InputError when a cell centre lies outside the field's grid (a
    section's cells too: the field must cover the plane).
    """
    T = field["temperature"]
    origin, voxel = field["origin"], field["voxel_size"]
    centres = grid.centres()
    pos = (centres - origin) / voxel
    eps = 1e-6
    outside = np.any((pos < -eps) | (pos > np.asarray(T.shape) - 1 + eps), axis=1)
    if outside.any():
        lo, hi = origin, origin + voxel * (np.asarray(T.shape) - 1)
        raise InputError(f"the initial field covers {np.round(lo, 2).tolist()} to {np.round(hi, 2).tolist()} mm "
                         f"but {int(outside.sum())} of {len(centres)} thermal cells lie outside it — give a field "
                         "over the whole offset")
    return _trilinear(T, origin, voxel, np.clip(pos, 0, np.asarray(T.shape) - 1) * voxel + origin,
                      outside=np.nan).astype(np.float64)
