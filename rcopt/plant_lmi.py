r"""Decay-rate certificate of the error system for the plant of the file, not the model.

The error-system LMIs of :mod:`rcopt.stability` use the nominal model: the observer's error
:math:`\tilde\tau` is driven by :math:`\dot\tau_d`, an input. With a plant whose inertia
:math:`M_p` differs from the model's :math:`M_n`, the lumped disturbance the observer estimates,
:math:`\tau_d = M_n\ddot q + C_n\dot q + g_n + f_n - \tau = \delta - \Delta M\,\ddot q` with
:math:`\Delta M = M_p - M_n` and :math:`\delta` the plant's own disturbance, friction and C, g
model error, depends on the state through :math:`\ddot q`. Solving for it (sign of
docs/formulation.md §2, :math:`e = q - q_r`, K and the gains diagonal, configuration frozen):

.. math::

    \ddot e &= -K_p e - K_d\dot e + M_n^{-1}\tilde\tau + M_n^{-1} u_l, \\
    \dot{\tilde\tau} &= N\Delta M\,(-K_d K_p e + (K_p - K_d^2)\dot e)
        + N(-K + \Delta M K_d M_n^{-1})\tilde\tau + N\,w,
    \qquad N = M_n M_p^{-1},

where w collects the exogenous rates (:math:`\dot\delta`, the reference's jerk times
:math:`\Delta M`, :math:`\dot u_l`). For :math:`M_p = M_n` this is the nominal
:math:`A(q)` of :class:`rcopt.stability.ErrorSystem`. Without the observer the state is
:math:`[e; \dot e]` and :math:`\ddot e = M_p^{-1}M_n(-K_p e - K_d\dot e) + \ldots`.

:func:`certify_plant_decay` finds the largest :math:`\alpha` with a common
:math:`P \succ 0` such that :math:`A(\theta)^T P + P A(\theta) + 2\alpha P \prec 0` for every
theta2: on a grid, plus a proven bound of :math:`\|A(\theta) - A(\theta_k)\|` between grid points
(:func:`plant_error_matrix_radius`), and re-checks the solver's P in numpy.

Scope: the plant of the file, observer A or none, the configuration frozen (the
:math:`\dot M` terms, of the order of the joint rates, are neglected as in the nominal LMI's
input :math:`\dot\tau_d`).

Examples
--------
The shipped painting plant (link 2 heavier than the model): the error matrices on a 2 degree
grid of theta2 in [0, pi], and their worst spectral abscissa (a decay rate no certificate can beat):

>>> import numpy as np
>>> from rcopt.plant_lmi import plant_error_system
>>> from rcopt.problem import load_problem, problems_dir
>>> system = plant_error_system(load_problem(problems_dir() / "painting.toml"))
>>> system.A.shape
(91, 6, 6)
>>> round(max(float(np.linalg.eigvals(a).real.max()) for a in system.A), 2)
-8.92
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import matrix_balance

from rcopt.errors import InputError
from rcopt.plant_ilc import inertia_matrices

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.problem import ProblemSpec

__all__ = [
    "PlantErrorSystem",
    "PlantDecayCertificate",
    "plant_error_system",
    "plant_error_matrix_radius",
    "certify_plant_decay",
    "PlantInputBounds",
    "plant_input_bounds",
    "PlantGainSystem",
    "plant_gain_system",
    "PlantGainCertificate",
    "certify_plant_gain",
]


@dataclass(frozen=True, kw_only=True)
class PlantErrorSystem:
    """The error system of the mismatched loop on a grid of theta2 (see the module docstring).

    Attributes
    ----------
    Kp, Kd, observer_gain : numpy.ndarray, shape (2,)
        Gain diagonals (observer gain None without observer).
    model, plant : (M0, M1)
        ``M(theta2) = M0 + M1 cos(theta2)`` of model and plant, kg m^2.
    grid_rad : numpy.ndarray, shape (K,)
        Grid of theta2 over [0, pi]: A is even in theta2, so it covers [-pi, pi].
    max_gap_rad : float
        Half the grid spacing.
    A : numpy.ndarray, shape (K, nx, nx)
        The system matrix at the grid points, in coordinates ``x' = T^-1 x`` with
        ``T = blkdiag(t_i I)`` chosen to balance the blocks (eigenvalues and decay rates are
        those of the original system).
    radius : numpy.ndarray, shape (K,)
        Proven bound of ``||A(theta) - A(theta_k)||_2`` (scaled coordinates) for
        ``|theta - theta_k| <= max_gap_rad``.
    scaling : numpy.ndarray, shape (nx,)
        The diagonal of T: ``A = T^-1 A_orig T``.
    """

    Kp: np.ndarray
    Kd: np.ndarray
    observer_gain: np.ndarray | None
    model: tuple[np.ndarray, np.ndarray] = field(repr=False)
    plant: tuple[np.ndarray, np.ndarray] = field(repr=False)
    grid_rad: np.ndarray = field(repr=False)
    max_gap_rad: float
    A: np.ndarray = field(repr=False)
    radius: np.ndarray = field(repr=False)
    scaling: np.ndarray = field(repr=False)

    def A_at(self, theta_rad: float) -> np.ndarray:
        """The system matrix at any theta2, in the original coordinates ``[e; de; tau_tilde]``."""
        c = math.cos(theta_rad)
        return _A(self.model[0] + c * self.model[1], self.plant[0] + c * self.plant[1],
                  self.Kp, self.Kd, self.observer_gain)


def _A(Mn: np.ndarray, Mp: np.ndarray, Kp: np.ndarray, Kd: np.ndarray,
       k: np.ndarray | None) -> np.ndarray:
    # batched: Mn, Mp of shape (..., n, n) give A of shape (..., nx, nx)
    n = Mn.shape[-1]
    Kp_, Kd_ = np.diag(Kp), np.diag(Kd)
    if k is None:
        R = np.linalg.solve(Mp, Mn)
        A = np.zeros(R.shape[:-2] + (2 * n, 2 * n))
        A[..., :n, n:] = np.eye(n)
        A[..., n:, :n] = -R @ Kp_
        A[..., n:, n:] = -R @ Kd_
        return A
    Minv = np.linalg.inv(Mn)
    N = Mn @ np.linalg.inv(Mp)
    NdM = N @ (Mp - Mn)
    A = np.zeros(NdM.shape[:-2] + (3 * n, 3 * n))
    A[..., :n, n : 2 * n] = np.eye(n)
    A[..., n : 2 * n, :n] = -Kp_
    A[..., n : 2 * n, n : 2 * n] = -Kd_
    A[..., n : 2 * n, 2 * n :] = Minv
    A[..., 2 * n :, :n] = -NdM @ Kd_ @ Kp_
    A[..., 2 * n :, n : 2 * n] = NdM @ (Kp_ - Kd_ @ Kd_)
    A[..., 2 * n :, 2 * n :] = -N @ np.diag(k) + NdM @ Kd_ @ Minv
    return A


def _inv_radius(M0: np.ndarray, M1: np.ndarray, grid: np.ndarray, d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """``M^-1`` at the grid and ``r_k >= ||M^-1(theta) - M^-1(theta_k)||`` (ConfigurationCover)."""
    Minv = np.linalg.inv(M0[None] + np.cos(grid)[:, None, None] * M1[None])
    a = np.linalg.norm(Minv @ M1 @ Minv, 2, axis=(1, 2))
    b = np.linalg.norm(M1[None] @ Minv, 2, axis=(1, 2))
    if not np.all(d * b < 1.0):
        raise InputError("grid_step_deg is too coarse for the between-grid bound; expected finer.")
    return Minv, d * a / (1.0 - d * b)


def plant_error_matrix_radius(system: PlantErrorSystem) -> np.ndarray:
    """Proven ``||A(theta) - A(theta_k)||_2`` bounds (the system's ``radius``), recomputed.

    With ``|cos theta - cos theta_k| <= d_k = |sin theta_k| g + g^2/2``: ``||Delta M|| <= d_k
    ||M1||``; ``||Delta M^-1|| <= d_k a_k / (1 - d_k b_k)`` (see
    :class:`rcopt.stability.ConfigurationCover`); products by
    ``||Delta(XY)|| <= ||Delta X|| ||Y_k|| + ||X_k|| ||Delta Y|| + ||Delta X|| ||Delta Y||``; and a
    block matrix's 2-norm is at most the root sum of squares of its blocks' 2-norms.
    """
    return system.radius


def _prod(dx: np.ndarray, x: np.ndarray, dy: np.ndarray, y: np.ndarray) -> np.ndarray:
    return dx * y + x * dy + dx * dy


def _plant_grid(spec: ProblemSpec, grid_step_deg: float) -> tuple[Any, ...]:
    """What the plant's error systems share: model and plant ``(M0, M1)``, the gains, and the
    theta2 grid of ``[0, pi]`` with its half step, its between-point bound ``d_k`` and ``M_n``,
    ``M_p`` on it.

    A and B depend on ``cos theta2`` only, so a grid of ``[0, pi]`` covers ``[-pi, 0]`` too
    (the grid of ``[-pi, pi]`` with the same step gives the same constraints twice).
    """
    if spec.n_joints != 2:
        raise InputError(f"{spec.source}: the plant error system is for two-link arms.")
    o, c = spec.observer, spec.controller
    if o.enabled and o.form != "A":
        raise InputError(f"{spec.source}: [observer].form = 'B' is not covered; expected 'A'.")
    r = spec.robot
    t = spec.plant.resolved(r)
    model = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    plant = inertia_matrices(t["masses"], t["lengths"], t["com"], t["inertias"])
    Kp, Kd = np.asarray(c.Kp, float), np.asarray(c.Kd, float)
    k = np.asarray(o.gain, float) if o.enabled else None
    kk = max(2, int(math.ceil(math.pi / math.radians(grid_step_deg) - 1e-12)) + 1)
    grid = np.linspace(0.0, math.pi, kk)
    gap = 0.5 * math.pi / (kk - 1)
    d = np.abs(np.sin(grid)) * gap + 0.5 * gap**2
    Mn = model[0][None] + np.cos(grid)[:, None, None] * model[1][None]
    Mp = plant[0][None] + np.cos(grid)[:, None, None] * plant[1][None]
    return model, plant, Kp, Kd, k, grid, gap, d, Mn, Mp


def plant_error_system(
    spec: ProblemSpec, *, grid_step_deg: float = 2.0
) -> PlantErrorSystem:
    """The mismatched error system of a problem's plant of the file on a theta2 grid.

    Raises
    ------
    InputError
        For observer B (its gain depends on M_n^-1(q) and is not covered here) or an arm that
        is not two-link.
    """
    model, plant, Kp, Kd, k, grid, gap, d, Mn, Mp = _plant_grid(spec, grid_step_deg)
    A = np.array([_A(Mn[i], Mp[i], Kp, Kd, k) for i in range(len(grid))])
    nrm = lambda X: np.linalg.norm(X, 2, axis=(-2, -1))  # noqa: E731
    Minv_n, r_n = _inv_radius(*model, grid, d)
    Minv_p, r_p = _inv_radius(*plant, grid, d)
    D = Mp - Mn  # M_p - M_n = D0 + D1 cos(theta2): its change is exact
    dD = d * np.linalg.norm(plant[1] - model[1], 2)
    nD, nMp = nrm(D), nrm(Minv_p)
    Kp_, Kd_ = np.diag(Kp), np.diag(Kd)
    zero = np.zeros_like(d)
    if k is None:
        # R = Mp^-1 Mn = I - Mp^-1 D; blocks (2,1) = -R Kp and (2,2) = -R Kd
        dR = _prod(r_p, nMp, dD, nD)
        blocks = {(1, 0): dR * np.linalg.norm(Kp_, 2), (1, 1): dR * np.linalg.norm(Kd_, 2)}
        nb = 2
    else:
        # N = Mn Mp^-1 = I - D Mp^-1, N D = D - D Mp^-1 D
        DMp = D @ Minv_p
        dN = _prod(dD, nD, r_p, nMp)
        dNdM = dD + _prod(dN, nrm(DMp), dD, nD)
        NdM = D - DMp @ D
        X = NdM @ Kd_
        dX = dNdM * np.linalg.norm(Kd_, 2)
        blocks = {
            (1, 2): r_n,
            (2, 0): dNdM * np.linalg.norm(Kd_ @ Kp_, 2),
            (2, 1): dNdM * np.linalg.norm(Kp_ - Kd_ @ Kd_, 2),
            (2, 2): dN * np.max(np.abs(k)) + _prod(dX, nrm(X), r_n, nrm(Minv_n)),
        }
        nb = 3
    # A change of coordinates x = T x', T = blkdiag(t_i I), leaves the decay rate unchanged and
    # balances the blocks; block (i, j) of T^-1 dA T moves by at most r_ij t_j / t_i.
    size = np.zeros((nb, nb))
    for i in range(nb):
        for j in range(nb):
            blk = A[:, 2 * i : 2 * i + 2, 2 * j : 2 * j + 2]
            size[i, j] = np.max(nrm(blk)) + np.max(blocks.get((i, j), zero))
    _, (tb, _) = matrix_balance(size, permute=False, separate=True)
    tvec = np.repeat(tb, 2)
    A = A * tvec[None, None, :] / tvec[None, :, None]
    radius = np.sqrt(sum((r * tb[j] / tb[i]) ** 2 for (i, j), r in blocks.items()))
    return PlantErrorSystem(
        Kp=Kp, Kd=Kd, observer_gain=k, model=model, plant=plant, grid_rad=grid,
        max_gap_rad=gap, A=A, radius=radius, scaling=tvec,
    )


@dataclass(frozen=True, kw_only=True)
class PlantDecayCertificate:
    """A decay rate certified for the plant of the file.

    Attributes
    ----------
    scope : str
        ``"plant of the file"``.
    alpha : float
        Certified decay rate of ``V = x^T P x`` (``V(t) <= e^{-2 alpha t} V(0)``), 1/s; 0 if none.
    P : numpy.ndarray or None
        The Lyapunov matrix.
    certified : bool
        The numpy re-check passed at ``alpha > 0``.
    abscissa : float
        Largest real part of the eigenvalues of ``A(theta_k)`` over the grid (alpha can be at
        most its negative), 1/s.
    worst_check : float
        Largest ``lambda_max(A_k^T P + P A_k + 2 alpha P) + 2 ||P|| r_k`` over the grid (< 0).
    grid_points : int
        Number of theta2 grid points.
    status : str
        The solver's status at the certified alpha.
    elapsed_s : float
        Wall time, s.
    reason : str
        Why it is not certified (``''`` when it is).
    n_solves : int
        LMI solves of the bisection.
    scaling : numpy.ndarray or None
        The diagonal of T (``P`` is for ``x' = T^-1 x``; :attr:`PlantErrorSystem.scaling`).
    n_cached_solves : int
        Of the ``n_solves``, those answered from the SDP solution cache (the same program
        solved before; :meth:`rcopt.stability._Lmis.solve`). Each P is re-checked either way.
    """

    scope: str
    alpha: float
    P: np.ndarray | None = field(repr=False)
    certified: bool
    abscissa: float
    worst_check: float
    grid_points: int
    status: str
    elapsed_s: float
    reason: str = ""
    n_solves: int = 0
    scaling: np.ndarray | None = field(default=None, repr=False)
    n_cached_solves: int = 0


def _check(system: PlantErrorSystem, P: np.ndarray, alpha: float) -> float:
    P = 0.5 * (P + P.T)
    if np.linalg.eigvalsh(P)[0] <= 0:
        return math.inf
    nP = float(np.linalg.norm(P, 2))
    L = np.transpose(system.A, (0, 2, 1)) @ P + P @ system.A + 2 * alpha * P
    return float(np.max(np.linalg.eigvalsh(L)[:, -1] + 2.0 * nP * system.radius))


def _symmetric_basis(nx: int) -> np.ndarray:
    """Basis ``E_ij = e_i e_j^T + e_j e_i^T`` (i < j) and ``e_i e_i^T`` of symmetric (nx, nx)."""
    out = []
    for i in range(nx):
        for j in range(i, nx):
            E = np.zeros((nx, nx))
            E[i, j] = E[j, i] = 1.0
            out.append(E)
    return np.array(out)


def certify_plant_decay(
    system: PlantErrorSystem,
    *,
    tolerance: float = 0.02,
    margin: float = 1e-7,
    max_solves: int = 20,
) -> PlantDecayCertificate:
    """Largest decay rate alpha, by bisection, with a common P proven over every theta2.

    Each step solves (Clarabel, through :mod:`rcopt.stability`'s SDP builder) ``P >= I``,
    ``P <= t I`` and ``A_k^T P + P A_k + 2 alpha P + 2 t r_k I <= -margin I`` at every grid
    point, which with ``||A(theta) - A(theta_k)|| <= r_k`` proves the LMI on the whole range;
    a step counts only if the numpy re-check of the returned P passes. The problem is built
    once; each bisection step only changes alpha, which multiplies P in the grid LMIs. The
    bisection tries half the spectral bound first (then alpha = 0, stability alone, if that
    fails) and stops when the bracket is below ``tolerance`` times its upper end or after
    ``max_solves`` solves; the certified alpha is a proven lower bound either way.
    """
    from rcopt.stability import LmiSettings, _Lmis

    t0 = time.perf_counter()
    nx = system.A.shape[1]
    abscissa = float(np.max(np.linalg.eigvals(system.A).real))
    best: tuple[float, np.ndarray | None, float, str] = (0.0, None, math.inf, "none")
    basis = _symmetric_basis(nx)
    nb = basis.shape[0]
    eye = np.eye(nx)
    # z = [p; t]: P = sum_i p_i E_i, I <= P <= t I; built once, the bisection changes alpha only
    P_c = np.concatenate([basis, np.zeros((1, nx, nx))])
    t_c = np.zeros((nb + 1, nx, nx))
    t_c[nb] = eye
    prog = _Lmis(nb + 1)
    prog.psd(P_c, -eye)
    prog.psd(t_c - P_c, 0.0 * eye)
    for Ak, rk in zip(system.A, system.radius, strict=True):
        lin = np.concatenate([np.einsum("ji,bjk->bik", Ak, basis) + basis @ Ak,
                              2.0 * rk * eye[None]])
        # -(A_k^T P + P A_k + 2 alpha P + 2 r_k t I + m I) >= 0
        prog.psd(-lin, -margin * eye, param_coeff=-2.0 * P_c)
    objective = np.zeros(nb + 1)
    objective[nb] = 1.0  # the smallest t: the best-conditioned P
    options = LmiSettings().solver_options
    n_solves = 0

    def attempt(alpha: float) -> tuple[np.ndarray | None, float, str]:
        nonlocal n_solves
        n_solves += 1
        status, z = prog.solve(objective, options, t=alpha)
        if z is None:
            return None, math.inf, status
        Pv = np.tensordot(z[:nb], basis, axes=1)
        return Pv, _check(system, Pv, alpha), status

    lo, hi = 0.0, max(-abscissa, 0.0)
    status0 = "not solved: the frozen system has an eigenvalue in the closed right half plane"
    if hi > 0:
        # first half the spectral bound (usually feasible, and then alpha = 0 need not be
        # solved), else stability alone
        Pv, chk, status0 = attempt(0.5 * hi)
        if Pv is not None and chk < 0:
            lo, best = 0.5 * hi, (0.5 * hi, Pv, chk, status0)
        else:
            hi = 0.5 * hi
            Pv, chk, status0 = attempt(0.0)
            if Pv is not None and chk < 0:
                best = (0.0, Pv, chk, status0)
        if best[1] is not None:
            while hi - lo > tolerance * max(hi, 1e-9) and n_solves < max_solves:
                mid = 0.5 * (lo + hi)
                Pv, chk, st = attempt(mid)
                if Pv is not None and chk < 0:
                    lo, best = mid, (mid, Pv, chk, st)
                else:
                    hi = mid
    alpha, Pv, chk, st = best
    certified = Pv is not None
    if certified:
        reason = ""
    elif hi <= 0:
        reason = (f"the frozen error system has spectral abscissa {abscissa:.4g} 1/s >= 0 at "
                  "some configuration")
    else:
        reason = (f"no P found on the {system.grid_rad.size}-point grid even for alpha = 0 "
                  f"(solver status {status0}; the proven between-grid bound may be too large)")
    return PlantDecayCertificate(
        scope="plant of the file", alpha=alpha, P=Pv, certified=certified,
        abscissa=abscissa, worst_check=chk, grid_points=int(system.grid_rad.size), status=st,
        elapsed_s=time.perf_counter() - t0, reason=reason, n_solves=n_solves,
        scaling=system.scaling, n_cached_solves=prog.n_cached,
    )


# ============================================================================================
# The plant's error system with friction, disturbance and model error as bounded inputs
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class PlantInputBounds:
    r"""Proven per-joint bounds of the exogenous torque of the plant's error system.

    The torque :math:`w = \delta - (M_p - M_n)\ddot q_r` with :math:`\delta = \tau_{dist} - f_p
    + f_n + h_n(q, \dot q) - h_p(q, \dot q, \text{base})` (docs/plant-certificate.md, "The
    error system for the plant: gain"). Every term is bounded from the file's coefficients and
    the reference's peak rates; the velocity terms also depend on a bound ``E`` of the tracking
    error's rate (:meth:`bound`), closed by :func:`certify_plant_gain`'s fixed point.

    Attributes
    ----------
    disturbance : numpy.ndarray
        ``|offset| + |amplitude|`` of ``[plant.disturbance]``, N m.
    friction_static : numpy.ndarray
        Plant plus model friction at zero rate (breakaway torque with Stribeck, else Coulomb), N m:
        ``|f(v)| <= T_brk + b |v|`` since ``x exp(-x^2) <= 1/sqrt(2e)`` and ``|tanh| <= 1``.
    friction_viscous : numpy.ndarray
        Plant plus model viscous coefficients, N m s/rad.
    gravity : numpy.ndarray
        ``max_q |g_n(q) - g_p(q)|`` per joint on a fixed base, N m.
    base_gravity : numpy.ndarray
        Bound of the plant's gravity change from the base's pitch and heave, N m.
    base_inertial : numpy.ndarray
        ``max_q |M_p(q) e_1| max|theta0''|``, N m.
    coriolis_model_error : float
        ``|beta_n - beta_p|`` (``beta = M1[0, 1]``), kg m^2: the Coriolis torques are
        ``beta sin(theta2) (-(2 v1 v2 + v2^2), v1^2)``.
    coriolis_plant : float
        ``|beta_p|``, for the pitch rate's share.
    pitch_rate : float
        ``max |theta0'|``, rad/s.
    inertia : numpy.ndarray
        ``sum_j (|D0_ij| + |D1_ij|) max|qdd_r,j|`` with ``M_p - M_n = D0 + D1 cos theta2``, N m.
    dq_ref : numpy.ndarray
        ``max |dq_r|`` of the reference at its samples, rad/s.
    ddq_ref : numpy.ndarray
        ``max |ddq_r|`` of the reference at its samples, rad/s^2.
    not_covered : tuple of str
        Parts of the file's plant that have no bound here (torque noise, a random disturbance
        amplitude, sensors, initial-state errors): the error bound does not cover them.
    """

    disturbance: np.ndarray
    friction_static: np.ndarray
    friction_viscous: np.ndarray
    gravity: np.ndarray
    base_gravity: np.ndarray
    base_inertial: np.ndarray
    coriolis_model_error: float
    coriolis_plant: float
    pitch_rate: float
    inertia: np.ndarray
    dq_ref: np.ndarray
    ddq_ref: np.ndarray
    not_covered: tuple[str, ...] = ()

    def bound(self, rate_error: np.ndarray | float = 0.0) -> np.ndarray:
        """``W_j >= |w_j(t)|`` while ``|edot_j(t)| <= rate_error_j``, N m per joint."""
        v = self.dq_ref + np.broadcast_to(np.asarray(rate_error, float), self.dq_ref.shape)
        om = self.pitch_rate
        quad = np.array([2 * v[0] * v[1] + v[1] ** 2, v[0] ** 2])
        # the plant sees w = dq + e1 theta0': the change of its Coriolis torque
        quad_base = np.array([2 * om * v[1], om * (2 * v[0] + om)])
        return (self.disturbance + self.friction_static + self.friction_viscous * v
                + self.gravity + self.base_gravity + self.base_inertial
                + self.coriolis_model_error * quad + self.coriolis_plant * quad_base
                + self.inertia)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields (numpy arrays as lists)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _friction_parts(friction: object | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    stat, visc = np.zeros(n), np.zeros(n)
    if friction is None:
        return stat, visc
    for j, jf in enumerate(friction.joints()):  # type: ignore[attr-defined]
        brk = jf.breakaway_torque
        stat[j] = abs(jf.coulomb_torque) if brk is None else max(abs(brk), abs(jf.coulomb_torque))
        visc[j] = abs(jf.viscous_coefficient)
    return stat, visc


def plant_input_bounds(
    spec: ProblemSpec, dq_ref: np.ndarray, ddq_ref: np.ndarray
) -> PlantInputBounds:
    """Bounds of the plant's exogenous torque from the file and the reference's peaks.

    Parameters
    ----------
    spec : ProblemSpec
        A planar two-link problem.
    dq_ref, ddq_ref : array_like, shape (2,)
        Peaks of ``|dq_r|`` and ``|ddq_r|`` of the reference per joint.
    """
    r, p = spec.robot, spec.plant
    t = p.resolved(r)
    g0 = float(r.gravity)
    ms, ls, cs = (np.asarray(x, float) for x in (r.masses, r.lengths, r.com or r.lengths))
    mp, lp, cp = (np.asarray(t[k], float) for k in ("masses", "lengths", "com"))
    model = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    plant = inertia_matrices(t["masses"], t["lengths"], t["com"], t["inertias"])
    d = p.disturbance
    dist = (np.zeros(2) if d is None
            else np.abs(np.asarray(d.offset, float)) + np.abs(np.asarray(d.amplitude, float)))
    fs_p, fv_p = _friction_parts(p.friction if p.friction is not None else r.friction, 2)
    fs_n, fv_n = _friction_parts(r.friction, 2)
    # g(q) = g (a1 cos q1 + a2 cos(q1 + q2), a2 cos(q1 + q2)), a1 = m1 c1 + m2 l1, a2 = m2 c2
    a_n = np.array([ms[0] * cs[0] + ms[1] * ls[0], ms[1] * cs[1]])
    a_p = np.array([mp[0] * cp[0] + mp[1] * lp[0], mp[1] * cp[1]])
    da = np.abs(a_n - a_p)
    gravity = g0 * np.array([da[0] + da[1], da[1]])
    # base: V = sum m_i a^T R(theta0) p_i, so the gravity torque changes by at most
    # s_j |R(theta0)^T a - (0, g)| <= s_j (|zdd_b| + 2 |sin(theta0 / 2)| (g + |zdd_b|))
    b = spec.base
    th0 = b.pitch_amplitude_rad if b is not None else 0.0
    wth = 2 * math.pi * (b.pitch_frequency_hz if b is not None else 0.0)
    zdd = b.heave_amplitude_m_s2 if b is not None else 0.0
    s = np.array([a_p[0] + a_p[1], a_p[1]])
    base_gravity = s * (abs(zdd) + 2 * abs(math.sin(min(abs(th0), math.pi) / 2)) * (g0 + abs(zdd)))
    base_inertial = (np.abs(plant[0][:, 0]) + np.abs(plant[1][:, 0])) * abs(th0) * wth**2
    D0, D1 = plant[0] - model[0], plant[1] - model[1]
    inertia = (np.abs(D0) + np.abs(D1)) @ np.asarray(ddq_ref, float)
    nc = []
    if any(p.noise_torque_std):
        nc.append("[plant].noise_torque_std (white noise has no bound)")
    if d is not None and any(d.amplitude_rel_std):
        nc.append("[plant.disturbance].amplitude_rel_std (a normal draw has no bound)")
    if p.sensors is not None and any(p.sensors.q_noise_std + p.sensors.dq_noise_std
                                     + p.sensors.q_resolution):
        nc.append("[plant.sensors] (measurement noise and quantisation)")
    if any(p.initial_q_std) or any(p.initial_dq_std):
        nc.append("[plant].initial_q_std / initial_dq_std (the bound is for a start on the "
                  "reference)")
    return PlantInputBounds(
        disturbance=dist, friction_static=fs_p + fs_n, friction_viscous=fv_p + fv_n,
        gravity=gravity, base_gravity=base_gravity, base_inertial=base_inertial,
        coriolis_model_error=abs(float(model[1][0, 1] - plant[1][0, 1])),
        coriolis_plant=abs(float(plant[1][0, 1])), pitch_rate=abs(th0) * wth,
        inertia=inertia, dq_ref=np.abs(np.asarray(dq_ref, float)),
        ddq_ref=np.abs(np.asarray(ddq_ref, float)), not_covered=tuple(nc),
    )


@dataclass(frozen=True, kw_only=True)
class PlantGainSystem:
    r"""The plant's error system with the exogenous torque as input, on a theta2 grid.

    State ``x = [e; edot; tau_hat]`` (observer A) or ``[e; edot]`` (no observer), input the
    torque w of :class:`PlantInputBounds`, learning input zero (the feedback loop of a first
    trial). With ``R = M_p^-1 M_n`` and ``N = M_n M_p^-1``, exactly (no term neglected; theta2
    may vary in time):

    .. math::

        \ddot e = -R K_p e - R K_d \dot e - M_p^{-1}\hat\tau + M_p^{-1} w, \qquad
        \dot{\hat\tau} = K (M_n - N M_n)(K_p e + K_d\dot e) - K N\hat\tau + K N w.

    Attributes
    ----------
    A, B : numpy.ndarray, shapes (K, nx, nx) and (K, nx, 2)
        In the balanced coordinates ``x = T x'`` (``scaling`` is T's diagonal).
    radius_A, radius_B : numpy.ndarray, shape (K,)
        Proven bounds of ``||A(theta) - A_k||`` and ``||B(theta) - B_k||`` on each grid cell.
    grid_rad : numpy.ndarray
        The theta2 grid over [0, pi] (A and B are even in theta2).
    max_gap_rad : float
        Half the grid spacing: every theta2 is within it of a grid point (or of its mirror).
    scaling : numpy.ndarray, shape (nx,)
        The diagonal of T.
    model, plant : (M0, M1)
        Inertia matrices.
    """

    A: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)
    radius_A: np.ndarray = field(repr=False)
    radius_B: np.ndarray = field(repr=False)
    grid_rad: np.ndarray = field(repr=False)
    max_gap_rad: float
    scaling: np.ndarray = field(repr=False)
    model: tuple[np.ndarray, np.ndarray] = field(repr=False)
    plant: tuple[np.ndarray, np.ndarray] = field(repr=False)
    Kp: np.ndarray
    Kd: np.ndarray
    observer_gain: np.ndarray | None

    def AB_at(self, theta_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` at any theta2 in the original coordinates ``[e; edot; tau_hat]``."""
        c = math.cos(theta_rad)
        return _AB_gain(self.model[0] + c * self.model[1], self.plant[0] + c * self.plant[1],
                        self.Kp, self.Kd, self.observer_gain)


def _AB_gain(Mn: np.ndarray, Mp: np.ndarray, Kp: np.ndarray, Kd: np.ndarray,
             k: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    n = Mn.shape[0]
    Kp_, Kd_ = np.diag(Kp), np.diag(Kd)
    Mpi = np.linalg.inv(Mp)
    R = Mpi @ Mn
    nx = 3 * n if k is not None else 2 * n
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    A[:n, n : 2 * n] = np.eye(n)
    A[n : 2 * n, :n] = -R @ Kp_
    A[n : 2 * n, n : 2 * n] = -R @ Kd_
    B[n : 2 * n] = Mpi
    if k is not None:
        K = np.diag(k)
        N = Mn @ Mpi
        X = K @ (Mn - N @ Mn)
        A[n : 2 * n, 2 * n :] = -Mpi
        A[2 * n :, :n] = X @ Kp_
        A[2 * n :, n : 2 * n] = X @ Kd_
        A[2 * n :, 2 * n :] = -K @ N
        B[2 * n :] = K @ N
    return A, B


def plant_gain_system(spec: ProblemSpec, *, grid_step_deg: float = 2.0) -> PlantGainSystem:
    """The plant's error system with the exogenous torque as input (:class:`PlantGainSystem`).

    The between-grid radii use the same proven bounds as :func:`plant_error_system`
    (``|cos theta - cos theta_k| <= d_k``, the ``M^-1`` cover, products). A and B depend on
    theta2 through ``cos theta2`` only, so the grid covers ``[0, pi]`` with step
    ``grid_step_deg``, and that covers every theta2.

    Raises
    ------
    InputError
        For observer B or an arm that is not two-link.
    """
    model, plant, Kp, Kd, k, grid, gap, d, Mn, Mp = _plant_grid(spec, grid_step_deg)
    AB = [_AB_gain(Mn[i], Mp[i], Kp, Kd, k) for i in range(len(grid))]
    A = np.array([a for a, _ in AB])
    B = np.array([b for _, b in AB])
    nrm = lambda X: np.linalg.norm(X, 2, axis=(-2, -1))  # noqa: E731
    Minv_p, r_p = _inv_radius(*plant, grid, d)
    D = Mp - Mn
    dD = d * np.linalg.norm(plant[1] - model[1], 2)
    nD, nMp = nrm(D), nrm(Minv_p)
    nKp, nKd = np.max(np.abs(Kp)), np.max(np.abs(Kd))
    dR = _prod(r_p, nMp, dD, nD)  # R = I - Mp^-1 D
    zero = np.zeros_like(d)
    blocks_A = {(1, 0): dR * nKp, (1, 1): dR * nKd}
    blocks_B = {1: r_p}
    nb = 2
    if k is not None:
        nK = np.max(np.abs(k))
        dN = _prod(dD, nD, r_p, nMp)  # N = I - D Mp^-1
        R = np.eye(2)[None] - Minv_p @ D
        dX = nK * _prod(dD, nD, dR, nrm(R))  # X = K (Mn - N Mn) = K D R
        blocks_A.update({(1, 2): r_p, (2, 0): dX * nKp, (2, 1): dX * nKd, (2, 2): nK * dN})
        blocks_B[2] = nK * dN
        nb = 3
    size = np.zeros((nb, nb))
    for i in range(nb):
        for j in range(nb):
            blk = A[:, 2 * i : 2 * i + 2, 2 * j : 2 * j + 2]
            size[i, j] = np.max(nrm(blk)) + np.max(blocks_A.get((i, j), zero))
    _, (tb, _) = matrix_balance(size, permute=False, separate=True)
    tvec = np.repeat(tb, 2)
    A = A * tvec[None, None, :] / tvec[None, :, None]
    B = B / tvec[None, :, None]
    radius_A = np.sqrt(sum((rr * tb[j] / tb[i]) ** 2 for (i, j), rr in blocks_A.items()))
    radius_B = np.sqrt(sum((rr / tb[i]) ** 2 for i, rr in blocks_B.items()))
    return PlantGainSystem(
        A=A, B=B, radius_A=radius_A, radius_B=radius_B, grid_rad=grid, max_gap_rad=gap,
        scaling=tvec,
        model=model, plant=plant, Kp=Kp, Kd=Kd, observer_gain=k,
    )


#: ``P >= C^T C + floor I`` in :func:`certify_plant_gain` (C picks e; keeps P
#: definite in the directions the bound does not weigh).
PLANT_GAIN_P_FLOOR = 1e-3

#: Weight of ``t >= ||P||`` beside mu in :func:`certify_plant_gain`'s objective.
PLANT_GAIN_T_WEIGHT = 1e-6


@dataclass(frozen=True, kw_only=True)
class PlantGainCertificate:
    r"""Decay rate and peak error bound of the plant's feedback loop with bounded inputs.

    With ``V = x'^T P x'`` the LMI proves :math:`\dot V \le -2\alpha V + \mu |\hat w|^2` for
    every theta2 (``w = diag(W0) w_hat``), so from ``x(0) = 0``
    :math:`V(t) \le \mu \sup|\hat w|^2 / (2\alpha)` and :math:`|e_j(t)| \le \sqrt{c_j^T P^{-1}
    c_j\, V}`. The input bound depends on the rate error (friction, Coriolis); the
    fixed point ``E = E_hat(W(E))`` with ``E_hat < E`` closes the argument by continuity.

    Attributes
    ----------
    scope : str
        ``"plant of the file"``.
    certified : bool
        LMI re-checked in numpy and the fixed point found.
    alpha : float
        Decay rate of V without input, 1/s.
    mu : float
        Gain of the dissipation inequality (scaled input).
    P : numpy.ndarray or None
        For the balanced state ``x' = T^-1 x`` (``scaling``).
    scaling : numpy.ndarray or None
        Diagonal of T.
    input_scale : numpy.ndarray or None
        W0, N m: the input bound at zero rate error, which scales B.
    input_bound : numpy.ndarray or None
        W(E) at the fixed point, N m per joint.
    rate_error_bound : numpy.ndarray or None
        E: proven bound of ``|edot_j|``, rad/s.
    error_bound : numpy.ndarray or None
        Proven bound of ``|e_j(t)|`` over the whole (unsaturated, first) trial, rad.
    worst_check : float
        Largest ``lambda_max(L_k) + (2 r_A + r_B) ||P||`` over the grid (< 0 when proven).
    inputs : PlantInputBounds or None
        The input bounds.
    status : str
        Solver status at the kept alpha.
    n_solves : int
        LMI solves.
    elapsed_s : float
        Wall time, s.
    reason : str
        Why not certified (``''`` when certified).
    not_covered : tuple of str
        What the bound leaves out (from :attr:`PlantInputBounds.not_covered`).
    n_cached_solves : int
        Of the ``n_solves``, those answered from the SDP solution cache (the same program
        solved before); each P is re-checked either way.
    """

    scope: str
    certified: bool
    alpha: float
    mu: float
    P: np.ndarray | None = field(repr=False)
    scaling: np.ndarray | None = field(repr=False)
    input_scale: np.ndarray | None
    input_bound: np.ndarray | None
    rate_error_bound: np.ndarray | None
    error_bound: np.ndarray | None
    worst_check: float
    inputs: PlantInputBounds | None = field(repr=False)
    status: str
    n_solves: int
    elapsed_s: float
    reason: str = ""
    not_covered: tuple[str, ...] = ()
    n_cached_solves: int = 0


def _gain_check(system: PlantGainSystem, Bs: np.ndarray, P: np.ndarray, mu: float,
                alpha: float) -> float:
    P = 0.5 * (P + P.T)
    if np.linalg.eigvalsh(P)[0] <= 0 or not mu > 0:
        return math.inf
    nP = float(np.linalg.norm(P, 2))
    nx, m = Bs.shape[1], Bs.shape[2]
    L = np.zeros((system.A.shape[0], nx + m, nx + m))
    L[:, :nx, :nx] = np.transpose(system.A, (0, 2, 1)) @ P + P @ system.A + 2 * alpha * P
    PB = P @ Bs
    L[:, :nx, nx:] = PB
    L[:, nx:, :nx] = np.transpose(PB, (0, 2, 1))
    L[:, nx:, nx:] = -mu * np.eye(m)
    ra, rb = system.radius_A, system.radius_B
    eps = np.where((ra > 0) & (rb > 0), ra / np.where(rb > 0, rb, 1.0), 1.0)
    L[:, :nx, :nx] += ((2.0 * ra + eps * rb) * nP)[:, None, None] * np.eye(nx)
    L[:, nx:, nx:] += ((rb / eps) * nP)[:, None, None] * np.eye(m)
    return float(np.max(np.linalg.eigvalsh(L)[:, -1]))


@dataclass(frozen=True, kw_only=True)
class PlantGainProgram:
    """The SDP of :func:`certify_plant_gain`, built (numpy arrays) and not yet solved.

    :func:`plant_gain_program` builds it; ``certify_plant_gain(..., program=...)`` solves it.
    Building is Python and numpy work (it holds the GIL), solving is Clarabel's (it releases
    it), so a caller that runs the certificate in a thread can build it first, in its own
    thread, and the solve then starts at once (:func:`rcopt.certificate.certify_problem`).
    The program is the same either way, bit for bit.
    """

    system: PlantGainSystem = field(repr=False)
    inputs: PlantInputBounds = field(repr=False)
    margin: float
    W0: np.ndarray = field(repr=False)
    """The input bound at zero rate error, N m (scales B)."""
    Bs: np.ndarray = field(repr=False)
    cB: float
    scaled: PlantGainSystem = field(repr=False)
    """``system`` with the radius of the scaled B."""
    abscissa: float
    basis: np.ndarray | None = field(repr=False)
    prog: Any = field(repr=False)
    """The :class:`rcopt.stability._Lmis` program (None if the abscissa is >= 0)."""
    objective: np.ndarray | None = field(repr=False)
    build_s: float
    """Wall time of building it, s."""


def plant_gain_program(
    system: PlantGainSystem, inputs: PlantInputBounds, *, margin: float = 1e-7
) -> PlantGainProgram:
    """Build the SDP of :func:`certify_plant_gain` (see there) without solving it."""
    from rcopt.stability import _Lmis

    t0 = time.perf_counter()
    nx, n = system.A.shape[1], system.B.shape[2]
    W0 = np.maximum(inputs.bound(0.0), 1e-9)
    Bs = system.B * W0[None, None, :]
    cB = float(np.max(np.linalg.norm(Bs, 2, axis=(1, 2))))  # w = diag(W0) cB w_hat
    Bs = Bs / cB
    rB = system.radius_B * float(np.max(W0)) / cB
    sysr = dataclasses.replace(system, radius_B=rB)
    abscissa = float(np.max(np.linalg.eigvals(system.A).real))
    if abscissa >= 0:
        return PlantGainProgram(system=system, inputs=inputs, margin=margin, W0=W0, Bs=Bs,
                                cB=cB, scaled=sysr, abscissa=abscissa, basis=None, prog=None,
                                objective=None, build_s=time.perf_counter() - t0)
    basis = _symmetric_basis(nx)
    nb = basis.shape[0]
    nz = nb + 2  # p, t, mu
    sz = nx + n
    eye = np.eye(sz)
    Ce = np.zeros((n, nx))
    Ce[np.arange(n), np.arange(n)] = 1.0  # e' (the bound of e = t_e e' follows from P^-1)
    prog = _Lmis(nz)
    Pc = np.zeros((nz, nx, nx))
    Pc[:nb] = basis
    prog.psd(Pc, -(Ce.T @ Ce) - PLANT_GAIN_P_FLOOR * np.eye(nx))
    tc = np.zeros((nz, nx, nx))
    tc[nb] = np.eye(nx)
    prog.psd(tc - Pc, np.zeros((nx, nx)))
    # every grid point at once (each entry is one product with a 0/1 basis matrix, the same
    # operations as one point at a time: the same program bit for bit)
    K = sysr.A.shape[0]
    ra, rb = sysr.radius_A, sysr.radius_B
    co = np.zeros((K, nz, sz, sz))
    co[:, :nb, :nx, :nx] = np.einsum("kji,bjl->kbil", sysr.A, basis) + basis[None] @ sysr.A[:, None]
    EB = basis[None] @ Bs[:, None]
    co[:, :nb, :nx, nx:] = EB
    co[:, :nb, nx:, :nx] = np.swapaxes(EB, -1, -2)
    # [[0, P dB], [dB^T P, 0]] <= blkdiag(eps ||P dB|| I, ||P dB|| / eps I), eps = r_A / r_B
    both = (rb > 0) & (ra > 0)
    eps = np.divide(ra, rb, out=np.ones_like(ra), where=both)
    co[:, nb, :nx, :nx] = (2.0 * ra + eps * rb)[:, None, None] * np.eye(nx)
    co[:, nb, nx:, nx:] = (rb / eps)[:, None, None] * np.eye(n)
    co[:, nb + 1, nx:, nx:] = -np.eye(n)
    par = np.zeros((nz, sz, sz))
    par[:nb, :nx, :nx] = 2.0 * basis
    prog.psd_blocks(-co, np.broadcast_to(-margin * eye, (K, sz, sz)),
                    param_coeff=np.broadcast_to(-par, (K, nz, sz, sz)))
    prog.stack()  # the solve then starts at once
    objective = np.zeros(nz)
    objective[nb + 1] = 1.0
    objective[nb] = PLANT_GAIN_T_WEIGHT  # a little weight on ||P||: a bounded, well-posed P
    return PlantGainProgram(system=system, inputs=inputs, margin=margin, W0=W0, Bs=Bs, cB=cB,
                            scaled=sysr, abscissa=abscissa, basis=basis, prog=prog,
                            objective=objective, build_s=time.perf_counter() - t0)


def certify_plant_gain(
    system: PlantGainSystem,
    inputs: PlantInputBounds,
    *,
    alpha_fractions: tuple[float, ...] = (0.4,),
    margin: float = 1e-7,
    max_fixed_point_iterations: int = 200,
    program: PlantGainProgram | None = None,
) -> PlantGainCertificate:
    """Certify a decay rate and a peak bound of the tracking error for the plant of the file.

    For each ``alpha = f * (-abscissa)`` of ``alpha_fractions`` solve (Clarabel) ``min mu``
    subject to ``P >= C^T C`` (C picks e), ``P <= t I`` and, at every grid point,
    ``[[A_k^T P + P A_k + 2 alpha P, P B_k], [B_k^T P, -mu I]] + (2 r_A + r_B) t I <= -margin
    I``, which with the proven between-grid radii holds for every theta2, also time-varying.
    Each P is re-checked in numpy; the alpha with the smallest error bound is kept. The input
    bound's dependence on the rate error is closed by a fixed-point iteration (see
    :class:`PlantGainCertificate`).

    ``program``: the program of :func:`plant_gain_program` for the same ``system``,
    ``inputs`` and ``margin``, built before (it is solved here; ``elapsed_s`` includes its
    build time).
    """
    from rcopt.stability import LmiSettings

    t0 = time.perf_counter()
    if program is None:
        program = plant_gain_program(system, inputs, margin=margin)
    elif (program.system is not system or program.inputs is not inputs
          or program.margin != margin):
        raise InputError("certify_plant_gain: the program was built for another system, "
                         "inputs or margin; expected plant_gain_program(system, inputs, "
                         "margin=margin) of these.")
    else:  # built before: its time counts too
        t0 -= program.build_s
    nx, n = system.A.shape[1], system.B.shape[2]
    W0, Bs, cB, sysr, abscissa = (program.W0, program.Bs, program.cB, program.scaled,
                                  program.abscissa)
    empty = dict(P=None, scaling=None, input_scale=W0, input_bound=None, rate_error_bound=None,
                 error_bound=None, inputs=inputs, not_covered=inputs.not_covered)
    if abscissa >= 0:
        return PlantGainCertificate(
            scope="plant of the file", certified=False, alpha=0.0, mu=math.inf,
            worst_check=math.inf, status="not solved", n_solves=0,
            elapsed_s=time.perf_counter() - t0,
            reason=f"the frozen error system has spectral abscissa {abscissa:.4g} 1/s >= 0",
            **empty)
    basis, prog, objective = program.basis, program.prog, program.objective
    assert basis is not None and objective is not None
    nb = basis.shape[0]
    tv = system.scaling
    options = LmiSettings().solver_options
    best: dict | None = None
    n_solves = 0
    status = "none"
    for f in alpha_fractions:
        alpha = f * (-abscissa)
        n_solves += 1
        status, z = prog.solve(objective, options, t=alpha)
        if z is None:
            continue
        Pv = np.tensordot(z[:nb], basis, axes=1)
        Pv = 0.5 * (Pv + Pv.T)
        mu = float(z[nb + 1]) * (1 + 1e-9)
        chk = _gain_check(sysr, Bs, Pv, mu, alpha)
        if not chk < 0:
            continue
        Pinv = np.linalg.inv(Pv)
        ce = np.array([Pinv[j, j] * tv[j] ** 2 for j in range(nx)])  # c_j^T P^-1 c_j

        def bounds(E: np.ndarray, mu=mu, alpha=alpha, ce=ce) -> tuple[np.ndarray, np.ndarray]:
            W = inputs.bound(E)
            vmax = mu * cB**2 * float(np.sum((W / W0) ** 2)) / (2.0 * alpha)
            return W, np.sqrt(ce * vmax)

        E = np.zeros(n)
        ok = False
        for _ in range(max_fixed_point_iterations):
            _, xb = bounds(E)
            E_new = xb[n : 2 * n]
            if np.all(E_new <= E * (1 - 1e-6)) and np.all(E > 0):
                ok = True
                break
            if not np.all(np.isfinite(E_new)) or np.any(E_new > 1e6):
                break
            E = E_new * (1 + 1e-3)
        if not ok:
            continue
        W, xb = bounds(E)
        cand = dict(alpha=alpha, mu=mu, P=Pv, chk=chk, status=status, W=W, E=E, eb=xb[:n])
        if best is None or np.max(cand["eb"]) < np.max(best["eb"]):
            best = cand
    el = time.perf_counter() - t0
    if best is None:
        return PlantGainCertificate(
            scope="plant of the file", certified=False, alpha=0.0, mu=math.inf,
            worst_check=math.inf, status=status, n_solves=n_solves, elapsed_s=el,
            n_cached_solves=prog.n_cached,
            reason=(f"no P on the {system.grid_rad.size}-point grid for alpha = "
                    + ", ".join(f"{f:g}" for f in alpha_fractions) + " times the spectral "
                    "bound, or no fixed point of the rate-error bound (the friction and "
                    "Coriolis inputs grow faster than the loop rejects them)"),
            **empty)
    return PlantGainCertificate(
        scope="plant of the file", certified=True, alpha=best["alpha"], mu=best["mu"],
        P=best["P"], scaling=system.scaling, input_scale=W0, input_bound=best["W"],
        rate_error_bound=best["E"], error_bound=best["eb"], worst_check=best["chk"],
        inputs=inputs, status=best["status"], n_solves=n_solves, elapsed_s=el,
        not_covered=inputs.not_covered, n_cached_solves=prog.n_cached,
    )
