r"""A proven finite-horizon bound of the plant's lifted learning operator over a rho range.

:func:`rcopt.plant_ilc.symbol_bound` bounds the symbol of the mismatched mode loop, which bounds
the lifted operator only where that operator is a finite section of a Toeplitz operator
(delta in {0, 1}, no Q-filter). With a Q-filter (its row normalisation at the horizon's ends)
or delta >= 2 (the held last sample) the horizon's end rows are not covered. This module proves
an upper bound of

.. math::

    \sup_{\rho\in[\rho_-,\rho_+]} \|X_\rho\|_2, \qquad X_\rho = Q (I - S_\Delta H_\rho)

on the trial's N samples, for the sampled (RK4) mode loop
:math:`x_{k+1} = \Phi(\rho) x_k + \Gamma(\rho) w_k` of :mod:`rcopt.plant_ilc`, whose Markov
parameters :math:`c_m(\rho) = C \Phi(\rho)^m \Gamma(\rho)` fill the lower triangular Toeplitz
:math:`H_\rho`.

1. **At a grid point** :math:`\rho_c` the nominal construction of docs/stability.md §2 ("The
   proven upper bound", :func:`rcopt.ilc_convergence._lifted_upper_bound`) bounds the operator
   of the computed Markov parameters :math:`\hat c_m`: Markov tail cut with the exact l1 tail,
   banded Cholesky test of :math:`\sigma^2 K K^T - T_L T_L^T` with an a posteriori rounding
   bound. A Lanczos value of :math:`\|\hat X_{\rho_c}\|_2` (a lower bound) starts it.
2. **Between grid points.** :math:`X_\rho - \hat X_{\rho_c} = -Q S_\Delta (H_\rho - \hat H)` and
   :math:`H_\rho - \hat H` is lower triangular Toeplitz, so

   .. math::

       \|X_\rho\|_2 \le \|\hat X_{\rho_c}\|_2 + \|Q\|_2 \|S_\Delta\|_2
       \sum_{m<N} |c_m(\rho) - \hat c_m| .

   With :math:`t = \rho - \rho_c`, :math:`\Phi(\rho) = \hat\Phi + t\Phi_1 + E_2(t)`
   (:math:`\Phi(\rho)` is a polynomial of degree 4 in t with exact coefficients,
   :func:`rcopt.plant_ilc._rk4_polynomials`; :math:`E_2` holds the powers :math:`t^{\ge 2}`
   and the rounding of :math:`\hat\Phi`, :math:`\Phi_1`), the exact first-order part is
   computed: :math:`z_{m+1} = \hat\Phi z_m + \Phi_1 \hat y_m`, :math:`z_0 = \Gamma_1`
   (:math:`z_m = d x_m / d\rho`). The remainder :math:`e_m = x_m(\rho) - \hat y_m - t z_m`
   obeys

   .. math::

       e_{m+1} = \hat\Phi e_m + (t\Phi_1 + E_2) e_m + t^2 \Phi_1 z_m
                 + E_2 (\hat y_m + t z_m) - r_m - t s_m

   (:math:`r_m, s_m` the rounding of the two recursions), so in a norm
   :math:`\|x\|_T = \|T x\|_2` in which :math:`\hat\Phi` contracts (:math:`T^T T` solves a
   discrete Lyapunov equation of :math:`\hat\Phi / \lambda`, :math:`\lambda` between the
   spectral radius and 1, the best of five),
   :math:`D_{m+1} = (\ell + \epsilon) D_m + b_m \ge \|e_{m+1}\|_T` with
   :math:`\ell \ge \|\hat\Phi\|_T`, :math:`\epsilon \ge \|t\Phi_1 + E_2\|_T` and
   :math:`b_m` the norms of the other terms; :math:`D_0` bounds :math:`\|e_0\|_T` from the
   polynomial of :math:`\Gamma(\rho)`. Entrywise bounds pass into the weighted norm by
   :math:`|T M T^{-1}| \le |T||M||T^{-1}|`. Then

   .. math::

       \sum_{m<N} |c_m(\rho) - \hat c_m| \le r \sum_m |C z_m| + \sum_m \big(
       \|T^{-T} C^T\|_2 D_m + \text{rounding of } \hat c_m, C z_m \big).

3. **Adaptive grid.** A cell whose variation term takes more than 3/4 of the room below
   ``1 - margin`` is split before its grid point's Cholesky (the variation is cheap, the
   Cholesky costs O(N L^2)); the rest of the room sets the grid point's tail budget (fewer
   lags for more room), and its first ``sigma`` is tried at the Lanczos value plus 1.05
   budgets, so that one factorisation usually suffices. A cell is certified when its
   grid-point bound plus its variation term is below ``1 - margin``; the search stops "not
   certified" as soon as a Lanczos value (a norm that is attained) reaches ``1 - margin``, or
   when a cell narrower than ``min_half_width`` still does not decide.

The 3 x 3 norms in the weighted norm (``||T M T^-1||_2``, computed with a numerical inverse of
T) carry a relative safety factor of ``1 + 1e-6`` and the weighting is used only when
``cond(T) <= 1e6``, so the rounding of those few small products (relative ``cond(T) u``,
about 2e-10 at most) is covered many times over. The bound is for the operator of the exact
RK4 mode loop's Markov parameters and the computed filter scale (the operator the simulator
applies), on the horizon of the trial; with the ``M_n``-weighted split of
:func:`rcopt.plant_ilc.plant_ilc_analysis` it bounds the two-joint frozen operator.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from rcopt._validation import check_scalar
from rcopt.errors import InputError
from rcopt.ilc import q_filter_pole
from rcopt.ilc_convergence import (
    IlcAnalysisSettings,
    _gamma,
    _kk_band,
    _lanczos_norm,
    _Lifted,
    _lifted_upper_bound,
)
from rcopt.plant_ilc import _mode_matrices, _rk4_polynomials, mode_loop

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.plant_ilc import PlantIlcAnalysis
    from rcopt.problem import ProblemSpec

__all__ = [
    "LiftedCell",
    "LiftedPlantBound",
    "markov_variation_bound",
    "lifted_norm_at",
    "lifted_plant_bound",
    "with_lifted_bound",
]

_U = float(np.finfo(float).eps) / 2.0
#: Relative safety factor on the 3 x 3 norms of the weighted norm (module docstring).
_SMALL_NORM_SAFETY = 1.0 + 1e-6
_MAX_COND_T = 1e6


@dataclass(frozen=True, kw_only=True)
class LiftedCell:
    """One cell of the rho grid and what was proven on it.

    Attributes
    ----------
    rho_lo, rho_hi : float
        The cell.
    rho_c : float
        Its grid point (centre).
    lower : float
        Lanczos value of ``||X_rho_c||_2`` (attained, a lower bound).
    upper_at_centre : float or None
        Proven bound at the grid point (None: not computed, the cell was split first).
    variation : float
        Proven bound of ``||X_rho - X_rho_c||_2`` over the cell.
    """

    rho_lo: float
    rho_hi: float
    rho_c: float
    lower: float
    upper_at_centre: float | None
    variation: float


@dataclass(frozen=True, kw_only=True)
class LiftedPlantBound:
    """A proven bound of ``sup_rho ||Q (I - S_Delta H_rho)||_2`` on the trial's horizon.

    Attributes
    ----------
    upper : float
        Proven bound over the rho range (``inf`` when not decided).
    lower : float
        Largest Lanczos value found (attained at ``rho``).
    rho : float
        Where ``lower`` was found.
    rho_min, rho_max : float
        The range.
    n_samples : int
        Horizon N.
    delta : int
        Shift in samples.
    q_filter_cutoff_hz : float or None
        The Q-filter's cut-off, Hz.
    decided : bool
        True if every cell was certified below ``decide_at`` (then ``upper < decide_at``).
    decide_at : float
        ``1 - margin``.
    reason : str
        Why not decided (empty when decided).
    cells : tuple of LiftedCell
        The final rho grid (certified cells, and the cell that stopped the search).
    accuracy : float
        ``upper - lower``: the gap between the proven bound and the attained value (``inf``
        when not decided).
    method : str
        Short description of the proof.
    elapsed_s : float
        Wall time, s.
    """

    upper: float
    lower: float
    rho: float
    rho_min: float
    rho_max: float
    n_samples: int
    delta: int
    q_filter_cutoff_hz: float | None
    decided: bool
    decide_at: float
    reason: str
    cells: tuple[LiftedCell, ...]
    accuracy: float
    method: str
    elapsed_s: float



def _weighted_norm(Phi: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray] | None:
    """``T`` with ``||x||_T = ||T x||`` in which ``Phi`` contracts toward ``lam``, and ``T^-1``.

    ``P = T^T T`` solves ``(Phi / lam)^T P (Phi / lam) - P = -I``. None when that fails or
    ``cond(T)`` exceeds the limit of the module docstring.
    """
    try:
        P = solve_discrete_lyapunov((Phi / lam).T, np.eye(Phi.shape[0]))
        P = 0.5 * (P + P.T)
        T = np.linalg.cholesky(P).T
        Ti = np.linalg.inv(T)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(T)) or np.linalg.cond(T) > _MAX_COND_T:
        return None
    return T, Ti


def _tnorm(T: np.ndarray, Ti: np.ndarray, M: np.ndarray) -> float:
    """``||M||_T = ||T M T^-1||_2`` with the safety factor."""
    return float(np.linalg.norm(T @ M @ Ti, 2)) * _SMALL_NORM_SAFETY


def _markov_states(Phi: np.ndarray, Gam: np.ndarray, n: int) -> np.ndarray:
    """``y_m = fl(Phi y_{m-1})``, ``y_0 = Gamma``, exactly as
    :func:`rcopt.plant_ilc.mode_markov_parameters` computes them, shape (n, n_states)."""
    out = np.empty((n, Gam.size))
    x = Gam.copy()
    for m in range(n):
        out[m] = x
        x = Phi @ x
    return out


def markov_variation_bound(
    rho_c: float,
    half_width: float,
    *,
    Kp: float,
    Kd: float,
    observer_gain: float | None,
    kp: float,
    kd: float,
    sample_time_s: float,
    n_samples: int,
) -> tuple[np.ndarray, float]:
    r"""The computed Markov parameters at ``rho_c`` and a proven bound of their l1 variation.

    Returns ``(c_hat, V)`` with ``c_hat`` shape (N,), ``kp e + kd de`` of
    :func:`rcopt.plant_ilc.mode_markov_parameters` (the same floating-point numbers), and

    .. math::

        V \ge \sup_{|\rho - \rho_c| \le r} \sum_{m<N} |c_m(\rho) - \hat c_m|,

    :math:`c_m(\rho)` the exact Markov parameters of the RK4 mode loop (module docstring,
    step 2). ``half_width = 0`` bounds the rounding alone. ``V`` is ``inf`` when no weighted
    norm is found.

    Examples
    --------
    >>> c, V = markov_variation_bound(0.95, 1e-4, Kp=100, Kd=20, observer_gain=40, kp=100,
    ...                               kd=20, sample_time_s=1e-3, n_samples=1000)
    >>> c.shape, bool(0.0 < V < 0.05)
    ((1000,), True)
    """
    from scipy.signal import lfilter  # here: importing scipy.signal takes a while

    r = check_scalar("half_width", half_width, nonnegative=True)
    n = int(check_scalar("n_samples", n_samples, integer=True, positive=True))
    loop = mode_loop(rho_c, Kp=Kp, Kd=Kd, observer_gain=observer_gain, kp=kp, kd=kd,
                     sample_time_s=sample_time_s)
    Phi, Gam = loop.Phi, loop.Gamma
    y = _markov_states(Phi, Gam, n)
    c_hat = kp * y[:, 0] + kd * y[:, 1]
    h = loop.sample_time_s
    A0, A1, B0, B1 = _mode_matrices(loop.Kp, loop.Kd, loop.observer_gain)
    rc = np.array([loop.rho])
    Pp, Gp = _rk4_polynomials(rc, A0, A1, B0, B1, h)
    Pp, Gp = Pp[0], Gp[0]
    # entrywise magnitudes of the same computations: bound the rounding of every coefficient
    Ac = np.abs(A0 + loop.rho * A1)
    Pa, Ga = _rk4_polynomials(np.zeros(1), Ac, np.abs(A1), np.abs(B0 + loop.rho * B1),
                              np.abs(B1), h)
    Pa, Ga = Pa[0], Ga[0]
    g_rnd = _gamma(64)
    powers = r ** np.arange(5)
    C = loop.C
    # the exact first-order sensitivity z_m = d x_m / d rho at rho_c, computed:
    # z_{m+1} = Phi z_m + Phi_1 y_m, z_0 = Gamma_1 (Phi_1, Gamma_1: the t^1 coefficients)
    Phi1, Gam1 = Pp[1], Gp[1]
    z = np.empty_like(y)
    zz = Gam1.copy()
    for m in range(n):
        z[m] = zz
        zz = Phi @ zz + Phi1 @ y[m]
    cz = kp * z[:, 0] + kd * z[:, 1]
    # rounding: |c_hat - C y| and |fl(C z) - C z| (3-term dots), |fl(z_{m+1}) - (Phi z + Phi1 y)|
    out_rnd = _gamma(3) * (np.abs(kp * y[:, 0]) + np.abs(kd * y[:, 1])
                           + r * (np.abs(kp * z[:, 0]) + np.abs(kd * z[:, 1])))
    step_y = np.abs(y) @ np.abs(Phi).T  # |Phi| |y_m|: the rounding r_m of Phi @ y_m
    step_z = _gamma(7) * (np.abs(z) @ np.abs(Phi).T + np.abs(y) @ np.abs(Phi1).T)
    z1 = np.abs(z) @ np.abs(Phi1).T  # |Phi_1| |z_m|, for the t^2 Phi_1 z_m term
    # E2 = Phi(rho) - Phi_hat - t Phi_1 (entrywise bound), and the same for Gamma
    E2_phi = (np.abs(Pp[0] - Phi) + 2.0 * g_rnd * Pa[0] + r * g_rnd * Pa[1]
              + np.einsum("k,kij->ij", powers[2:], np.abs(Pp[2:]) + g_rnd * Pa[2:]))
    E2_gam = (np.abs(Gp[0] - Gam) + 2.0 * g_rnd * Ga[0] + r * g_rnd * Ga[1]
              + np.einsum("k,ki->i", powers[2:], np.abs(Gp[2:]) + g_rnd * Ga[2:]))
    first = r * float(np.sum(np.abs(cz)))
    rad = max(abs(complex(v)) for v in np.linalg.eigvals(Phi))
    lams = ([rad + (1.0 - rad) * f for f in (0.02, 0.05, 0.1, 0.2, 0.4)] if rad < 1.0
            else [rad * (1.0 + f) for f in (1e-3, 1e-2)])
    best = math.inf
    for lam in lams:
        w = _weighted_norm(Phi, lam)
        if w is None:
            continue
        T, Ti = w
        ell = _tnorm(T, Ti, Phi)
        # |T M T^-1| <= |T| |M| |T^-1| entrywise, and the 2-norm is monotone on nonnegative
        # matrices: entrywise bounds give bounds in the weighted norm
        aT, aTi = np.abs(T), np.abs(Ti)
        eps2 = float(np.linalg.norm(aT @ E2_phi @ aTi, 2)) * _SMALL_NORM_SAFETY
        eps = r * _tnorm(T, Ti, Phi1) + eps2  # >= ||Phi(rho) - Phi_hat||_T
        # e_m = x_m(rho) - y_m - t z_m:
        # e_{m+1} = Phi_hat e_m + (Phi(rho) - Phi_hat) e_m + t^2 Phi_1 z_m
        #           + E2 (y_m + t z_m) - r_m - t s_m
        D0 = float(np.linalg.norm(aT @ E2_gam)) * _SMALL_NORM_SAFETY
        Y = np.linalg.norm(y @ T.T, axis=1) * _SMALL_NORM_SAFETY
        Z = np.linalg.norm(z @ T.T, axis=1) * _SMALL_NORM_SAFETY
        b = (r * r * np.linalg.norm(z1 @ aT.T, axis=1) + eps2 * (Y + r * Z)
             + _gamma(3) * np.linalg.norm(step_y @ aT.T, axis=1)
             + r * np.linalg.norm(step_z @ aT.T, axis=1)) * _SMALL_NORM_SAFETY
        cn = float(np.linalg.norm(Ti.T @ C)) * _SMALL_NORM_SAFETY
        # D_{m+1} = (ell + eps) D_m + b_m, D_0: a first-order recursion of nonnegative numbers
        # (each step's relative rounding <= 2u; covered by the final factor)
        D = np.empty(n)
        D[0] = D0
        if n > 1:
            D[1:] = lfilter([1.0], [1.0, -(ell + eps)], b[:-1], zi=[(ell + eps) * D0])[0]
        V = (first + float(np.sum(cn * D + out_rnd))) * (1.0 + 8.0 * (n + 3) * _U)
        best = min(best, V)
    return c_hat, best


def _centre_bounds(
    c_hat: np.ndarray, delta: int, a: float | None, settings: IlcAnalysisSettings, seed: int
) -> tuple[float, _Lifted]:
    """Lanczos value of the computed operator at a grid point (attained: a lower bound)."""
    op = _Lifted(c_hat, delta, a)
    lower, _, _ = _lanczos_norm(op, seed=seed, tol=settings.lanczos_tol,
                                max_steps=settings.lanczos_max_steps)
    return lower, op


def lifted_norm_at(
    rho: float,
    *,
    Kp: float,
    Kd: float,
    observer_gain: float | None,
    kp: float,
    kd: float,
    sample_time_s: float,
    delta: int,
    n_samples: int,
    q_filter_cutoff_hz: float | None = None,
    settings: IlcAnalysisSettings | None = None,
) -> float:
    """``||Q (I - S_Delta H_rho)||_2`` on ``n_samples`` samples at one rho, by Lanczos.

    The Ritz value of the same computed operator as a grid point of
    :func:`lifted_plant_bound` (attained: a lower bound of the norm, and of its supremum over
    any rho range containing ``rho``). It refuses a range at the cost of one Lanczos run,
    where it reaches ``1 - margin``.

    Examples
    --------
    >>> v = lifted_norm_at(0.95, Kp=100, Kd=20, observer_gain=40, kp=100, kd=20,
    ...                    sample_time_s=1e-3, delta=1, n_samples=300, q_filter_cutoff_hz=20.0)
    >>> bool(0.8 < v < 0.9)
    True
    """
    cfg = settings or IlcAnalysisSettings()
    n = int(check_scalar("n_samples", n_samples, integer=True, positive=True))
    d = int(check_scalar("delta", delta, integer=True, nonnegative=True))
    if d >= n:
        raise InputError(f"delta = {d} is not below n_samples = {n}.")
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    loop = mode_loop(check_scalar("rho", rho, positive=True), Kp=Kp, Kd=Kd,
                     observer_gain=observer_gain, kp=kp, kd=kd, sample_time_s=h)
    y = _markov_states(loop.Phi, loop.Gamma, n)
    a = None if q_filter_cutoff_hz is None else q_filter_pole(q_filter_cutoff_hz, h)
    return _centre_bounds(kp * y[:, 0] + kd * y[:, 1], d, a, cfg, seed=1)[0]


def lifted_plant_bound(
    *,
    Kp: float,
    Kd: float,
    observer_gain: float | None,
    kp: float,
    kd: float,
    sample_time_s: float,
    delta: int,
    n_samples: int,
    rho_min: float,
    rho_max: float,
    q_filter_cutoff_hz: float | None = None,
    decide_at: float,
    min_half_width: float = 1e-7,
    max_cells: int = 200,
    accuracy: float | None = None,
    settings: IlcAnalysisSettings | None = None,
) -> LiftedPlantBound:
    r"""Prove ``sup_{rho in [rho_min, rho_max]} ||Q (I - S_Delta H_rho)||_2 < decide_at``.

    The finite-horizon operator of the RK4 mode loop on ``n_samples`` samples (module
    docstring): grid-point bounds by the nominal banded Cholesky construction, between them the
    proven variation of :func:`markov_variation_bound`, the grid refined where it does not
    decide.

    Parameters
    ----------
    Kp, Kd, observer_gain, kp, kd, sample_time_s
        As :func:`rcopt.plant_ilc.mode_loop`.
    delta : int
        The learning law's shift, samples (>= 0, < n_samples).
    n_samples : int
        Horizon N (the trial's samples).
    rho_min, rho_max : float
        The range of rho, 0 < rho_min <= rho_max.
    q_filter_cutoff_hz : float or None
        The Q-filter (None: none).
    decide_at : float
        ``1 - margin``: the search stops as soon as every cell is proven below it, or a Lanczos
        value reaches it.
    min_half_width : float
        Narrowest cell (half-width in rho) before the search gives up.
    max_cells : int
        Most cells examined before the search gives up.
    accuracy : float or None
        None: refine only until decided (the bound is then loose by up to the room below
        ``decide_at``). A number: also refine until each cell's variation is below half of it
        and each grid point's tail budget below a quarter of it, so that ``upper - lower`` is
        about ``accuracy`` (for comparisons; it costs more cells and lags).
    settings : IlcAnalysisSettings or None
        Lanczos and banded-Cholesky budgets (the nominal analysis' defaults).

    Returns
    -------
    LiftedPlantBound
        ``decided`` True iff ``upper < decide_at`` was proven.

    Examples
    --------
    >>> b = lifted_plant_bound(Kp=100, Kd=20, observer_gain=40, kp=100, kd=20,
    ...                        sample_time_s=1e-3, delta=2, n_samples=300, rho_min=0.98,
    ...                        rho_max=1.0, q_filter_cutoff_hz=20.0, decide_at=0.999)
    >>> b.decided, bool(b.lower <= b.upper < 0.999)
    (True, True)
    """
    t0 = time.perf_counter()
    cfg = settings or IlcAnalysisSettings()
    n = int(check_scalar("n_samples", n_samples, integer=True, positive=True))
    d = int(check_scalar("delta", delta, integer=True, nonnegative=True))
    if d >= n:
        raise InputError(f"delta = {d} is not below n_samples = {n}.")
    lo0 = check_scalar("rho_min", rho_min, positive=True)
    hi0 = check_scalar("rho_max", rho_max, positive=True)
    if hi0 < lo0:
        raise InputError(f"rho_max = {hi0!r} is below rho_min = {lo0!r}.")
    thr = check_scalar("decide_at", decide_at, positive=True)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    a = None if q_filter_cutoff_hz is None else q_filter_pole(q_filter_cutoff_hz, h)
    qnorm = 1.0 if a is None else _kk_band(a, n, 2)[2]
    factor = qnorm * math.sqrt(max(d, 1))  # ||Q||_2 ||S_Delta||_2
    gains = {"Kp": Kp, "Kd": Kd, "observer_gain": observer_gain, "kp": kp, "kd": kd,
             "sample_time_s": h, "n_samples": n}
    method = (
        "finite-horizon lifted operator of the RK4 mode loop: at each grid point the banded "
        "Cholesky bound of docs/stability.md §2 (Markov tail cut with the exact l1 tail, "
        "a posteriori rounding bound), between grid points ||Q|| ||S|| times a proven bound of "
        "sum_m |c_m(rho) - c_m(rho_c)| (weighted-norm recursion on the exact degree-4 "
        "polynomials Phi(rho), Gamma(rho)); adaptive rho grid"
    )
    # each cell carries an estimate of its centre's norm (its parent's Lanczos value; None for
    # the whole range): a cell whose variation is far above the room that estimate leaves is
    # halved at once, without its own Lanczos run (the variation is cheap, Lanczos is not)
    stack: list[tuple[float, float, float | None]] = [(lo0, hi0, None)]
    done: list[LiftedCell] = []
    best_lower, best_rho = -math.inf, lo0
    examined = 0
    reason = ""
    while stack:
        lo, hi, est = stack.pop()
        examined += 1
        rc = 0.5 * (lo + hi)
        r = max(hi - rc, rc - lo)
        c_hat, V = markov_variation_bound(rc, r, **gains)
        var = factor * V
        if (est is not None and est < thr and var > 0.75 * (thr - est)
                and r > min_half_width and examined < max_cells):
            stack.extend([(rc, hi, est), (lo, rc, est)])
            continue
        lower, _ = _centre_bounds(c_hat, d, a, cfg, seed=examined)
        if lower > best_lower:
            best_lower, best_rho = lower, rc
        cell = LiftedCell(rho_lo=float(lo), rho_hi=float(hi), rho_c=float(rc), lower=lower,
                          upper_at_centre=None, variation=var)
        if lower >= thr:
            reason = (f"||X_rho||_2 >= {lower:.6f} (Lanczos, attained) at rho = {rc:.6f}, not "
                      f"below {thr:g}")
            done.append(cell)
            break
        # Room below the threshold: at most half for the variation (else split the cell; the
        # variation is cheap, a grid point's Cholesky is not), the rest for the grid point's
        # gap (its sigma is tried first at lower + 1.05 tail budget, so the gap is about 2.05
        # budgets; a larger budget keeps fewer lags: the Cholesky costs O(N L^2)).
        room = thr - lower
        want = 0.75 * room if accuracy is None else min(0.75 * room, 0.5 * accuracy)
        if var > want and r > min_half_width and examined < max_cells:
            # halve (the variation grows faster than the width: a split into var / want
            # pieces would make them far narrower than needed); the halves are screened above
            k = 2
            edges = np.linspace(lo, hi, k + 1)
            stack.extend((x, y, lower) for x, y in zip(edges[:-1], edges[1:], strict=True))
            continue
        budget = min(0.45 * (room - var) / 2.05, 0.25 * (1.0 - lower), 0.05)
        if accuracy is not None:
            budget = min(budget, 0.25 * accuracy)
        budget = max(budget, cfg.bound_min_tail)
        cell_cfg = dataclasses.replace(
            cfg, bound_max_tail=budget, bound_min_tail=min(cfg.bound_min_tail, budget),
            bound_first_step=max(cfg.bound_first_step, 1.05 * budget / lower),
        )
        upper_c, _ = _lifted_upper_bound(c_hat, d, a, lower, cell_cfg)
        cell = dataclasses.replace(cell, upper_at_centre=upper_c)
        if upper_c + var < thr:
            done.append(cell)
        elif upper_c < thr and r > min_half_width and examined < max_cells:
            k = min(64, max(2, math.ceil(2.0 * var / (thr - upper_c))))
            edges = np.linspace(lo, hi, k + 1)
            stack.extend((x, y, lower) for x, y in zip(edges[:-1], edges[1:], strict=True))
        else:
            done.append(cell)
            reason = (
                f"at rho = {rc:.6f} (cell [{lo:.6f}, {hi:.6f}]) the proven bound "
                f"{upper_c:.6f} + variation {var:.2e} is not below {thr:g}"
                + ("" if upper_c < thr else " at the grid point itself")
            )
            break
        if examined >= max_cells and stack:
            reason = f"not decided within {max_cells} cells"
            break
    decided = not reason
    upper = max(cell.upper_at_centre + cell.variation for cell in done) if decided else math.inf
    done.sort(key=lambda c: c.rho_lo)
    return LiftedPlantBound(
        upper=upper, lower=best_lower, rho=best_rho, rho_min=lo0, rho_max=hi0, n_samples=n,
        delta=d, q_filter_cutoff_hz=q_filter_cutoff_hz, decided=decided, decide_at=thr,
        reason=reason, cells=tuple(done), accuracy=upper - best_lower, method=method,
        elapsed_s=time.perf_counter() - t0,
    )


def with_lifted_bound(
    spec: ProblemSpec, analysis: PlantIlcAnalysis, *, duration_s: float | None = None,
    settings: IlcAnalysisSettings | None = None,
) -> PlantIlcAnalysis:
    """The plant analysis with the finite-horizon bound where the symbol bound does not cover
    the horizon's end rows (a Q-filter or delta >= 2).

    Computed only where it decides something: the RK4 analysis found the symbol below
    ``1 - margin`` and stable ("monotone (long-horizon symbol only)"). Then the verdict becomes
    "monotone" when :func:`lifted_plant_bound` proves ``sup_rho ||Q (I - S_Delta H_rho)||_2 <
    1 - margin`` over the analysis' rho range on the trial's N samples, and stays "not
    certified" otherwise; ``lifted`` records the proof either way. Every other analysis is
    returned unchanged.

    Parameters
    ----------
    spec : ProblemSpec
        The problem the analysis is for.
    analysis : PlantIlcAnalysis
        :func:`rcopt.plant_ilc.plant_ilc_analysis` of it.
    duration_s : float or None
        The trial's duration, s (default ``spec.duration_s``).
    settings : IlcAnalysisSettings or None
        Lanczos and banded-Cholesky budgets.

    Returns
    -------
    PlantIlcAnalysis
    """
    if (not analysis.analysed or analysis.discretisation != "rk4" or analysis.bound is None
            or not analysis.verdict.startswith("monotone (long-horizon")):
        return analysis
    from rcopt.plant_ilc import _loop_gains

    t0 = time.perf_counter()
    gains, why = _loop_gains(spec)
    if gains is None:  # an analysed loop has covered gains; a mismatched spec does not
        raise InputError(f"{spec.source}: the lifted bound is not computed: {why}.")
    h = analysis.sample_time_s
    T = spec.duration_s if duration_s is None else duration_s
    n = int(round(T / h))
    rr = analysis.rho_range
    thr = 1.0 - analysis.margin
    lb = lifted_plant_bound(
        **gains, sample_time_s=h, delta=analysis.delta, n_samples=n, rho_min=rr.rho_min,
        rho_max=rr.rho_max, q_filter_cutoff_hz=analysis.q_filter_cutoff_hz, decide_at=thr,
        settings=settings,
    )
    what = ("a Q-filter" if analysis.q_filter_cutoff_hz is not None
            else f"delta = {analysis.delta}")
    if lb.decided:
        verdict, certified = "monotone", True
        reason = (
            f"sup_rho ||Q(I - S_Delta H_rho)||_2 <= {lb.upper:.6f} on the trial's {n} samples "
            f"(proven finite-horizon bound over rho in [{rr.rho_min:.4f}, {rr.rho_max:.4f}], "
            f"{len(lb.cells)} grid cell{'s' if len(lb.cells) > 1 else ''}; attained "
            f"{lb.lower:.6f} at rho = {lb.rho:.4f}) < "
            f"1 - margin = {thr:g}; with {what} the symbol bound alone covers the bi-infinite "
            f"operator only; symbol: {analysis.reason}"
        )
    else:
        verdict, certified = "not certified", False
        reason = (
            f"with {what} the finite-horizon lifted bound does not prove monotone learning: "
            f"{lb.reason}; symbol: {analysis.reason}"
        )
    return dataclasses.replace(
        analysis, lifted=lb, certified=certified, verdict=verdict, reason=reason,
        elapsed_s=analysis.elapsed_s + time.perf_counter() - t0,
    )
