"""Finite-volume transient conduction, implicit Euler, and its discrete adjoint.

Unknowns are the temperatures (°C) of the active cells. Between two cells of
conductivities k_a, k_b the face conductance is the harmonic one,
``G = A / (h/(2 k_a) + h/(2 k_b))``; a design-boundary face of a steel cell
carries the patch temperature at the face, ``G = 2 k A / h``. Lengths are
converted to metres here (cell edge h_m = h · 1e-3); a 2D run is a slab one
cell thick. With C the diagonal of ρ c V / dt, K the conductance matrix and B
the patch coupling (cells x patches), a step is

    (C + K) T^{n+1} = C T^n + B u.

C + K is symmetric positive definite. It is solved either by a factorisation
(SuperLU, once per system: each step is one back-substitution; ``"direct"``) or
by preconditioned conjugate gradients started from the linear extrapolation of
the last two states (``"cg"``: the
diagonal as preconditioner; ``"amg"``: one V-cycle of pyamg's smoothed
aggregation), stopped at the relative residual ``CG_TOLERANCE``: the factor of
a 3D grid of a million cells does not fit in memory. ``solver="auto"``
factorises 2D grids and 3D grids up to ``DIRECT_MAX_CELLS_3D`` cells and runs
``"cg"`` above. The adjoint of a functional Q(T^1..T^N) runs the
same solver backwards:

    (C + K) λ_n = ∂Q/∂T^n + C λ_{n+1},  λ_{N+1} = 0,   dQ/du = Σ_n Bᵀ λ_n.

With the polymer's latent heat (``ThermalParams.latent_heat``) the polymer's
volumetric enthalpy is ``H(T) = ρ (c T + L f(T))`` with f the melt fraction of
``params.melt_fraction`` (0 below the solidification range, 1 above, smooth in
between; ``dH/dT = ρ c_eff(T)``), and a step is the enthalpy form of implicit
Euler,

    R_n = (C + K) T^n - C T^{n-1} + Λ (f(T^n) - f(T^{n-1})) - B u = 0,   Λ = ρ L V / dt,

which conserves energy exactly (the heat leaving through the boundary over the
steps equals the drop of Σ V H). It is solved by Newton's method to
``NEWTON_TOLERANCE`` (the Jacobi-scaled residual, °C); the Jacobian
``J_n = C + K + diag(Λ f'(T^n))`` stays symmetric positive definite. Its
adjoint, exact for this discrete scheme (``∂R_n/∂T^n = J_n``,
``∂R_{n+1}/∂T^n = -C_n`` with ``C_n = C + diag(Λ f'(T^n))``), is

    J_n λ_n = ∂Q/∂T^n + C_n λ_{n+1},   dQ/du = Σ_n Bᵀ λ_n,   dQ/dT^0 = C_0 λ_1,

so the forward run keeps ``Λ f'(T^n)`` of every step (only the cells inside
the range, ``Forward.latent``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..errors import ParameterError, VarOffsetError
from .params import melt_fraction, melt_fraction_slope
from .thermal_grid import POLYMER, ThermalGrid

SOLVERS = ("auto", "direct", "cg", "amg")
DIRECT_MAX_CELLS_3D = 50_000
"""``solver="auto"`` factorises 3D grids up to this many active cells and runs ``"cg"`` above: on the rib
section in 3D at 1 mm (110k cells) one Q-and-gradient with ``"cg"`` took a third of the factorisation's time
and the factor's fill grows faster than the cells (docs/thermal.md)."""
CG_TOLERANCE = 1e-10
"""Relative residual ``|b - A x| / |b|`` at which conjugate gradients stop (both solvers then agree to about
1e-9 relative; tests/test_thermal_solver.py)."""
CG_MAX_ITERATIONS = 500
NEWTON_TOLERANCE = 1e-9
"""°C: a latent-heat step stops when every cell's residual divided by its Jacobian diagonal is below this."""
NEWTON_MAX_ITERATIONS = 40
REFACTOR_AFTER = 6
"""Direct solver with latent heat: Newton's linear systems are solved by conjugate gradients preconditioned by
the factor of a recent Jacobian, refactorised when they take more than this many iterations."""


class SolverConvergenceError(VarOffsetError, RuntimeError):
    """Conjugate gradients or Newton's method did not converge within their iteration limits."""


def _pcg(matvec, b, x0, precond, rtol, maxiter):
    """Preconditioned conjugate gradients on an SPD operator; returns (x, iterations).

    Stops when ``|b - A x| <= rtol |b|`` (2-norms); ``x0`` may be None (zero)."""
    bnorm = float(np.linalg.norm(b))
    if bnorm == 0.0:
        return np.zeros_like(b), 0
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=np.float64)
    r = b - matvec(x) if x0 is not None else b.copy()
    target = rtol * bnorm
    if np.linalg.norm(r) <= target:
        return x, 0
    z = precond(r)
    p = z.copy()
    rz = float(r @ z)
    for it in range(1, maxiter + 1):
        q = matvec(p)
        pq = float(p @ q)
        if not pq > 0:
            raise SolverConvergenceError("conjugate gradients broke down (the system or its preconditioner is not "
                                         "positive definite) — use solver='direct'")
        alpha = rz / pq
        x += alpha * p
        r -= alpha * q
        if np.linalg.norm(r) <= target:
            return x, it
        z = precond(r)
        rz_new = float(r @ z)
        p *= rz_new / rz
        p += z
        rz = rz_new
    raise SolverConvergenceError(
        f"conjugate gradients did not reach the relative residual {rtol:g} in {maxiter} iterations (left "
        f"{np.linalg.norm(r) / bnorm:.2g}) — use solver='direct' on a grid that fits, or a larger time step")


class _Direct:
    """SuperLU factor of an SPD matrix."""

    kind = "direct"

    def __init__(self, A: sp.csc_matrix):
        # A is SPD (no pivoting needed): minimum degree on A + Aᵀ gives about half COLAMD's factor on our 2D and 3D
        # grids
        self.lu = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def solve(self, rhs, guess=None):
        return self.lu.solve(np.asfortranarray(rhs) if rhs.ndim == 2 else rhs)

    def precondition(self, r):
        return self.lu.solve(r)


class _ConjugateGradients:
    """Conjugate gradients preconditioned by the diagonal (``"cg"``) or by one V-cycle of smoothed-aggregation
    algebraic multigrid (``"amg"``, pyamg; a forward Gauss-Seidel sweep before and a backward one after, so
    the V-cycle is symmetric).

    At the time steps of a cooling run ``C/dt`` dominates the diagonal (ρ c h² / (k dt) is 45 in the polymer
    and 0.7 in the steel at 0.5 mm cells and dt = 0.05 s), so the diagonal alone is a good preconditioner:
    on the rib section in 3D at 0.5 mm, 30-35 iterations a step at 2.4x less time than 6-7 multigrid ones
    (docs/thermal.md). Multigrid pays where the steel's conduction dominates (finer cells, longer steps).
    """

    def __init__(self, A: sp.csr_matrix, kind: str):
        self.kind = kind
        self.A = A.tocsr()
        self.iterations = 0
        self.solves = 0
        if kind == "cg":
            self.inverse_diagonal = 1.0 / self.A.diagonal()
            self.precondition = self._diagonal
            return
        try:
            import pyamg
        except ImportError:  # a declared dependency; a hand-made environment may lack it
            raise ParameterError("solver 'amg' needs pyamg, which is not installed — pip install pyamg, or give "
                                 "solver='cg'", parameter="solver") from None
        ml = pyamg.smoothed_aggregation_solver(self.A, symmetry="symmetric",
                                               presmoother=("gauss_seidel", {"sweep": "forward"}),
                                               postsmoother=("gauss_seidel", {"sweep": "backward"}))
        self.precondition = ml.aspreconditioner(cycle="V").__matmul__

    def _diagonal(self, r):
        # a method, not the array's bound __mul__: numpy may take an array referenced only by its bound method
        # for a temporary and multiply in place, overwriting the preconditioner
        return self.inverse_diagonal * r

    def solve(self, rhs, guess=None):
        if rhs.ndim == 2:
            return np.column_stack([self.solve(rhs[:, j], None if guess is None else guess[:, j])
                                    for j in range(rhs.shape[1])])
        x, it = _pcg(self.A.__matmul__, rhs, guess, self.precondition, CG_TOLERANCE, CG_MAX_ITERATIONS)
        self.iterations += it
        self.solves += 1
        return x


def _linear_solver(A, kind: str, dims: int):
    """The solver of ``kind`` (``SOLVERS``) for the SPD matrix A of a ``dims``-dimensional grid."""
    if kind not in SOLVERS:
        raise ParameterError(f"solver must be one of {', '.join(SOLVERS)}, got {kind!r} — give e.g. 'auto'",
                             parameter="solver")
    if kind == "auto":
        kind = "direct" if dims == 2 or A.shape[0] <= DIRECT_MAX_CELLS_3D else "cg"
    return _Direct(A) if kind == "direct" else _ConjugateGradients(A, kind)


@dataclass
class Latent:
    """The polymer's latent heat on a system.

    Attributes
    ----------
    cells : (l,) int
        The polymer cells.
    scale : (l,) float
        Λ = ρ L V / dt, W.
    low, high : float
        The solidification range, °C.
    """

    cells: np.ndarray
    scale: np.ndarray
    low: float
    high: float

    def released(self, T_cells):
        """Λ f(T) at the polymer cells, W."""
        return self.scale * melt_fraction(T_cells, self.low, self.high)

    def extra(self, T_cells):
        """Λ f'(T), the latent part of the capacity diagonal at the polymer cells, W/K."""
        return self.scale * melt_fraction_slope(T_cells, self.low, self.high)


@dataclass
class System:
    """The assembled system of one grid, materials and time step, and its solver.

    Attributes
    ----------
    n : int
    capacity : (n,) float
        ρ c V / dt, W/K (sensible heat only).
    A : (n, n) csr
        C + K, W/K.
    linear : object
        The solver of A (``solve(rhs, guess)``; ``kind`` "direct", "cg" or "amg").
    B : (n, P) csr
        Patch coupling, W/K.
    k : (n,) float
        Conductivity of each cell, W/(m·K).
    dt : float
        s.
    latent : Latent or None
        The polymer's latent heat (None: conduction is linear).
    """

    n: int
    capacity: np.ndarray
    A: sp.csr_matrix
    linear: object
    B: sp.csr_matrix
    k: np.ndarray
    dt: float
    latent: Latent | None = None
    _reference: tuple | None = None  # direct solver with latent heat: (latent diagonal, factor) of a recent Jacobian

    @property
    def solver(self) -> str:
        """``"direct"``, ``"cg"`` or ``"amg"``."""
        return self.linear.kind

    def without_latent(self) -> "System":
        """The same system with linear conduction (the latent heat left out)."""
        return replace(self, latent=None, _reference=None)

    def step(self, T: np.ndarray, Bu: np.ndarray | None = None, before: np.ndarray | None = None) -> np.ndarray:
        """One implicit Euler step of an (n,) or (n, m) state under the forcing ``Bu`` (same shape, W/K·°C;
        None for none). ``before``: the state one step earlier, if any; conjugate gradients then start from
        ``_extrapolated(T, before)`` (the factorisation and the latent-heat Newton steps need no start)."""
        if T.ndim == 2:
            return self.advance(T, Bu, 1)
        rhs = self.capacity * T if Bu is None else self.capacity * T + Bu
        if self.latent is None:
            return self.linear.solve(rhs, None if self.linear.kind == "direct" else _extrapolated(T, before))
        return self._latent_step(T, rhs)

    def advance(self, T: np.ndarray, F: np.ndarray | None, steps: int) -> np.ndarray:
        """``steps`` implicit Euler steps of an (n,) or (n, m) state under the constant forcing F (or None).

        With the direct solver and no latent heat the columns of an (n, m) block go through SuperLU's
        multi-right-hand-side solve with BLAS on one thread (faster than column by column, and BLAS's own
        threads fight over a shared machine; docs/performance.md); otherwise column by column.
        """
        if T.ndim == 1:
            with _one_blas_thread():
                before = None
                for _ in range(steps):
                    T, before = self.step(T, F, before), T
            return T
        if self.latent is not None or self.linear.kind != "direct":
            return np.column_stack([self.advance(T[:, j], None if F is None else F[:, j], steps)
                                    for j in range(T.shape[1])])
        X = np.asfortranarray(T)
        with _one_blas_thread():
            for _ in range(steps):
                rhs = self.capacity[:, None] * X
                if F is not None:
                    rhs += F
                X = self.linear.solve(np.asfortranarray(rhs))
        return X

    def _jacobian_solve(self, extra: np.ndarray, rhs: np.ndarray, guess=None) -> np.ndarray:
        """Solve ``(A + diag(extra at the latent cells)) x = rhs``."""
        lat = self.latent
        if not np.any(extra):
            return self.linear.solve(rhs, guess)
        diag_extra = np.zeros(self.n)
        diag_extra[lat.cells] = extra
        J = self.A + sp.diags(diag_extra)
        if self.linear.kind == "direct":
            ref = self._reference
            if ref is not None and np.array_equal(ref[0], extra):
                return ref[1].solve(rhs)
            precond = self.linear.precondition if ref is None else ref[1].precondition
            x, it = _pcg(J.__matmul__, rhs, guess, precond, CG_TOLERANCE, CG_MAX_ITERATIONS)
            if it > REFACTOR_AFTER:
                # the diagonal moved far from the factor's: factorise this Jacobian for the next steps
                self._reference = (extra.copy(), _Direct(J.tocsc()))
            return x
        # the preconditioner of C + K: the latent diagonal only adds to a diagonally dominant block
        x, it = _pcg(J.__matmul__, rhs, guess, self.linear.precondition, CG_TOLERANCE, CG_MAX_ITERATIONS)
        self.linear.iterations += it
        self.linear.solves += 1
        return x

    def _latent_step(self, T: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Newton's method on the enthalpy form R(x) = A x - rhs + Λ (f(x) - f(T)) = 0 (module docstring)."""
        lat = self.latent
        cells = lat.cells
        before = lat.released(T[cells])
        diag = self.A.diagonal()

        def residual(x):
            r = self.A @ x - rhs
            r[cells] += lat.released(x[cells]) - before
            return r

        x = T.copy()
        r = residual(x)
        for _ in range(NEWTON_MAX_ITERATIONS):
            extra = lat.extra(x[cells])
            scaled = np.abs(r) / diag
            scaled[cells] = np.abs(r[cells]) / (diag[cells] + extra)
            if scaled.max() <= NEWTON_TOLERANCE:
                return x
            delta = self._jacobian_solve(extra, -r, None)
            # backtracking on |R|: f is S-shaped, a full Newton step can overshoot across the range
            norm = float(np.linalg.norm(r))
            s = 1.0
            for _ in range(30):
                trial = x + s * delta
                r_trial = residual(trial)
                if np.linalg.norm(r_trial) < (1 - 1e-4 * s) * norm or s < 1e-6:
                    break
                s *= 0.5
            x, r = trial, r_trial
        raise SolverConvergenceError(
            f"Newton's method on the latent-heat step did not converge in {NEWTON_MAX_ITERATIONS} iterations "
            f"(scaled residual {scaled.max():.2g} °C) — use more time steps (steps) or a wider solidification range")


def _one_blas_thread():
    """A context with BLAS on one thread: SuperLU's multi-right-hand-side solve and the dot products of
    conjugate gradients call BLAS, whose threads fight over a shared machine (a dot product of 0.9M values:
    10x slower with two threads on a loaded 2-core machine); a null context without threadpoolctl."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # not a dependency
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def assemble(grid: ThermalGrid, params, patch_of_face: np.ndarray, n_patches: int, solver: str | None = None) -> System:
    """Assemble C + K and set up its solver.

    Parameters
    ----------
    grid : ThermalGrid
    params : ThermalParams
        Materials, time step, ``latent_heat`` and ``solver``.
    patch_of_face : (b,) int
        Patch of each design-boundary face.
    n_patches : int
    solver : str, optional
        ``"auto"``, ``"direct"``, ``"cg"`` or ``"amg"``; default ``params.solver``.
    """
    n = grid.n
    h_m = grid.h * 1e-3
    area = h_m * h_m
    volume = h_m ** 3
    mat = grid.material_of_active()
    poly = mat == POLYMER
    k = np.where(poly, params.polymer.k, params.steel.k)
    rho_c = np.where(poly, params.polymer.rho_c, params.steel.rho_c)
    dt = params.dt
    capacity = rho_c * volume / dt
    a, b = grid.interior[:, 0], grid.interior[:, 1]
    g = area / (h_m / (2 * k[a]) + h_m / (2 * k[b]))
    gb = 2.0 * k[grid.boundary_cell] * area / h_m
    diag = capacity + np.bincount(a, g, n) + np.bincount(b, g, n) + np.bincount(grid.boundary_cell, gb, n)
    rows = np.concatenate([np.arange(n), a, b])
    cols = np.concatenate([np.arange(n), b, a])
    vals = np.concatenate([diag, -g, -g])
    A = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    linear = _linear_solver(A, params.solver if solver is None else solver, grid.dims)
    B = sp.csr_matrix((gb, (grid.boundary_cell, patch_of_face)), shape=(n, n_patches))
    latent = None
    if getattr(params, "latent_heat", False):
        cells = np.nonzero(poly)[0]
        lo, hi = params.polymer.solidification_range
        latent = Latent(cells=cells, scale=np.full(cells.size, params.polymer.rho * params.polymer.latent_heat
                                                   * volume / dt), low=float(lo), high=float(hi))
    return System(n=n, capacity=capacity, A=A, linear=linear, B=B, k=k, dt=dt, latent=latent)


def mold_open_system(system: System, poly: np.ndarray) -> System:
    """The steel alone while the mould is open: the polymer cells removed, the cavity surface adiabatic.

    Parameters
    ----------
    system : System
        The closed mould's system (its solver kind and time step are kept; no latent heat).
    poly : (n,) bool
        The polymer cells of ``system``.

    Returns
    -------
    System
        Over the steel cells, in their order in ``system``; its B is the steel rows of ``system.B``.
    """
    steel = np.nonzero(~poly)[0]
    A = system.A.tocsr()
    rows = A[steel]
    # the conductances to the polymer leave the steel's diagonal: no heat crosses the cavity surface (still air)
    to_polymer = -np.asarray(rows[:, np.nonzero(poly)[0]].sum(axis=1)).ravel()
    A_open = (rows[:, steel] - sp.diags(to_polymer)).tocsr()
    return System(n=steel.size, capacity=system.capacity[steel], A=A_open, linear=_linear_solver(A_open, system.solver, 3),
                  B=system.B[steel], k=system.k[steel], dt=system.dt)


@dataclass
class Forward:
    """What a forward run keeps (no full history).

    Attributes
    ----------
    T_tc : (n,) float
        State at t_c.
    step_first : (m2,) int
        For each point of A_tot,2 the step n with T^n >= T_t > T^{n+1} (N - 1 where ``penalised``;
        -1: below T_t from the start).
    values : (m2, 4) float
        T at that point at steps n-1, n, n+1, n+2 (at n = 0 the first column is
        the linear extrapolation 2 T^0 - T^1).
    steps_run : int
        Steps simulated (>= steps to t_c; one past the last crossing).
    mean_T : (n,) float
        Time average of the state over (0, t_c].
    penalised : (m2,) bool
        Points still above T_t when the run stopped at ``max_steps`` (or crossing at that very step):
        ``step_first`` is then N - 1 and ``values`` hold 0, T^{N-1}, T^N, 0 (the penalty of
        ``quality.quality``).
    latent : list or None
        With latent heat, for n = 0..steps_run the latent capacity ``Λ f'(T^n)`` (W/K) at the polymer cells
        inside the solidification range, as (cells, values) (what the adjoint needs: C_n and J_n).
    """

    T_tc: np.ndarray
    step_first: np.ndarray
    values: np.ndarray
    steps_run: int
    mean_T: np.ndarray
    penalised: np.ndarray = None
    latent: list | None = None


def forward(system: System, T0: np.ndarray, u: np.ndarray, n_tc: int, inner: sp.csr_matrix, T_t: float,
            max_steps: int) -> Forward:
    """Run to t_c, then on until every inner point crossed T_t (at most ``max_steps``); see ``_forward``."""
    with _one_blas_thread():
        return _forward(system, T0, u, n_tc, inner, T_t, max_steps)


def _forward(system: System, T0: np.ndarray, u: np.ndarray, n_tc: int, inner: sp.csr_matrix, T_t: float,
             max_steps: int) -> Forward:
    """Run to t_c, then on until every inner point crossed T_t (at most ``max_steps``).

    Parameters
    ----------
    system : System
    T0 : (n,) float, °C
    u : (P,) float, °C
    n_tc : int
        Steps to t_c.
    inner : (m2, n) csr
        Interpolation of the state at the points of A_tot,2.
    T_t : float
        Transition temperature, °C.
    max_steps : int
    """
    Bu = system.B @ u
    T = T0.astype(np.float64).copy()
    prev = inner @ T
    prev2 = prev.copy()
    m2 = prev.size
    first = np.full(m2, -1, dtype=np.int64)
    values = np.zeros((m2, 4))
    done = prev < T_t  # already below at t = 0: not crossing (excluded)
    first[done] = -2
    waiting = np.zeros(m2, dtype=bool)  # crossed at the previous step, T^{n+2} still to come
    acc = np.zeros_like(T)
    T_tc = None
    n = 0
    lat = system.latent
    history = None if lat is None else [_latent_record(lat, T)]
    before = None
    while n < max_steps:
        T, before = system.step(T, Bu, before), T
        n += 1
        if history is not None:
            history.append(_latent_record(lat, T))
        if n <= n_tc:
            acc += T
        cur = inner @ T
        if waiting.any():
            values[waiting, 3] = cur[waiting]
            waiting[:] = False
        new = (~done) & (cur < T_t)
        if new.any():
            first[new] = n - 1
            values[new, 0] = prev2[new] if n >= 2 else 2 * prev[new] - cur[new]
            values[new, 1] = prev[new]
            values[new, 2] = cur[new]
            done |= new
            waiting = new.copy()
        prev2, prev = prev, cur
        if n == n_tc:
            T_tc = T.copy()
        if n >= n_tc and done.all() and not waiting.any():
            break
    # still above T_t (or crossed at the very last step, with no T^{n+2}): the penalty time, the time the run
    # stopped, with the rate of the last step (quality.quality); values hold T^{N-2}, T^{N-1}, T^N
    penalised = (~done) | waiting
    if penalised.any():
        first[penalised] = n - 1
        values[penalised] = 0.0
        values[penalised, 1] = prev2[penalised]  # T^{N-1} (max_steps >= 2)
        values[penalised, 2] = prev[penalised]  # T^N
    first[first == -2] = -1
    return Forward(T_tc=T_tc, step_first=first, values=values, steps_run=n, mean_T=acc / n_tc, penalised=penalised,
                   latent=history)


def _extrapolated(current: np.ndarray, before: np.ndarray | None) -> np.ndarray:
    """Where conjugate gradients start on the next time step: the linear extrapolation 2 xⁿ − xⁿ⁻¹ of the
    last two states (the state itself at the first step). A cooling transient is smooth in time, so this
    starts closer than xⁿ and saves iterations; the stopping test, hence the accuracy, is unchanged."""
    if before is None:
        return current
    return 2.0 * current - before


def _latent_record(lat: Latent, T: np.ndarray):
    """(cells, Λ f'(T)) at the polymer cells where f'(T) > 0."""
    extra = lat.extra(T[lat.cells])
    inside = np.nonzero(extra)[0]
    return inside, extra[inside]


def adjoint(system: System, steps_run: int, sources, initial: bool = False, latent: list | None = None):
    """dQ/du by the discrete adjoint; see ``_adjoint``."""
    with _one_blas_thread():
        return _adjoint(system, steps_run, sources, initial, latent)


def _adjoint(system: System, steps_run: int, sources, initial: bool = False, latent: list | None = None):
    """dQ/du by the discrete adjoint (and, with ``initial``, the part of dQ/dT^0 through the steps).

    Parameters
    ----------
    system : System
    steps_run : int
        N, the last step of the forward run.
    sources : callable
        ``sources(n) -> (n_cells,) array or None``: ∂Q/∂T^n.
    initial : bool
        Also return ``C_0 λ_1``, the gradient of Q with respect to the initial state through the time
        steps (a direct dependence of Q on T^0 is the caller's).
    latent : list, optional
        ``Forward.latent`` of the forward run (needed with latent heat): the capacities C_n and Jacobians
        J_n of the steps, so the adjoint is that of the nonlinear discrete scheme (module docstring).

    Returns
    -------
    (P,) float, or ((P,) float, (n,) float) with ``initial``
    """
    lat = system.latent
    if lat is not None and (latent is None or len(latent) != steps_run + 1):
        raise ValueError("adjoint with latent heat needs the forward run's Forward.latent (steps_run + 1 records)")
    lam = np.zeros(system.n)
    acc = np.zeros(system.n)
    before = None
    for n in range(steps_run, 0, -1):
        rhs = system.capacity * lam
        extra = None
        if lat is not None:
            inside, values = latent[n]
            cells = lat.cells[inside]
            rhs[cells] += values * lam[cells]  # C_n λ_{n+1}: C_n carries Λ f'(T^n)
            extra = np.zeros(lat.cells.size)
            extra[inside] = values
        s = sources(n)
        if s is not None:
            rhs = rhs + s
        # the factorisation needs no start; conjugate gradients (here or in the Jacobian solve) do
        guess = None if extra is None and system.linear.kind == "direct" else _extrapolated(lam, before)
        before = lam
        lam = system.linear.solve(rhs, guess) if extra is None else system._jacobian_solve(extra, rhs, guess)
        acc += lam
    if initial:
        d0 = system.capacity * lam
        if lat is not None:
            inside, values = latent[0]
            d0[lat.cells[inside]] += values * lam[lat.cells[inside]]
        return system.B.T @ acc, d0
    return system.B.T @ acc


def responses(system: System, T0: np.ndarray, n_tc: int, observe: sp.csr_matrix, n_patches: int,
              block: int = 25):
    """Observed state at t_c for u = 0 and the response to each unit patch temperature.

    Returns
    -------
    base : (m,) float
        ``observe @ T(t_c)`` with every patch at 0 °C.
    R : (m, P) float
        Its change per °C of each patch (conduction is linear: superposition).

    Raises
    ------
    ValueError
        With latent heat (no superposition): give ``system.without_latent()``.
    """
    if system.latent is not None:
        raise ValueError("responses superpose patch responses, which latent heat breaks — pass "
                         "system.without_latent()")
    base = observe @ system.advance(T0.astype(np.float64), None, n_tc)
    R = np.zeros((observe.shape[0], n_patches))
    for start in range(0, n_patches, block):
        cols = np.arange(start, min(n_patches, start + block))
        X = system.advance(np.zeros((system.n, cols.size)), system.B[:, cols].toarray(), n_tc)
        R[:, cols] = observe @ X
    return base, R
