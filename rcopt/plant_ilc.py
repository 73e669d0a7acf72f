r"""Learning convergence for the plant, not only for the model: the mismatched sampled-data loop.

The lifted ILC analysis of the nominal model (formulation.md §3) assumes that the learning input
reaches the error through :math:`\ddot e + K_d\dot e + K_p e = w`. With a plant whose inertia
differs from the controller's model the disturbance observer enters that path.
Per mode of the frozen configuration, with :math:`\rho` an eigenvalue of :math:`M_p(q)^{-1} M_n(q)`
(plant against model), the loop of :mod:`rcopt.simulation` (computed torque on the model, observer
A on the model, the plant, ``u_l = M_n(q_r) w``) is, in formulation.md's sign (:math:`e = q - q_r`),

.. math::

    \ddot e = -\rho K_p e - \rho K_d \dot e + \rho s + \rho w, \qquad
    \dot s = -k(1-\rho)(K_p e + K_d\dot e) - k\rho\, s + k(1-\rho)\, w,

with :math:`s = -M_n^{-1}\hat\tau_d` (the variation of the scaled estimate). Eliminating s gives
the audit's continuous symbol: :math:`e = G(s_L)/(s_L^2 + G (K_d s_L + K_p))\, w` with
:math:`G = \rho (s_L + k)/(s_L + k\rho)`. Without the observer :math:`G = \rho`.

The simulator integrates this loop with classical RK4 at step h, the learning input held over the
step, so the sampled loop is exactly :math:`x_{k+1} = \Phi x_k + \Gamma w_k` with

.. math::

    \Phi = \sum_{j=0}^{4} \frac{(hA)^j}{j!}, \qquad
    \Gamma = h \sum_{j=0}^{3} \frac{(hA)^j}{(j+1)!} B

(:func:`rk4_discretise`), and the learning operator of one mode is the lifted
:math:`X_\rho = Q(I - S_\Delta H_\rho)` with the Markov parameters :math:`C\Phi^m\Gamma`,
:math:`C = [k_p, k_d, 0]`, whose symbol is

.. math::

    g_\rho(z) = Q(z)\,\big(1 - z^\delta H_\rho(z)\big), \qquad
    H_\rho(z) = C (zI - \Phi_\rho)^{-1}\Gamma_\rho .

:func:`symbol_bound` proves an upper bound of
:math:`\sup_{|z|=1,\ \rho\in[\rho_-,\rho_+]}|g_\rho(z)|` by branch and bound over cells
of (frequency, rho) with a proven bound of the variation inside a cell;
:func:`inertia_ratio_range` proves the range of rho over the configurations and over the
vertices of ``[uncertainty]``; :func:`plant_ilc_analysis` puts them together for a problem file
with a margin; :func:`rcopt.plant_margins.robustness_margins` finds by bisection the largest
uniform mass error and payload for which the bound still certifies monotone learning.

Scope (what this proves): the loop linearised about the trial and frozen at each
configuration of the cover (M_n, M_p held), for every configuration and every member of the set.
It neglects the variation of M, C and g along the trajectory (terms of order of the reference's
rates against K_p and K_d), exactly as the nominal lifted model does; saturation, friction and the
plant's disturbance are exogenous (they repeat from trial to trial and drop out of the iteration).
Observer B (whose gain :math:`Y M_n^{-1}` does not commute with :math:`M_p^{-1}M_n`), joints with
different gains (which do not decouple into modes) and the torque-form law are not analysed.

[1] Wang et al. (2021); the corrected equations are in docs/formulation.md §2 (observer, feedback)
and §3 (learning law, lifted model).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import eigh, matrix_balance, toeplitz

from rcopt._validation import check_choice, check_scalar
from rcopt.errors import InputError
from rcopt.ilc import q_filter_matrix, q_filter_pole

if TYPE_CHECKING:  # pragma: no cover
    import control

    from rcopt.problem import ProblemSpec

__all__ = [
    "SCOPES",
    "DISCRETISATIONS",
    "ModeLoop",
    "InertiaRatioRange",
    "SymbolBound",
    "PlantIlcAnalysis",
    "mode_loop",
    "rk4_discretise",
    "mode_markov_parameters",
    "mode_symbol",
    "lifted_mode_matrix",
    "lifted_power_bounds",
    "inertia_matrices",
    "inertia_ratio_range",
    "uncertainty_vertices",
    "symbol_bound",
    "plant_ilc_analysis",
]

#: Scopes of the analysis: the nominal model (rho = 1), the plant of the file, the set of
#: ``[uncertainty]``.
SCOPES = ("nominal model", "plant of the file", "uncertainty set")

#: How the per-mode loop is sampled: ``"rk4"`` as the simulator integrates it, ``"zoh"`` the exact
#: zero-order-hold discretisation (``control.c2d``), for comparison.
DISCRETISATIONS = ("rk4", "zoh")


# ============================================================================================
# One mode of the mismatched closed loop
# ============================================================================================


def _mode_matrices(
    Kp: float, Kd: float, k: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A(rho) = A0 + rho A1`` and ``B(rho) = B0 + rho B1`` of one mode (state [e, de, s])."""
    if k is None:  # no observer: e'' = rho (-Kp e - Kd de + w)
        A0 = np.array([[0.0, 1.0], [0.0, 0.0]])
        A1 = np.array([[0.0, 0.0], [-Kp, -Kd]])
        return A0, A1, np.zeros(2), np.array([0.0, 1.0])
    A0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [-k * Kp, -k * Kd, 0.0]])
    A1 = np.array([[0.0, 0.0, 0.0], [-Kp, -Kd, 1.0], [k * Kp, k * Kd, -k]])
    return A0, A1, np.array([0.0, 0.0, k]), np.array([0.0, 1.0, -k])


def rk4_discretise(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    r"""One classical RK4 step of :math:`\dot x = A x + B w` with w held: ``(Phi, Gamma)``.

    .. math::

        x_{k+1} = \Big(\sum_{j=0}^{4}\tfrac{(hA)^j}{j!}\Big) x_k
                  + h\Big(\sum_{j=0}^{3}\tfrac{(hA)^j}{(j+1)!}\Big) B\, w_k,

    which is what :class:`rcopt.simulation.ClosedLoopRollout` computes for a linear right-hand
    side (stages at t, t + h/2, t + h; the learning input held over the step).

    Examples
    --------
    >>> import numpy as np
    >>> Phi, Gam = rk4_discretise(np.array([[-1.0]]), np.array([1.0]), 0.1)
    >>> round(float(Phi[0, 0]), 8), round(float(Gam[0]), 8)
    (0.9048375, 0.0951625)
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    P = h * A
    Phi = np.eye(n)
    S = np.eye(n)
    term = np.eye(n)
    for j in range(1, 5):
        term = term @ P / j
        Phi = Phi + term
        if j <= 3:
            S = S + term / (j + 1)
    return Phi, h * S @ np.asarray(B, dtype=float)


@dataclass(frozen=True, kw_only=True)
class ModeLoop:
    """One mode of the mismatched sampled-data closed loop (see the module docstring).

    Attributes
    ----------
    rho : float
        Eigenvalue of ``M_p^-1 M_n`` (1: the nominal model).
    Kp, Kd : float
        Feedback gains, 1/s^2 and 1/s.
    observer_gain : float or None
        k of observer A, 1/s; None without an observer.
    kp, kd : float
        Learning gains of the scaled law, 1/s^2 and 1/s.
    sample_time_s : float
        h, s.
    discretisation : str
        ``"rk4"`` or ``"zoh"``.
    A, B : numpy.ndarray
        Continuous loop, state [e, de, s] (or [e, de] without observer), input w.
    Phi, Gamma : numpy.ndarray
        The sampled loop.
    C : numpy.ndarray
        Learning output ``kp e + kd de``.
    """

    rho: float
    Kp: float
    Kd: float
    observer_gain: float | None
    kp: float
    kd: float
    sample_time_s: float
    discretisation: str
    A: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)
    Phi: np.ndarray = field(repr=False)
    Gamma: np.ndarray = field(repr=False)
    C: np.ndarray = field(repr=False)

    def continuous(self) -> control.StateSpace:
        """The continuous loop as a ``control.StateSpace``, outputs e, de and ``kp e + kd de``."""
        import control

        n = self.A.shape[0]
        Cout = np.vstack([np.eye(n)[:2], self.C])
        return control.ss(self.A, self.B.reshape(-1, 1), Cout, np.zeros((3, 1)))

    def sampled(self) -> control.StateSpace:
        """The sampled loop as a discrete ``control.StateSpace`` (dt = h), same outputs."""
        import control

        n = self.A.shape[0]
        Cout = np.vstack([np.eye(n)[:2], self.C])
        return control.ss(
            self.Phi, self.Gamma.reshape(-1, 1), Cout, np.zeros((3, 1)), dt=self.sample_time_s
        )


def mode_loop(
    rho: float,
    *,
    Kp: float,
    Kd: float,
    observer_gain: float | None,
    kp: float,
    kd: float,
    sample_time_s: float,
    discretisation: str = "rk4",
) -> ModeLoop:
    """Build one mode of the mismatched loop (continuous and sampled).

    Parameters
    ----------
    rho : float
        Eigenvalue of ``M_p^-1 M_n`` at a configuration, > 0.
    Kp, Kd : float
        ``[controller]`` gains, 1/s^2 and 1/s.
    observer_gain : float or None
        k of observer A, 1/s (None: observer off).
    kp, kd : float
        ``[ilc]`` gains (scaled form), 1/s^2 and 1/s.
    sample_time_s : float
        h, s.
    discretisation : {"rk4", "zoh"}
        ``"rk4"`` as the simulator integrates it; ``"zoh"`` with ``control.c2d``.

    Returns
    -------
    ModeLoop

    Examples
    --------
    >>> m = mode_loop(1.0, Kp=100, Kd=20, observer_gain=40, kp=100, kd=20, sample_time_s=1e-3)
    >>> m.Phi.shape, bool(abs(m.C @ m.Gamma - 0.02) < 1e-3)
    ((3, 3), True)
    """
    r = check_scalar("rho", rho, positive=True)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    check_choice("discretisation", discretisation, DISCRETISATIONS)
    k = None if observer_gain is None else check_scalar("observer_gain", observer_gain)
    A0, A1, B0, B1 = _mode_matrices(float(Kp), float(Kd), k)
    A, B = A0 + r * A1, B0 + r * B1
    C = np.zeros(A.shape[0])
    C[:2] = [kp, kd]
    if discretisation == "rk4":
        Phi, Gam = rk4_discretise(A, B, h)
    else:
        import control

        d = control.c2d(control.ss(A, B.reshape(-1, 1), C.reshape(1, -1), 0.0), h, "zoh")
        Phi, Gam = np.asarray(d.A), np.asarray(d.B).ravel()
    return ModeLoop(
        rho=r, Kp=float(Kp), Kd=float(Kd), observer_gain=k, kp=float(kp), kd=float(kd),
        sample_time_s=h, discretisation=discretisation, A=A, B=B, Phi=Phi, Gamma=Gam, C=C,
    )


def mode_markov_parameters(loop: ModeLoop, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Markov parameters ``e`` and ``de`` of the sampled mode: ``E[m] = e((m+1) h)`` for a unit
    w held over the first step (formulation.md §3's ``g_e``, ``g_v`` for rho = 1), each shape
    (N,)."""
    n = int(check_scalar("n_samples", n_samples, integer=True, positive=True))
    out = np.empty((n, 2))
    x = loop.Gamma.copy()
    for m in range(n):
        out[m] = x[:2]
        x = loop.Phi @ x
    return out[:, 0].copy(), out[:, 1].copy()


def mode_symbol(
    loop: ModeLoop, omega_rad_s: Any, *, delta: int, q_filter_cutoff_hz: float | None = None
) -> np.ndarray:
    r"""The learning symbol :math:`Q(e^{j\omega h})(1 - e^{j\omega h\delta} H_\rho(e^{j\omega h}))`.

    Complex, shape (F,). Its modulus at rho = 1 with ``"zoh"`` is the nominal
    :func:`rcopt.ilc_convergence.ilc_frequency_condition`.
    """
    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    h = loop.sample_time_s
    z = np.exp(1j * w * h)
    n = loop.Phi.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - loop.Phi[None]
    x = np.linalg.solve(M, np.broadcast_to(loop.Gamma.astype(complex), (w.size, n))[..., None])
    H = (x[..., 0] @ loop.C).ravel()
    g = 1.0 - z**delta * H
    if q_filter_cutoff_hz is not None:
        a = q_filter_pole(q_filter_cutoff_hz, h)
        g = g * (1.0 - a) ** 2 / (1.0 - 2.0 * a * np.cos(w * h) + a * a)
    return g


def lifted_mode_matrix(
    loop: ModeLoop, n_samples: int, *, delta: int, q_filter_cutoff_hz: float | None = None
) -> np.ndarray:
    """Dense lifted ``Q (I - S_Delta H_rho)`` of one mode, shape (N, N), for small N.

    The indexing is the simulator's (formulation.md §3): ``W = [w(0) .. w((N-1)h)]``,
    ``E = [e(h) .. e(Nh)]``, row t of ``S_Delta`` picks ``E[min(t + delta - 1, N - 1)]``.
    """
    n = int(check_scalar("n_samples", n_samples, integer=True, positive=True))
    ge, gv = mode_markov_parameters(loop, n)
    H = np.tril(toeplitz(loop.kp * ge + loop.kd * gv))
    idx = np.minimum(np.arange(n) + delta - 1, n - 1)  # row t of S_Delta H is row idx[t] of H
    SH = np.where((idx >= 0)[:, None], H[np.maximum(idx, 0)], 0.0)
    X = np.eye(n) - SH
    if q_filter_cutoff_hz is not None:
        X = q_filter_matrix(n, q_filter_cutoff_hz, loop.sample_time_s) @ X
    return X


def lifted_power_bounds(loop: ModeLoop, n_samples: int, trials: int, *, delta: int) -> np.ndarray:
    r"""Bounds of ``||X^k||_2`` for k = 1..trials, X the lifted learning operator of one mode.

    For ``delta`` in {0, 1} without Q-filter, ``X = I - S_Delta H_rho`` on N samples is lower
    triangular Toeplitz with first column x. Such matrices multiply as polynomials modulo
    ``z^N``, so ``X^k`` is lower triangular Toeplitz with first column ``x^{*k}`` truncated to
    N entries, and ``||X^k||_2 <= sqrt(||X^k||_1 ||X^k||_inf) = sum_i |(x^{*k})_i|`` (the l1
    norm of its Markov parameters). The learning state obeys ``W_k - W* = X^k (W_0 - W*)``, so
    these numbers bound the transient of a law that is not monotone. The bound holds to
    floating-point rounding (FFT convolutions). It is for one mode at one rho, not a supremum
    over a rho range.

    Returns
    -------
    numpy.ndarray, shape (trials,)
        ``l1(x^{*k})`` for k = 1..trials.

    Raises
    ------
    InputError
        For ``delta`` not in {0, 1} (X is then not lower triangular).

    Examples
    --------
    >>> m = mode_loop(1.0, Kp=100, Kd=20, observer_gain=40, kp=100, kd=20, sample_time_s=1e-3)
    >>> b = lifted_power_bounds(m, 1000, 300, delta=1)
    >>> bool(b[0] > 1.0 and b[-1] < 1.0)  # l1 is above the 2-norm 0.99; the powers decay
    True
    """
    n = int(check_scalar("n_samples", n_samples, integer=True, positive=True))
    k_max = int(check_scalar("trials", trials, integer=True, positive=True))
    if delta not in (0, 1):
        raise InputError(f"delta = {delta!r}: lifted_power_bounds needs delta in {{0, 1}}.")
    ge, gv = mode_markov_parameters(loop, n)
    c = loop.kp * ge + loop.kd * gv
    x = np.zeros(n)
    x[0] = 1.0
    if delta == 1:
        x -= c
    else:
        x[1:] -= c[: n - 1]
    L = 1 << int(math.ceil(math.log2(2 * n)))
    X = np.fft.rfft(x, L)
    p = x.copy()
    out = np.empty(k_max)
    out[0] = np.abs(p).sum()
    for k in range(1, k_max):
        p = np.fft.irfft(np.fft.rfft(p, L) * X, L)[:n]
        out[k] = np.abs(p).sum()
    return out


# ============================================================================================
# The range of rho over configurations and over the uncertainty set
# ============================================================================================


def inertia_matrices(
    masses: Any, lengths: Any, com: Any, inertias: Any, payload_kg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """``M(theta2) = M0 + M1 cos(theta2)`` of a planar two-link arm with a tip payload
    (formulation.md §1b (case b′)).

    ``M11 = I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 c2)``,
    ``M12 = I2 + m2 (lc2^2 + l1 lc2 c2)``, ``M22 = I2 + m2 lc2^2``; a payload m_L at the tip of link
    2 adds ``m_L (l1^2 + l2^2 + 2 l1 l2 c2)``, ``m_L (l2^2 + l1 l2 c2)`` and ``m_L l2^2``.
    """
    m1, m2 = (float(v) for v in masses)
    l1, l2 = (float(v) for v in lengths)
    c1, c2 = (float(v) for v in com)
    i1, i2 = (float(v) for v in inertias)
    mL = float(payload_kg)
    a22 = i2 + m2 * c2**2 + mL * l2**2
    M0 = np.array([
        [i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2) + mL * (l1**2 + l2**2), a22],
        [a22, a22],
    ])
    b = m2 * l1 * c2 + mL * l1 * l2
    M1 = np.array([[2.0 * b, b], [b, 0.0]])
    return M0, M1


@dataclass(frozen=True, kw_only=True)
class InertiaRatioRange:
    """Proven range of the eigenvalues rho of ``M_p(q)^-1 M_n(q)`` over configurations and plants.

    Attributes
    ----------
    rho_min, rho_max : float
        Smallest and largest eigenvalue over every configuration and every plant of the set.
    cos_range : (float, float)
        Range of cos(theta2) covered.
    n_plants : int
        Plants examined: 1 for the plant of the file, the vertices of the set otherwise.
    argmin, argmax : str
        Where the extremes are attained (plant vertex and cos theta2).
    proof : str
        The argument, in words.
    """

    rho_min: float
    rho_max: float
    cos_range: tuple[float, float]
    n_plants: int
    argmin: str
    argmax: str
    proof: str


_RHO_PROOF = (
    "rho_max(c, p) <= r iff M_n(c) - r M_p(c, p) <= 0 (M_p > 0); M_n is affine in c = cos theta2 "
    "and M_p is affine in c for fixed plant parameters p and affine in p for fixed c (masses, "
    "inertias and the payload enter M linearly), so the set of (c, p) where the inequality holds "
    "is convex in each variable and the worst case sits at an end of the range of c and at a "
    "vertex of the parameter box; the same holds for rho_min with >= 0. The extremes over the "
    "vertices and both ends of c are therefore the extremes over the whole set and every "
    "configuration (no grid)."
)


def inertia_ratio_range(
    model: tuple[np.ndarray, np.ndarray],
    plants: list[tuple[np.ndarray, np.ndarray]],
    *,
    cos_range: tuple[float, float] = (-1.0, 1.0),
) -> InertiaRatioRange:
    """Range of the eigenvalues of ``M_p^-1 M_n`` over cos(theta2) and a list of plants.

    Parameters
    ----------
    model : (M0, M1)
        The controller's model (:func:`inertia_matrices`).
    plants : list of (M0, M1)
        The plant of the file, or the vertices of the set (:func:`uncertainty_vertices`).
    cos_range : (float, float)
        Range of cos(theta2); default every configuration.

    Returns
    -------
    InertiaRatioRange
        Exact extremes (see :attr:`InertiaRatioRange.proof`).

    Examples
    --------
    >>> Mn = inertia_matrices([5, 3], [1, 1], [1, 1], [2, 5])
    >>> Mp = inertia_matrices([6.5, 3.9], [1, 1], [1, 1], [2.6, 6.5])
    >>> r = inertia_ratio_range(Mn, [Mp])
    >>> round(r.rho_min, 12), round(r.rho_max, 12)
    (0.769230769231, 0.769230769231)
    """
    if not plants:
        raise InputError("plants is empty; expected at least one (M0, M1) pair.")
    lo_c, hi_c = (float(c) for c in cos_range)
    if not -1.0 <= lo_c <= hi_c <= 1.0:
        raise InputError(f"cos_range = {cos_range!r}; expected -1 <= min <= max <= 1.")
    best_lo, best_hi = (math.inf, ""), (-math.inf, "")
    for i, (P0, P1) in enumerate(plants):
        for c in sorted({lo_c, hi_c}):
            Mn = model[0] + c * model[1]
            Mp = P0 + c * P1
            ev = eigh(Mn, Mp, eigvals_only=True)  # M_n v = rho M_p v
            where = f"plant {i + 1} of {len(plants)}, cos(theta2) = {c:g}"
            if ev[0] < best_lo[0]:
                best_lo = (float(ev[0]), where)
            if ev[-1] > best_hi[0]:
                best_hi = (float(ev[-1]), where)
    if not best_lo[0] > 0:
        raise InputError(f"an inertia matrix is not positive definite ({best_lo[1]}).")
    return InertiaRatioRange(
        rho_min=best_lo[0], rho_max=best_hi[0], cos_range=(lo_c, hi_c), n_plants=len(plants),
        argmin=best_lo[1], argmax=best_hi[1], proof=_RHO_PROOF,
    )


def uncertainty_vertices(spec: ProblemSpec) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(M0, M1)`` at every vertex of ``[uncertainty]`` (duplicates removed).

    A member has the ``[plant]`` geometry, masses ``s_i [robot].masses_i``, inertias
    ``t_i [robot].inertias_i`` and the payload at the tip of link 2 (docs/problem-format.md).
    """
    u = spec.uncertainty
    if u is None:
        raise InputError(
            f"{spec.source}: no [uncertainty] section; expected one for the scope "
            "'uncertainty set' (docs/problem-format.md)."
        )
    true = spec.plant.resolved(spec.robot)
    rm, ri = spec.robot.masses, spec.robot.inertias
    axes = [
        sorted({u.mass_scale_min[0] * rm[0], u.mass_scale_max[0] * rm[0]}),
        sorted({u.mass_scale_min[1] * rm[1], u.mass_scale_max[1] * rm[1]}),
        sorted({u.inertia_scale_min[0] * ri[0], u.inertia_scale_max[0] * ri[0]}),
        sorted({u.inertia_scale_min[1] * ri[1], u.inertia_scale_max[1] * ri[1]}),
        sorted({u.payload_min_kg, u.payload_max_kg}),
    ]
    return [
        inertia_matrices((m1, m2), true["lengths"], true["com"], (i1, i2), pl)
        for m1, m2, i1, i2, pl in itertools.product(*axes)
    ]


# ============================================================================================
# A proven bound of the symbol over frequency and rho
# ============================================================================================


def _polymul(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Product of batched matrix polynomials in t: X (b, dx+1, n, m), Y (b, dy+1, m, p)."""
    dx, dy = X.shape[1] - 1, Y.shape[1] - 1
    out = np.zeros((X.shape[0], dx + dy + 1, X.shape[2], Y.shape[3]), dtype=X.dtype)
    prod = X[:, :, None] @ Y[:, None, :]  # (b, dx+1, dy+1, n, p): every product in one call
    for i in range(dx + 1):
        for j in range(dy + 1):
            out[:, i + j] += prod[:, i, j]
    return out


def _spectral_norm(X: np.ndarray) -> np.ndarray:
    """``||X||_2`` over the last two axes: ``sqrt(lambda_max(X^H X))`` (equal to the largest
    singular value to rounding, about 1e-15 relative, and faster than a batched SVD)."""
    G = np.swapaxes(X.conj(), -1, -2) @ X
    return np.sqrt(np.maximum(np.linalg.eigvalsh(G)[..., -1], 0.0))


def _rk4_polynomials(
    rho_c: np.ndarray, A0: np.ndarray, A1: np.ndarray, B0: np.ndarray, B1: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact coefficients in t = rho - rho_c of Phi(rho) (degree 4) and Gamma(rho) (degree 4)."""
    b = rho_c.size
    n = A0.shape[0]
    P = np.zeros((b, 2, n, n))
    P[:, 0] = h * (A0[None] + rho_c[:, None, None] * A1[None])
    P[:, 1] = h * A1[None]
    eye = np.zeros((b, 1, n, n))
    eye[:, 0] = np.eye(n)
    Phi = np.zeros((b, 5, n, n))
    S = np.zeros((b, 4, n, n))
    Phi[:, :1] += eye
    S[:, :1] += eye
    term = eye
    for j in range(1, 5):
        term = _polymul(term, P) / j
        Phi[:, : j + 1] += term
        if j <= 3:
            S[:, : j + 1] += term / (j + 1)
    Bp = np.zeros((b, 2, n, 1))
    Bp[:, 0, :, 0] = B0[None] + rho_c[:, None] * B1[None]
    Bp[:, 1, :, 0] = B1[None]
    Gam = h * _polymul(S, Bp)[..., 0]  # (b, 5, n)
    return Phi, Gam


@dataclass(frozen=True, kw_only=True)
class SymbolBound:
    """A proven upper bound of ``sup |Q (1 - z^delta H_rho)|`` over ``|z| = 1`` and a rho range.

    Attributes
    ----------
    upper : float
        The proven upper bound (up to floating-point rounding).
    lower : float
        The largest value attained at a cell centre: the supremum lies in [lower, upper].
    accuracy : float
        The requested ``upper - lower`` (reached: ``upper - lower <= accuracy``).
    omega_rad_s, rho : float
        Where ``lower`` is attained.
    rho_min, rho_max : float
        The rho range covered.
    stable : bool
        ``Phi(rho)`` is Schur stable for every rho of the range (proven: stable at rho_min and
        ``zI - Phi(rho)`` invertible on the whole unit circle for every rho, by the cells).
    refined : bool
        ``upper - lower <= accuracy`` was reached (False after an early stop at ``decide_at``).
    n_cells : int
        Cells evaluated in all.
    elapsed_s : float
        Wall time, s.
    """

    upper: float
    lower: float
    accuracy: float
    omega_rad_s: float
    rho: float
    rho_min: float
    rho_max: float
    stable: bool
    refined: bool
    n_cells: int
    elapsed_s: float


def symbol_bound(
    *,
    Kp: float,
    Kd: float,
    observer_gain: float | None,
    kp: float,
    kd: float,
    sample_time_s: float,
    delta: int,
    rho_min: float,
    rho_max: float,
    q_filter_cutoff_hz: float | None = None,
    accuracy: float = 1e-4,
    decide_at: float | None = None,
    max_cells: int = 4_000_000,
) -> SymbolBound:
    r"""Prove an upper bound of the learning symbol over frequency and a range of rho.

    The quantity bounded is
    :math:`\sup_{\omega\in[0,\pi/h],\,\rho\in[\rho_-,\rho_+]}|g_\rho(e^{j\omega h})|`.

    The (frequency, rho) rectangle is split into cells; on a cell with centre
    :math:`(\omega_c, \rho_c)` and half-widths :math:`(d_\omega, d_\rho)`:

    * :math:`\Phi(\rho) = \sum_j \Phi_j t^j` and :math:`\Gamma(\rho) = \sum_j \Gamma_j t^j`,
      :math:`t = \rho - \rho_c`, exactly (RK4 is a polynomial of degree 4 in :math:`hA`, and A, B
      are affine in rho), so :math:`\|\Phi - \Phi_c\| \le \epsilon_\Phi = \sum_{j\ge1}
      \|\Phi_j\| d_\rho^j` and likewise :math:`\epsilon_\Gamma`;
    * :math:`|z - z_c| \le 2\sin(d_\omega h/2)`, so :math:`zI - \Phi = M_c + E` with
      :math:`\|E\| \le \epsilon = 2\sin(d_\omega h/2) + \epsilon_\Phi`; with
      :math:`R_c = M_c^{-1}` and :math:`\epsilon\|R_c\| < 1`, :math:`zI - \Phi` is invertible and
      :math:`\|R\Gamma\| \le (\|R_c\Gamma_c\| + \|R_c\|\epsilon_\Gamma)/(1 - \epsilon\|R_c\|)`;
    * :math:`H - H_c = -C R_c E R \Gamma + C R_c(\Gamma - \Gamma_c)`, so
      :math:`|H - H_c| \le \|C R_c\|(\epsilon\|R\Gamma\| + \epsilon_\Gamma)`;
    * :math:`|z^\delta H - z_c^\delta H_c| \le \delta d_\omega h |H_c| + |H - H_c|`, and
      :math:`|Q|` is decreasing in :math:`\omega` on :math:`[0, \pi/h]`, so it is at most its
      value at the cell's left edge.

    Cells whose bound exceeds the best attained value by more than ``accuracy`` are split (in
    frequency or in rho, whichever term dominates) until none does. Frequencies in
    :math:`[-\pi/h, 0]` give the conjugate values (real system), so the unit circle is covered.

    Why it bounds the lifted operator: for delta in {0, 1} and no Q-filter the lifted
    :math:`I - S_\Delta H_\rho` on any horizon is a finite section (a compression) of the
    bi-infinite Toeplitz operator with symbol :math:`1 - z^\delta H_\rho(z)`, whose 2-norm is the
    supremum of the symbol's modulus (Phi stable); a compression has at most the norm of the
    operator. With a Q-filter or delta >= 2 the bound holds for the bi-infinite operator; the
    horizon's end rows (the held e(T) rows and the Q-filter's row normalisation) are not covered
    (:attr:`PlantIlcAnalysis.finite_horizon`).

    Parameters
    ----------
    Kp, Kd, observer_gain, kp, kd, sample_time_s
        As :func:`mode_loop`.
    delta : int
        Time shift in samples.
    rho_min, rho_max : float
        Range of rho (:func:`inertia_ratio_range`).
    q_filter_cutoff_hz : float, optional
        Q-filter cutoff, Hz.
    accuracy : float
        Requested gap between the proven bound and the attained value.
    decide_at : float, optional
        Stop refining as soon as a value >= ``decide_at`` is attained (the verdict "not below
        decide_at" is then settled); ``upper`` is still a proven bound, but may be loose
        (``refined`` is False).
    max_cells : int
        Budget; an InputError says so when the accuracy cannot be reached within it.

    Returns
    -------
    SymbolBound

    Examples
    --------
    >>> b = symbol_bound(Kp=100, Kd=20, observer_gain=40, kp=100, kd=20, sample_time_s=1e-3,
    ...                  delta=1, rho_min=1.0, rho_max=1.0)
    >>> bool(b.lower <= b.upper <= b.lower + 1e-4), round(b.lower, 4)
    (True, 0.99)
    """
    t0 = time.perf_counter()
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    tol = check_scalar("accuracy", accuracy, positive=True)
    r_lo = check_scalar("rho_min", rho_min, positive=True)
    r_hi = check_scalar("rho_max", rho_max, positive=True)
    if r_hi < r_lo:
        raise InputError(f"rho_max = {r_hi!r} < rho_min = {r_lo!r}; expected a range.")
    d = int(check_scalar("delta", delta, integer=True, nonnegative=True))
    a = None if q_filter_cutoff_hz is None else q_filter_pole(q_filter_cutoff_hz, h)
    k = None if observer_gain is None else float(observer_gain)
    A0, A1, B0, B1 = _mode_matrices(float(Kp), float(Kd), k)
    n = A0.shape[0]
    C = np.zeros(n)
    C[:2] = [kp, kd]
    nyq = math.pi / h
    # A diagonal change of state coordinates x = T x' leaves H(z) unchanged and makes the norm
    # bounds below much tighter (e, de and s have very different scales): balance |A0| + |A1|.
    _, (scale, _) = matrix_balance(np.abs(A0) + np.abs(A1), permute=False, separate=True)
    A0, A1 = (A0 * scale[None, :]) / scale[:, None], (A1 * scale[None, :]) / scale[:, None]
    B0, B1, C = B0 / scale, B1 / scale, C * scale

    # stability at one rho: the cells then prove it for all (no eigenvalue crosses |z| = 1)
    Phi_lo, _ = rk4_discretise(A0 + r_lo * A1, B0 + r_lo * B1, h)
    stable_lo = bool(np.max(np.abs(np.linalg.eigvals(Phi_lo))) < 1.0 - 1e-12)

    def q_mod(w: np.ndarray) -> np.ndarray:
        if a is None:
            return np.ones_like(w)
        return (1.0 - a) ** 2 / (1.0 - 2.0 * a * np.cos(w * h) + a * a)

    edges_w = np.unique(np.concatenate([
        [0.0], np.geomspace(0.05, nyq, 400), np.linspace(0.0, nyq, 401)
    ]))
    n_rho = 1 if r_hi == r_lo else 8
    edges_r = np.linspace(r_lo, r_hi, n_rho + 1)
    wc = 0.5 * (edges_w[1:] + edges_w[:-1])
    dw = 0.5 * (edges_w[1:] - edges_w[:-1])
    rc = 0.5 * (edges_r[1:] + edges_r[:-1])
    dr = 0.5 * (edges_r[1:] - edges_r[:-1])
    W, Rr = np.meshgrid(np.arange(wc.size), np.arange(rc.size), indexing="ij")
    cells_w, cells_dw = wc[W.ravel()], dw[W.ravel()]
    cells_r, cells_dr = rc[Rr.ravel()], dr[Rr.ravel()]

    best = (-math.inf, 0.0, r_lo)
    settled = -math.inf
    refined = True
    total = 0
    eye = np.eye(n)
    while cells_w.size:
        total += cells_w.size
        if total > max_cells:
            raise InputError(
                f"symbol_bound: accuracy = {tol:g} not reached within max_cells = {max_cells} "
                f"(best so far {best[0]:.6g}); expected a coarser accuracy or a larger budget."
            )
        Phi_p, Gam_p = _rk4_polynomials(cells_r, A0, A1, B0, B1, h)
        powers = cells_dr[:, None] ** np.arange(1, 5)[None]  # (b, 4)
        eps_phi = np.sum(_spectral_norm(Phi_p[:, 1:]) * powers, axis=1)
        eps_gam = np.sum(np.linalg.norm(Gam_p[:, 1:], axis=2) * powers, axis=1)
        Phic, Gamc = Phi_p[:, 0], Gam_p[:, 0]
        z = np.exp(1j * cells_w * h)
        Mc = z[:, None, None] * eye[None] - Phic
        Rc = np.linalg.inv(Mc)
        nR = _spectral_norm(Rc)
        RG = np.einsum("bij,bj->bi", Rc, Gamc)
        CR = np.einsum("j,bji->bi", C, Rc)
        Hc = RG @ C
        dz = 2.0 * np.sin(np.minimum(0.5 * cells_dw * h, 0.5 * math.pi))
        eps = dz + eps_phi
        ok = eps * nR < 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            nRG = (np.linalg.norm(RG, axis=1) + nR * eps_gam) / (1.0 - eps * nR)
            dH = np.linalg.norm(CR, axis=1) * (eps * nRG + eps_gam)
        zd = z**d
        centre = np.abs(1.0 - zd * Hc)
        qc = q_mod(cells_w)
        value = qc * centre
        dzd = np.minimum(d * cells_dw * h, 2.0)
        upper = q_mod(np.maximum(cells_w - cells_dw, 0.0)) * (centre + dzd * np.abs(Hc) + dH)
        upper = np.where(ok, upper * (1.0 + 1e-12) + 1e-15, np.inf)
        i = int(np.argmax(value))
        if value[i] > best[0]:
            best = (float(value[i]), float(cells_w[i]), float(cells_r[i]))
        done = upper <= best[0] + tol
        if np.any(done):
            settled = max(settled, float(np.max(upper[done])))
        keep = ~done
        if not np.any(keep):
            break
        if decide_at is not None and best[0] >= decide_at:
            settled = max(settled, float(np.max(upper[keep])))
            refined = False
            break
        cw, cdw, cr, cdr = cells_w[keep], cells_dw[keep], cells_r[keep], cells_dr[keep]
        # split along the variable whose share of the cell's slack is larger
        part_w = dz * nRG + dzd * np.abs(Hc)
        part_r = eps_phi * nRG + eps_gam
        # where the resolvent bound failed (eps ||R_c|| >= 1, so nRG is meaningless) split
        # along the larger part of eps itself
        part_w = np.where(ok, part_w, dz)
        part_r = np.where(ok, part_r, eps_phi)
        split_w = ~(part_r[keep] > part_w[keep])
        # split in frequency (two children) or in rho (two children)
        hw = 0.5 * cdw
        hr = 0.5 * cdr
        cells_w = np.concatenate([
            np.where(split_w, cw - hw, cw), np.where(split_w, cw + hw, cw)
        ])
        cells_dw = np.concatenate([np.where(split_w, hw, cdw)] * 2)
        cells_r = np.concatenate([
            np.where(split_w, cr, cr - hr), np.where(split_w, cr, cr + hr)
        ])
        cells_dr = np.concatenate([np.where(split_w, cdr, hr)] * 2)
    upper_bound = max(settled, best[0])
    return SymbolBound(
        upper=upper_bound,
        lower=best[0],
        accuracy=tol,
        omega_rad_s=best[1],
        rho=best[2],
        rho_min=r_lo,
        rho_max=r_hi,
        stable=stable_lo and math.isfinite(upper_bound),
        refined=refined,
        n_cells=total,
        elapsed_s=time.perf_counter() - t0,
    )


# ============================================================================================
# A problem file: scope, margin, verdict
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class PlantIlcAnalysis:
    """Convergence of the learning law for the mismatched sampled-data loop of a problem file.

    Attributes
    ----------
    scope : str
        One of :data:`SCOPES`: what the verdict covers.
    analysed : bool
        False when the loop is outside what this analysis covers (see ``reason``).
    discretisation : str
        ``"rk4"`` (the simulator's loop) or ``"zoh"``.
    sample_time_s : float
        h, s.
    delta : int
        Delta / h.
    q_filter_cutoff_hz : float or None
        Q-filter cutoff, Hz.
    rho_range : InertiaRatioRange or None
        Range of rho covered.
    bound : SymbolBound or None
        The proven bound of the learning symbol over the range.
    margin : float
        Required distance below 1: certified only if ``bound.upper < 1 - margin``.
    accuracy : float
        Requested accuracy ``upper - lower`` of the bound (smaller than the margin).
    finite_horizon : bool
        The symbol bound also bounds the finite-horizon lifted operator (delta <= 1, no Q-filter;
        see :func:`symbol_bound`).
    growth_per_trial : float or None
        The attained peak ``bound.lower`` where it exceeds 1: the factor by which the error band
        near ``bound.omega_rad_s`` grows per trial, until the horizon's end absorbs it.
    certified : bool
        Monotone convergence in the ``M_n``-weighted l2 norm, proven for the scope.
    verdict : str
        ``"monotone"``, ``"monotone (long-horizon symbol only)"``, ``"monotone (sampled ZOH
        comparison, not proven)"``, ``"not certified"`` or ``"not analysed"``.
    reason : str
        The numbers behind the verdict, in words.
    elapsed_s : float
        Wall time, s.
    lifted : LiftedPlantBound or None
        The proven finite-horizon bound of the lifted operator over the rho range, where the
        symbol bound does not cover the horizon's end rows (Q-filter or delta >= 2; see
        :func:`rcopt.plant_ilc_bound.with_lifted_bound`); None where it was not computed.
    """

    scope: str
    analysed: bool
    discretisation: str
    sample_time_s: float
    delta: int
    q_filter_cutoff_hz: float | None
    rho_range: InertiaRatioRange | None
    bound: SymbolBound | None
    margin: float
    accuracy: float
    finite_horizon: bool
    growth_per_trial: float | None
    certified: bool
    verdict: str
    reason: str
    elapsed_s: float
    lifted: Any = None

    def summary(self) -> str:
        """One line: the scope, the verdict and the numbers behind it."""
        return f"learning for the {self.scope}: {self.verdict.upper()}: {self.reason}"

    def as_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (for certificate.json): every field, nested results as dicts,
        infinities as None."""

        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, tuple):
                return [clean(x) for x in v]
            return v

        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if dataclasses.is_dataclass(v):
                v = {k: clean(x) for k, x in dataclasses.asdict(v).items()}
            out[f.name] = clean(v)
        return out


def _loop_gains(spec: ProblemSpec) -> tuple[dict[str, Any] | None, str]:
    """The per-mode gains of a problem, or None and why the loop is not covered."""
    c, o, il = spec.controller, spec.observer, spec.ilc
    if spec.n_joints != 2:
        return None, f"the arm has {spec.n_joints} joints; the rho range is for two-link arms"
    if il.form != "scaled":
        return None, (
            "the torque-form law u_l += kp e + kd edot acts through M_p^-1(q(t)) and couples the "
            "joints; the mode analysis covers the scaled form u_l = M_n(q_r) w"
        )
    if o.enabled and o.form != "A":
        return None, (
            "observer B's gain Y M_n^-1(q) does not commute with M_p^-1 M_n, so the loop does not "
            "decouple into modes; the analysis covers observer A and no observer"
        )
    vectors = {"[controller].Kp": c.Kp, "[controller].Kd": c.Kd, "[ilc].kp": il.kp,
               "[ilc].kd": il.kd}
    if o.enabled:
        vectors["[observer].gain"] = o.gain
    for key, v in vectors.items():
        if len(set(v)) != 1:
            return None, (
                f"{key} = {list(v)} differs between joints; the loop decouples into the modes "
                "of M_p^-1 M_n only with the same gains on every joint"
            )
    return {
        "Kp": c.Kp[0], "Kd": c.Kd[0], "kp": il.kp[0], "kd": il.kd[0],
        "observer_gain": o.gain[0] if o.enabled else None,
    }, ""


def _rho_range_for(spec: ProblemSpec, scope: str) -> InertiaRatioRange:
    r = spec.robot
    model = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    if scope == "nominal model":
        plants = [model]
    elif scope == "plant of the file":
        t = spec.plant.resolved(r)
        plants = [inertia_matrices(t["masses"], t["lengths"], t["com"], t["inertias"])]
    else:
        plants = uncertainty_vertices(spec)
    return inertia_ratio_range(model, plants)


def plant_ilc_analysis(
    spec: ProblemSpec,
    *,
    scope: str = "plant of the file",
    margin: float = 1e-3,
    accuracy: float = 1e-4,
    discretisation: str = "rk4",
) -> PlantIlcAnalysis:
    """Certify monotone learning for the loop a problem file simulates.

    The scaled learning law, observer A (or none), equal gains on both joints: per mode rho of
    ``M_p^-1 M_n``, the sampled loop at ``[simulation].sample_time_s`` (RK4, as simulated) has the
    lifted learning operator ``X_rho``; in the inner product weighted by ``M_n`` the frozen
    two-joint operator is orthogonally the sum of its modes (``M_p^-1 M_n`` is self-adjoint in
    that inner product), so its norm is the largest mode norm, at most the proven
    :func:`symbol_bound` over the proven rho range (:func:`inertia_ratio_range`).

    Parameters
    ----------
    spec : ProblemSpec
        The problem.
    scope : str
        ``"plant of the file"`` (default: ``[plant]``), ``"uncertainty set"`` (every plant of
        ``[uncertainty]``) or ``"nominal model"`` (rho = 1).
    margin : float
        Certified only if the bound is below ``1 - margin``; must exceed ``accuracy``.
    accuracy : float
        Gap allowed between the proven bound and the attained supremum.
    discretisation : {"rk4", "zoh"}
        The simulator's RK4 loop, or the exact ZOH loop for comparison.

    Returns
    -------
    PlantIlcAnalysis

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> r = plant_ilc_analysis(load_problem(problems_dir() / "painting.toml"))
    >>> r.verdict, r.certified, bool(0.99 < r.bound.upper < 0.992)
    ('monotone', True, True)
    """
    t0 = time.perf_counter()
    scope = check_choice("scope", scope, SCOPES)
    check_choice("discretisation", discretisation, DISCRETISATIONS)
    acc = check_scalar("accuracy", accuracy, positive=True)
    marg = check_scalar("margin", margin, positive=True)
    if not marg > acc:
        raise InputError(
            f"margin = {marg!r} is not larger than accuracy = {acc!r}; expected a margin above "
            "the accuracy of the bound, so that a certified bound means something."
        )
    h = spec.simulation.sample_time_s
    delta = int(round(spec.ilc.Delta_s / h))
    qf = spec.ilc.q_filter_cutoff_hz
    base = {
        "scope": scope, "discretisation": discretisation, "sample_time_s": h, "delta": delta,
        "q_filter_cutoff_hz": qf, "margin": marg, "accuracy": acc,
    }
    gains, why = _loop_gains(spec)
    if gains is None:
        return PlantIlcAnalysis(
            **base, analysed=False, rho_range=None, bound=None, finite_horizon=False,
            growth_per_trial=None, certified=False, verdict="not analysed", reason=why,
            elapsed_s=time.perf_counter() - t0,
        )
    rr = _rho_range_for(spec, scope)
    if discretisation == "zoh":
        bound = _zoh_bound(gains, h, delta, rr, qf, acc)
    else:
        bound = symbol_bound(
            **gains, sample_time_s=h, delta=delta, rho_min=rr.rho_min, rho_max=rr.rho_max,
            q_filter_cutoff_hz=qf, accuracy=acc, decide_at=1.0 - marg,
        )
    finite = qf is None and delta in (0, 1)
    below = bound.stable and bound.upper < 1.0 - marg
    # only the RK4 loop's bound is proven; the ZOH loop is a sampled maximum, for comparison
    certified = below and finite and discretisation == "rk4"
    where = (
        f"sup |Q(1 - z^delta H_rho)| <= {bound.upper:.6f} (attained {bound.lower:.6f} at "
        f"{bound.omega_rad_s:.4g} rad/s, rho = {bound.rho:.4f}) over rho in "
        f"[{rr.rho_min:.4f}, {rr.rho_max:.4f}] ({scope}, sampled at h = {h:g} s by "
        f"{discretisation})"
    )
    if not bound.stable:
        verdict, reason = "not certified", f"the sampled loop is not stable for every rho; {where}"
    elif certified:
        verdict, reason = "monotone", f"{where} < 1 - margin = {1.0 - marg:g}"
    elif below and discretisation == "zoh":
        verdict = "monotone (sampled ZOH comparison, not proven)"
        reason = f"{where} < 1 - margin = {1.0 - marg:g} on a frequency grid (not a bound)"
    elif below:
        verdict = "monotone (long-horizon symbol only)"
        reason = (
            f"{where} < 1 - margin = {1.0 - marg:g}, but with "
            + ("a Q-filter" if qf is not None else f"delta = {delta}")
            + " the bound covers the bi-infinite operator, not the horizon's end rows"
        )
    else:
        verdict = "not certified"
        reason = f"{where} >= 1 - margin = {1.0 - marg:g}"
        if bound.lower > 1.0:
            reason += (
                f": the error band near {bound.omega_rad_s:.3g} rad/s grows by about "
                f"{bound.lower:.4f} per trial"
            )
    return PlantIlcAnalysis(
        **base, analysed=True, rho_range=rr, bound=bound, finite_horizon=finite,
        growth_per_trial=bound.lower if bound.lower > 1.0 else None, certified=certified,
        verdict=verdict, reason=reason, elapsed_s=time.perf_counter() - t0,
    )


def _zoh_bound(
    gains: dict[str, Any], h: float, delta: int, rr: InertiaRatioRange, qf: float | None,
    acc: float,
) -> SymbolBound:
    """Sampled supremum of the ZOH symbol (for comparison only: not a proven bound)."""
    t0 = time.perf_counter()
    w = np.unique(np.concatenate([np.geomspace(0.05, math.pi / h, 4000),
                                  np.linspace(0.0, math.pi / h, 4001)]))
    best = (-math.inf, 0.0, rr.rho_min)
    for rho in np.linspace(rr.rho_min, rr.rho_max, 1 if rr.rho_min == rr.rho_max else 41):
        m = mode_loop(float(rho), sample_time_s=h, discretisation="zoh", **gains)
        g = np.abs(mode_symbol(m, w, delta=delta, q_filter_cutoff_hz=qf))
        i = int(np.argmax(g))
        if g[i] > best[0]:
            best = (float(g[i]), float(w[i]), float(rho))
    return SymbolBound(
        upper=best[0], lower=best[0], accuracy=acc, omega_rad_s=best[1], rho=best[2],
        rho_min=rr.rho_min, rho_max=rr.rho_max, stable=True, refined=False, n_cells=w.size,
        elapsed_s=time.perf_counter() - t0,
    )
