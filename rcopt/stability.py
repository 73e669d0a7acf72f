r"""Solver-verified LMI certificates of the feedback loop with the disturbance observer.

Is the computed-torque loop with the disturbance observer stable, and how well does it reject
the disturbance? The augmented error system of docs/formulation.md §2 (the corrected Eq. 17 in [1]),

.. math::

    \frac{d}{dt}\begin{bmatrix}\varepsilon\\ \tilde\tau\end{bmatrix}
    = \underbrace{\begin{bmatrix} Z + Y K_b & D(q) \\ 0 & -K(q)\end{bmatrix}}_{A(q)}
      \begin{bmatrix}\varepsilon\\ \tilde\tau\end{bmatrix}
    + \underbrace{\begin{bmatrix}0\\ I\end{bmatrix}}_{B_w} \dot\tau_d,
    \qquad D(q) = \begin{bmatrix}0\\ M^{-1}(q)\end{bmatrix},

with :math:`\varepsilon = [e; \dot e]`, :math:`K_b = -[K_p\ K_d]`, and :math:`K(q) = K`
(observer A) or :math:`K(q) = Y M^{-1}(q)` (observer B), is certified by two families of
linear matrix inequalities (LMIs), solved with Clarabel (called directly, no modelling layer):

* decay rate: :math:`A(q)^T P + P A(q) + 2\alpha P \prec 0`, :math:`P \succ 0`, the largest
  :math:`\alpha` found by bisection, so :math:`V = x^T P x` decays as :math:`e^{-2\alpha t}`;
* ISS / bounded-real gain (Eqs. 21-27 in [1], made consistent in formulation.md §2):
  :math:`\begin{bmatrix}A^T P + P A + I & P B_w\\ B_w^T P & -\gamma^2 I
  \end{bmatrix}\prec 0`,
  so :math:`\dot V \le -|x|^2 + \gamma^2 |\dot\tau_d|^2`, with
  :math:`P = \operatorname{blkdiag}(P_1, P_2)` as in Eq. 21 and with a full :math:`P` for
  comparison; :math:`\gamma^2` is minimised directly (the LMI is linear in it).

:math:`M^{-1}` depends on the configuration, so each LMI is imposed on a grid of the joint it
depends on (theta2 of a two-link arm) *plus a proven bound between grid points* (see
:class:`ConfigurationCover`), and every solution is re-checked in numpy with the solver out
of the loop (:func:`recheck_lmi`). A certificate that fails the re-check is not certified,
whatever the solver reported. The margins, the condition cap, the bisection and the solver's
iteration budget are an :class:`LmiSettings`.

The second question, whether the learning law converges from trial to trial, is answered by
:mod:`rcopt.ilc_convergence`; :func:`rcopt.certificate.certify_problem` answers both for a
problem file and :mod:`rcopt.certificate` writes ``certificate.json``, ``stability.md`` and
the figure (docs/stability.md documents the JSON).

Sign convention: the LMIs use the e = q - q_d of formulation.md §2 (so D = +[0; M^-1]). rcopt's
controller uses e = q_r - q; the two differ by the state transform diag(-I, -I, I) on
[e; edot; tau_tilde], which leaves every eigenvalue, alpha and gamma unchanged (P changes by the
same congruence).

[1] Wang et al. (2021), *Repetitive Control Scheme of Robotic Manipulators Based on Improved
B-Spline Function*, Complexity 2021; corrected in docs/formulation.md.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rcopt._validation import check_choice, check_positive_settings, check_scalar, check_vector
from rcopt.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.dynamics import PlanarArm

__all__ = [
    "ConfigurationCover",
    "ErrorSystem",
    "LmiSettings",
    "LmiVerification",
    "LmiCertificate",
    "configuration_cover",
    "error_system",
    "recheck_lmi",
    "certify_decay",
    "certify_gain",
    "OBSERVER_FORMS",
]

#: Observer forms the error system knows: A and B of formulation.md §2, or none (tau_hat = 0).
OBSERVER_FORMS = ("A", "B", "none")

#: Relative tolerance of the check that M(q) = M0 + M1 cos(theta2) (floating-point noise only).
_FORM_RTOL = 1e-9

#: Serialises the SDP cache's np.load (see :func:`_cached_solve`'s comment).
_NPZ_READ_LOCK = threading.Lock()


@dataclass(frozen=True, kw_only=True)
class LmiSettings:
    """Settings of the LMI certificates (the defaults are what rcopt always used).

    The LMIs are linear in ``P`` once its scale is fixed; the margins and the condition cap
    below fix it. The margins are in the LMI's own units after that normalisation
    (``lambda_min(P) >= 1`` for the decay LMI, ``P >= margin I`` for the gain LMI).
    ``[verify]`` in a problem file sets ``grid_step_deg``, ``decay_margin``, ``gain_margin``
    and ``max_condition`` (docs/problem-format.md).

    Examples
    --------
    >>> LmiSettings().max_condition
    10000.0
    >>> LmiSettings(decay_margin=-1.0)
    Traceback (most recent call last):
    ...
    rcopt.errors.InputError: LmiSettings.decay_margin = -1.0; expected a number > 0.
    """

    grid_step_deg: float = 5.0
    """Largest spacing of the theta2 grid of the configuration cover, degrees (the reference
    LMI of formulation.md §2 uses 5)."""
    decay_margin: float = 1e-6
    """Margin ``m`` of the decay LMI: ``A^T P + P A + 2 alpha P <= -(2 r_k s + m) I``."""
    gain_margin: float = 1e-7
    """Margin ``m`` of the gain LMI, on both diagonal blocks and on ``P >= m I``."""
    recheck_fraction: float = 0.1
    """The numpy re-check requires ``recheck_fraction`` times the solve's margin."""
    max_condition: float = 1e4
    """``kappa_max`` of the decay LMI's ``I <= P <= kappa_max I`` (dimensionless, >= 1)."""
    decay_rel_tol: float = 1e-2
    """The bisection on alpha stops when its bracket is narrower than this times alpha."""
    max_bisections: int = 20
    """Cap on the number of bisection steps on alpha."""
    dense_factor: int = 10
    """The re-check's dense set of theta2 has this many times the grid's resolution."""
    solver_max_iter: int = 300
    """Clarabel's iteration budget per solve (``max_iter``)."""

    def __post_init__(self) -> None:
        check_positive_settings(self)
        if self.max_condition < 1:
            raise InputError(
                f"LmiSettings.max_condition = {self.max_condition!r}; expected a number >= 1 "
                "(the decay LMI bounds I <= P <= max_condition I)."
            )
        if self.recheck_fraction > 1:
            raise InputError(
                f"LmiSettings.recheck_fraction = {self.recheck_fraction!r}; expected a number "
                "in (0, 1]: the re-check may not ask for more than the solve enforced."
            )

    @property
    def solver_options(self) -> dict[str, Any]:
        """Clarabel settings (``clarabel.DefaultSettings`` attributes)."""
        return {"max_iter": self.solver_max_iter}


_DEFAULT_SETTINGS = LmiSettings()


# ============================================================================================
# Configuration dependence: a grid of theta2 with a proven bound between its points
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class ConfigurationCover:
    """A grid over the joint that ``M^-1`` depends on, with a proven bound between its points.

    For a planar two-link arm ``M(q) = M0 + M1 cos(theta2)`` exactly (formulation.md §1b, any
    centre of mass and link inertia), independent of ``theta1``. Every theta2 in the range lies
    within ``g = max_gap_rad`` of a grid point ``theta_k``; for ``|theta - theta_k| <= g``:

    * ``|cos theta - cos theta_k| <= d_k = |sin theta_k| g + g^2 / 2`` (Taylor, remainder
      ``|cos| / 2 <= 1 / 2``), and ``M(theta) = M_k + (cos theta - cos theta_k) M1``;
    * with ``D = M^-1(theta) - M^-1_k = -(M^-1_k + D) (M(theta) - M_k) M^-1_k``,
      ``||D|| <= d_k a_k + d_k b_k ||D||`` where ``a_k = ||M^-1_k M1 M^-1_k||_2`` and
      ``b_k = ||M1 M^-1_k||_2``; hence, when ``d_k b_k < 1`` (checked),

      ``||M^-1(theta) - M^-1_k||_2 <= r_k = d_k a_k / (1 - d_k b_k)``.

    Any matrix affine in ``M^-1`` therefore moves by at most ``(its gain) r_k`` around
    ``theta_k``: that is how :func:`recheck_lmi` proves an LMI on the whole range from its values
    at the grid points. (``lambda_min(M0 + c M1)`` is concave in ``c``, so ``lambda_star``, its
    smallest value over the range, is attained at an end of the range of ``cos theta2``.)

    Attributes
    ----------
    joint : int
        Index into ``q`` of the joint ``M`` depends on (1: theta2).
    theta_min_rad, theta_max_rad : float
        The range covered, rad.
    grid_rad : numpy.ndarray, shape (K,)
        Grid points, rad, uniformly spaced, including both ends.
    max_gap_rad : float
        Largest distance of any theta2 in the range from its nearest grid point (half the
        spacing), rad.
    M0, M1 : numpy.ndarray, shape (n, n)
        ``M(theta2) = M0 + M1 cos(theta2)``, kg m^2.
    Minv : numpy.ndarray, shape (K, n, n)
        ``M^-1`` at the grid points, 1/(kg m^2).
    lambda_star : float
        Guaranteed lower bound of ``lambda_min(M)`` over the range, kg m^2.
    radius : numpy.ndarray, shape (K,)
        ``r_k``: bound of ``||M^-1(theta) - M^-1(theta_k)||_2`` for ``|theta - theta_k| <= g``,
        1/(kg m^2).
    """

    joint: int
    theta_min_rad: float
    theta_max_rad: float
    grid_rad: np.ndarray = field(repr=False)
    max_gap_rad: float
    M0: np.ndarray = field(repr=False)
    M1: np.ndarray = field(repr=False)
    Minv: np.ndarray = field(repr=False)
    lambda_star: float
    radius: np.ndarray = field(repr=False)

    def minv_at(self, theta_rad: np.ndarray) -> np.ndarray:
        """``M^-1(theta2)``, shape (len(theta), n, n), from ``M0 + M1 cos(theta2)``."""
        th = np.atleast_1d(np.asarray(theta_rad, dtype=float))
        M = self.M0[None] + np.cos(th)[:, None, None] * self.M1[None]
        return np.linalg.inv(M)


def _cos_range(lo: float, hi: float) -> tuple[float, float]:
    """Exact range of cos over [lo, hi]."""
    c = [math.cos(lo), math.cos(hi)]
    c_lo, c_hi = min(c), max(c)
    # an interior multiple of 2 pi gives the maximum 1, an odd multiple of pi the minimum -1
    if math.floor(hi / (2 * math.pi)) * 2 * math.pi >= lo:
        c_hi = 1.0
    if math.floor((hi - math.pi) / (2 * math.pi)) * 2 * math.pi + math.pi >= lo:
        c_lo = -1.0
    return c_lo, c_hi


def configuration_cover(
    arm: PlanarArm,
    *,
    theta_range_rad: tuple[float, float] | None = None,
    grid_step_deg: float = 5.0,
) -> ConfigurationCover:
    """Grid theta2 of a two-link arm and bound ``M^-1`` between the grid points.

    Parameters
    ----------
    arm : PlanarArm
        The nominal model (:func:`rcopt.dynamics.planar_arm`); two joints.
    theta_range_rad : (float, float), optional
        Range of theta2 to cover, rad. Default ``(-pi, pi)``: every configuration.
    grid_step_deg : float
        Largest grid spacing, degrees (the reference LMI of formulation.md §2 uses 5).

    Returns
    -------
    ConfigurationCover

    Raises
    ------
    InputError
        If the arm does not have two joints, the range is empty, or ``M`` is not of the form
        ``M0 + M1 cos(theta2)`` (checked numerically to 1e-9 relative).

    Examples
    --------
    >>> from rcopt.dynamics import planar_arm
    >>> arm = planar_arm([5, 3], [1, 1], inertias=[2, 5])
    >>> cover = configuration_cover(arm)
    >>> cover.grid_rad.size, round(cover.lambda_star, 3)
    (73, 2.399)
    """
    n = arm.n_joints
    if n != 2:
        raise InputError(
            f"arm has {n} joints; expected 2: the configuration cover uses M(q) = M0 + M1 "
            "cos(theta2), which holds for planar two-link arms only."
        )
    step = check_scalar("grid_step_deg", grid_step_deg, positive=True)
    if theta_range_rad is None:
        lo, hi = -math.pi, math.pi
    else:
        rng = check_vector("theta_range_rad", theta_range_rad, size=2)
        lo, hi = float(rng[0]), float(rng[1])
        if not hi > lo:
            raise InputError(
                f"theta_range_rad = {tuple(theta_range_rad)!r}; expected (min, max) with max > min."
            )
    k = max(2, int(math.ceil((hi - lo) / math.radians(step) - 1e-12)) + 1)
    grid = np.linspace(lo, hi, k)
    gap = 0.5 * (hi - lo) / (k - 1)

    def m_at(q1: float, q2: float) -> np.ndarray:
        return np.asarray(arm.M([q1, q2]), dtype=float)

    Ma, Mb = m_at(0.0, 0.0), m_at(0.0, math.pi)
    M0, M1 = 0.5 * (Ma + Mb), 0.5 * (Ma - Mb)
    Mgrid = np.array([m_at(0.0, t) for t in grid])
    model = M0[None] + np.cos(grid)[:, None, None] * M1[None]
    scale = float(np.max(np.abs(Ma))) + 1.0
    resid = float(np.max(np.abs(Mgrid - model)))
    resid_q1 = float(np.max(np.abs(m_at(1.234, 0.7) - m_at(-2.0, 0.7))))
    if resid > _FORM_RTOL * scale or resid_q1 > _FORM_RTOL * scale:
        raise InputError(
            f"the arm's M(q) departs from M0 + M1 cos(theta2) by {max(resid, resid_q1):.3g} "
            "kg m^2; expected a planar two-link arm, whose M depends on cos(theta2) only."
        )
    c_lo, c_hi = _cos_range(lo, hi)
    lam = min(
        float(np.linalg.eigvalsh(M0 + c_lo * M1)[0]), float(np.linalg.eigvalsh(M0 + c_hi * M1)[0])
    )
    if not lam > 0:
        raise InputError(
            f"lambda_min(M) reaches {lam:.3g} kg m^2 over theta2 in [{lo:.3g}, {hi:.3g}] rad; "
            "expected a positive definite inertia matrix."
        )
    Minv = np.linalg.inv(Mgrid)
    a_k = np.linalg.norm(Minv @ M1 @ Minv, ord=2, axis=(1, 2))
    b_k = np.linalg.norm(M1[None] @ Minv, ord=2, axis=(1, 2))
    d_k = np.abs(np.sin(grid)) * gap + 0.5 * gap**2
    if not np.all(d_k * b_k < 1.0):
        raise InputError(
            f"grid_step_deg = {step!r} is too coarse: the bound between grid points needs "
            "d_k ||M1 M^-1_k|| < 1; expected a finer grid."
        )
    radius = d_k * a_k / (1.0 - d_k * b_k)
    return ConfigurationCover(
        joint=1,
        theta_min_rad=lo,
        theta_max_rad=hi,
        grid_rad=grid,
        max_gap_rad=gap,
        M0=M0,
        M1=M1,
        Minv=Minv,
        lambda_star=lam,
        radius=radius,
    )


# ============================================================================================
# The augmented error system (formulation.md §2, corrected Eq. 17)
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class ErrorSystem:
    """The augmented error system (corrected Eq. 17 in [1], formulation.md §2) on a theta2 grid.

    State ``x = [e; edot; tau_tilde]``, shape (3n,), input ``tau_d_dot``, shape (n,).

    Without the observer (``observer_form='none'``, ``tau_hat = 0``) the observer error is
    ``tau_tilde = tau_d`` itself, and taking its rate as the input would make it a pure
    integrator (no quadratic Lyapunov function; the loop is nevertheless stable). The system is
    then the tracking loop alone, state ``x = [e; edot]``, shape (2n,), with the disturbance
    itself as the input: ``e'' + Kd e' + Kp e = w``, ``w = M^-1(q) (u_l + tau_d)``. A does not
    depend on q (G = 0, no between-grid term), and since ``|w| <= |tau_d| / lambda_min(M)``,
    an L2 gain gamma from w is a gain of at most ``gamma / lambda_star`` from tau_d
    (:attr:`ConfigurationCover.lambda_star`).

    Attributes
    ----------
    Kp, Kd : numpy.ndarray, shape (n,)
        Feedback gains of ``e'' + Kd e' + Kp e = M^-1 (u_l + tau_tilde)``, 1/s^2 and 1/s.
    observer_form : str
        ``'A'`` (``tau_tilde_dot = -K tau_tilde + tau_d_dot``), ``'B'``
        (``tau_tilde_dot = -Y M^-1(q) tau_tilde + tau_d_dot``) or ``'none'`` (``tau_hat = 0``,
        so ``tau_tilde = tau_d`` and its dynamics is a pure integrator).
    observer_gain : numpy.ndarray, shape (n,)
        Diagonal of K (1/s) or of Y (kg m^2/s); zeros for ``'none'``.
    cover : ConfigurationCover
        The grid of theta2 and the bound between its points.
    """

    Kp: np.ndarray
    Kd: np.ndarray
    observer_form: str
    observer_gain: np.ndarray
    cover: ConfigurationCover = field(repr=False)

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.Kp.size)

    @property
    def n_states(self) -> int:
        """Dimension 3n of the state ``[e; edot; tau_tilde]`` (2n, ``[e; edot]``, without
        observer)."""
        return (2 if self.observer_form == "none" else 3) * self.n_joints

    def A(self, Minv: np.ndarray) -> np.ndarray:
        """System matrix ``A(q)`` for ``M^-1(q) = Minv``.

        ``Minv`` has shape (n, n), or (K, n, n) for K configurations at once; ``A`` then has
        shape (3n, 3n) or (K, 3n, 3n).

        # [1] Eq. (17), corrected in formulation.md §2: [[Z + Y K_b, D], [0, -K]].

        Without observer: ``[[0, I], [-Kp, -Kd]]``, shape (2n, 2n), for every q.
        """
        n = self.n_joints
        Minv = np.asarray(Minv, dtype=float)
        if self.observer_form == "none":
            A = np.zeros(Minv.shape[:-2] + (2 * n, 2 * n))
            A[..., :n, n:] = np.eye(n)
            A[..., n:, :n] = -np.diag(self.Kp)
            A[..., n:, n:] = -np.diag(self.Kd)
            return A
        A = np.zeros(Minv.shape[:-2] + (3 * n, 3 * n))
        A[..., :n, n : 2 * n] = np.eye(n)  # Z
        A[..., n : 2 * n, :n] = -np.diag(self.Kp)  # Y K_b, K_b = -[Kp Kd]
        A[..., n : 2 * n, n : 2 * n] = -np.diag(self.Kd)
        A[..., n : 2 * n, 2 * n :] = Minv  # D(q) = [0; M^-1(q)]
        # Differences to [1]: Eq. (17) has +K_d in this block (unstable); the observer error
        # dynamics is -K (form A) or -Y M^-1(q) (form B), formulation.md §2.
        if self.observer_form == "A":
            A[..., 2 * n :, 2 * n :] = -np.diag(self.observer_gain)
        elif self.observer_form == "B":
            A[..., 2 * n :, 2 * n :] = -np.diag(self.observer_gain) @ Minv
        return A

    @property
    def B_w(self) -> np.ndarray:
        """Input matrix ``[0; I]`` of ``tau_d_dot``, shape (3n, n) (of ``w = M^-1 tau_d``,
        shape (2n, n), without observer)."""
        n = self.n_joints
        return np.vstack([np.zeros((self.n_states - n, n)), np.eye(n)])

    def A_grid(self) -> np.ndarray:
        """``A`` at every grid point, shape (K, 3n, 3n)."""
        return self.A(self.cover.Minv)

    @property
    def G(self) -> np.ndarray:
        """``G``, shape (3n, n), with ``A(q) - A(q') = G (M^-1(q) - M^-1(q')) E_tau^T``.

        ``E_tau = [0; 0; I]`` selects the tau_tilde columns. Observer A: only D moves,
        ``G = [0; I; 0]``. Observer B: D and ``-Y M^-1`` move together, ``G = [0; I; -Y]``.
        Without observer A is constant: ``G = 0``, shape (2n, n).
        """
        n = self.n_joints
        G = np.zeros((self.n_states, n))
        if self.observer_form == "none":
            return G
        G[n : 2 * n] = np.eye(n)
        if self.observer_form == "B":
            G[2 * n :] = -np.diag(self.observer_gain)
        return G

    @property
    def between_grid_factor(self) -> np.ndarray:
        """``2 r_k``, shape (K,): near ``theta_k``, ``A^T P + P A`` moves by <= ``2 r_k ||P G||_2``.

        ``Delta(A^T P + P A) = Delta A^T P + P Delta A`` with
        ``P Delta A = (P G) Delta M^-1 E_tau^T``, so
        ``||Delta(A^T P + P A)||_2 <= 2 ||P G||_2 ||Delta M^-1||_2 <= 2 ||P G||_2 r_k``
        (:class:`ConfigurationCover`). Zero without observer (A does not depend on q).
        """
        if self.observer_form == "none":
            return np.zeros_like(self.cover.radius)
        return 2.0 * self.cover.radius


def error_system(
    arm: PlanarArm,
    Kp: Sequence[float] | np.ndarray,
    Kd: Sequence[float] | np.ndarray,
    *,
    observer_form: str = "A",
    observer_gain: Sequence[float] | np.ndarray | None = None,
    theta_range_rad: tuple[float, float] | None = None,
    grid_step_deg: float = 5.0,
) -> ErrorSystem:
    """Build the augmented error system of formulation.md §2 for given gains (any sign).

    Gains are taken as given, so destabilising designs (a negative ``Kd``, an observer gain
    of the wrong sign) can be analysed and are reported as not certified.

    Parameters
    ----------
    arm : PlanarArm
        Nominal model of a two-link arm.
    Kp, Kd : array_like, shape (n,) or scalar
        Feedback gains, 1/s^2 and 1/s.
    observer_form : {'A', 'B', 'none'}
        Disturbance observer of formulation.md §2.
    observer_gain : array_like, shape (n,) or scalar
        Diagonal of K (form A, 1/s) or of Y (form B); ignored for ``'none'``.
    theta_range_rad : (float, float), optional
        Range of theta2 to cover, rad (default: all of ``[-pi, pi]``).
    grid_step_deg : float
        Grid spacing of theta2, degrees.

    Returns
    -------
    ErrorSystem

    Examples
    --------
    >>> from rcopt.dynamics import planar_arm
    >>> arm = planar_arm([5, 3], [1, 1], inertias=[2, 5])
    >>> sys = error_system(arm, 100.0, 20.0, observer_form="A", observer_gain=40.0)
    >>> sys.A(sys.cover.Minv[0]).shape
    (6, 6)
    """
    n = arm.n_joints
    form = check_choice("observer_form", observer_form, OBSERVER_FORMS)
    kp = check_vector("Kp", np.broadcast_to(np.asarray(Kp, dtype=float), (n,)), size=n)
    kd = check_vector("Kd", np.broadcast_to(np.asarray(Kd, dtype=float), (n,)), size=n)
    if form == "none":
        gain = np.zeros(n)
    else:
        if observer_gain is None:
            raise InputError(f"observer_gain = None; expected the observer {form} gain diagonal.")
        gain = check_vector(
            "observer_gain", np.broadcast_to(np.asarray(observer_gain, dtype=float), (n,)), size=n
        )
    cover = configuration_cover(arm, theta_range_rad=theta_range_rad, grid_step_deg=grid_step_deg)
    return ErrorSystem(
        Kp=kp.copy(), Kd=kd.copy(), observer_form=form, observer_gain=gain.copy(), cover=cover
    )


# ============================================================================================
# LMIs: solve with Clarabel, then verify in numpy
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class LmiVerification:
    """Independent numpy re-check of an LMI certificate (the solver out of the loop).

    Attributes
    ----------
    P_min_eig : float
        Smallest eigenvalue of the symmetrised ``P``.
    P_condition : float
        Condition number ``lambda_max(P) / lambda_min(P)`` (inf if ``P`` is not positive).
    max_eig_grid : float
        Largest eigenvalue of the LMI matrix over the solve grid.
    between_grid_bound : float
        ``max_k 2 r_k ||P G||_2``: how much the LMI can rise between grid points (proven).
    max_eig_proven : float
        Largest eigenvalue of ``L(theta_k) + blkdiag(b I, 0)``, ``b = between_grid_bound``, over
        the grid: an upper
        bound of the LMI's largest eigenvalue over the whole theta2 range.
    max_eig_dense : float
        Largest eigenvalue of the LMI matrix on the dense verification set.
    n_dense : int
        Number of points of the dense verification set.
    margin : float
        Required margin: every eigenvalue above must be below ``-margin``.
    passed : bool
        True when ``P_min_eig > margin``, the condition number is finite and both
        ``max_eig_proven`` and ``max_eig_dense`` are below ``-margin``.
    reason : str
        What failed, or ``''``.
    """

    P_min_eig: float
    P_condition: float
    max_eig_grid: float
    between_grid_bound: float
    max_eig_proven: float
    max_eig_dense: float
    n_dense: int
    margin: float
    passed: bool
    reason: str


@dataclass(frozen=True, kw_only=True)
class LmiCertificate:
    """Result of one LMI: the solver's answer and its independent verification.

    Attributes
    ----------
    kind : str
        ``'decay'`` (``A^T P + P A + 2 alpha P < 0``) or ``'gain'`` (bounded-real LMI).
    structure : str
        ``'block'`` (``P = blkdiag(P1, P2)``, Eq. 21 in [1]) or ``'full'``.
    P : numpy.ndarray, shape (3n, 3n) or None
        The Lyapunov matrix (None when the solver found none).
    alpha : float or None
        Certified decay rate, 1/s: ``|x(t)| <= sqrt(cond P) e^{-alpha t} |x(0)|``.
    gamma : float or None
        Certified L2 / ISS gain from ``tau_d_dot`` to ``[e; edot; tau_tilde]`` (s).
    success : bool
        The solver reported an optimal (feasible) solution.
    status : str
        Clarabel's status, under the names cvxpy gives them (``'optimal'``,
        ``'optimal_inaccurate'``, ``'infeasible'``, ...), or why it was not run.
    certified : bool
        ``success`` and the numpy verification passed.
    reason : str
        Why it is not certified (``''`` when it is).
    verification : LmiVerification or None
        The numpy re-check (None when there was no ``P`` to check).
    margin : float
        Margin enforced in the solve; the re-check requires ``LmiSettings.recheck_fraction``
        of it (a tenth by default).
    stats : dict
        Solver details: solve time, number of solves, bisection history.
    """

    kind: str
    structure: str
    P: np.ndarray | None = field(repr=False)
    alpha: float | None
    gamma: float | None
    success: bool
    status: str
    certified: bool
    reason: str
    verification: LmiVerification | None
    margin: float
    stats: dict[str, Any] = field(default_factory=dict, repr=False)


def _lmi_matrix(
    system: ErrorSystem, A: np.ndarray, P: np.ndarray, kind: str, value: float
) -> np.ndarray:
    """The LMI matrix at one configuration, in numpy (value: alpha or gamma^2)."""
    if kind == "decay":
        return A.T @ P + P @ A + 2.0 * value * P
    nx = system.n_states
    Bw = system.B_w
    top = np.hstack([A.T @ P + P @ A + np.eye(nx), P @ Bw])
    bot = np.hstack([Bw.T @ P, -value * np.eye(Bw.shape[1])])
    return np.vstack([top, bot])


def _lmi_stack(
    system: ErrorSystem, Minv: np.ndarray, P: np.ndarray, kind: str, value: float
) -> np.ndarray:
    """The LMI matrices at many configurations, shape (K, m, m): :func:`_lmi_matrix` batched."""
    A = system.A(Minv)  # (K, nx, nx)
    AtP = np.swapaxes(A, -1, -2) @ P
    if kind == "decay":
        return AtP + P @ A + 2.0 * value * P
    nx = system.n_states
    Bw = system.B_w
    n_w = Bw.shape[1]
    K = A.shape[0]
    out = np.empty((K, nx + n_w, nx + n_w))
    out[:, :nx, :nx] = AtP + P @ A + np.eye(nx)
    out[:, :nx, nx:] = P @ Bw
    out[:, nx:, :nx] = Bw.T @ P
    out[:, nx:, nx:] = -value * np.eye(n_w)
    return out


def recheck_lmi(
    system: ErrorSystem,
    P: np.ndarray,
    *,
    kind: str,
    alpha: float | None = None,
    gamma: float | None = None,
    margin: float = 1e-8,
    dense_factor: int = 10,
) -> LmiVerification:
    """Re-check an LMI certificate in numpy: positive ``P`` and negative LMI over the whole range.

    Parameters
    ----------
    system : ErrorSystem
        The error system whose grid the certificate was solved on.
    P : array_like, shape (3n, 3n)
        Candidate Lyapunov matrix (symmetrised here).
    kind : {'decay', 'gain'}
        Which LMI.
    alpha : float, optional
        Decay rate, 1/s (``kind='decay'``).
    gamma : float, optional
        Gain (``kind='gain'``).
    margin : float
        Every checked eigenvalue must be below ``-margin`` and ``lambda_min(P)`` above it.
    dense_factor : int
        The dense verification set has ``dense_factor`` times the grid's resolution.

    Returns
    -------
    LmiVerification

    Notes
    -----
    With ``L(theta)`` the LMI matrix, ``L`` is affine in ``A`` and only its state block
    ``A^T P + P A`` depends on theta2, with
    ``||Delta(A^T P + P A)||_2 <= 2 ||P G||_2 ||Delta M^-1||_2 <= 2 ||P G||_2 r_k = b_k`` between
    a point and its nearest grid point (:attr:`ErrorSystem.G`, :class:`ConfigurationCover`).
    Therefore, for every theta2 in the range,
    ``v^T L(theta) v <= v^T (L(theta_k) + blkdiag(b_k I, 0)) v``, and
    ``max_eig_proven < 0`` proves the LMI on the whole range, not only at the grid points.
    """
    kind = check_choice("kind", kind, ("decay", "gain"))
    P = np.asarray(P, dtype=float)
    P = 0.5 * (P + P.T)
    nx = system.n_states
    if P.shape != (nx, nx) or not np.all(np.isfinite(P)):
        raise InputError(f"P has shape {P.shape} or non-finite entries; expected ({nx}, {nx}).")
    value = float(alpha if kind == "decay" else (gamma or 0.0) ** 2)
    if (kind == "decay" and alpha is None) or (kind == "gain" and gamma is None):
        raise InputError(
            f"recheck_lmi(kind={kind!r}) needs {'alpha' if kind == 'decay' else 'gamma'}."
        )
    ev = np.linalg.eigvalsh(P)
    p_min, p_max = float(ev[0]), float(ev[-1])
    cond = p_max / p_min if p_min > 0 else math.inf
    bounds = system.between_grid_factor * float(np.linalg.norm(P @ system.G, 2))  # (K,)
    bound = float(np.max(bounds))
    sel = np.zeros(nx + (system.n_joints if kind == "gain" else 0))
    sel[:nx] = 1.0
    grid_L = _lmi_stack(system, system.cover.Minv, P, kind, value)
    grid_max = float(np.max(np.linalg.eigvalsh(grid_L)[:, -1]))
    shifted = grid_L + bounds[:, None, None] * np.diag(sel)[None]
    proven_max = float(np.max(np.linalg.eigvalsh(shifted)[:, -1]))
    cover = system.cover
    n_dense = dense_factor * (cover.grid_rad.size - 1) + 1
    dense = np.linspace(cover.theta_min_rad, cover.theta_max_rad, n_dense)
    dense_L = _lmi_stack(system, cover.minv_at(dense), P, kind, value)
    dense_max = float(np.max(np.linalg.eigvalsh(dense_L)[:, -1]))
    problems = []
    if not p_min > margin:
        problems.append(f"P is not positive definite (min eigenvalue {p_min:.3g} <= {margin:.1g})")
    if not proven_max < -margin:
        problems.append(
            f"the LMI's largest eigenvalue, with the proven between-grid bound {bound:.3g}, is "
            f"{proven_max:.3g} >= -{margin:.1g}"
        )
    if not dense_max < -margin:
        problems.append(
            f"on the dense set of {n_dense} points the LMI's largest eigenvalue is "
            f"{dense_max:.3g} >= -{margin:.1g}"
        )
    return LmiVerification(
        P_min_eig=p_min,
        P_condition=cond,
        max_eig_grid=grid_max,
        between_grid_bound=bound,
        max_eig_proven=proven_max,
        max_eig_dense=dense_max,
        n_dense=n_dense,
        margin=margin,
        passed=not problems,
        reason="; ".join(problems),
    )


def _unstable_points(system: ErrorSystem) -> str:
    """A reason naming the worst grid point if some A(theta2) is not Hurwitz, else ''."""
    abscissa = np.max(np.linalg.eigvals(system.A_grid()).real, axis=1)  # (K,)
    k = int(np.argmax(abscissa))  # the first of equal maxima, as the loop it replaces
    worst, where = float(abscissa[k]), float(system.cover.grid_rad[k])
    if worst < 0:
        return ""
    hint = ""
    if np.any(system.Kd <= 0) or np.any(system.Kp <= 0):
        hint = f" (Kp = {system.Kp.tolist()}, Kd = {system.Kd.tolist()}: expected positive gains)"
    elif np.any(system.observer_gain <= 0):
        hint = f" (observer gain {system.observer_gain.tolist()}: expected positive entries)"
    return (
        f"A(theta2 = {math.degrees(where):.1f} deg) has an eigenvalue with real part "
        f"{worst:.4g} >= 0{hint}: no quadratic Lyapunov function exists"
    )


def _spectral_abscissa(system: ErrorSystem) -> float:
    return float(np.max(np.linalg.eigvals(system.A_grid()).real))


#: Clarabel's status -> the status string rcopt records (the names cvxpy uses for them).
_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
    "MaxIterations": "user_limit",
    "MaxTime": "user_limit",
}
_SOLVED = ("optimal", "optimal_inaccurate")


def _svec(F: np.ndarray) -> np.ndarray:
    """Clarabel's packing of symmetric matrices, along the last two axes.

    The upper triangle column by column, off-diagonal entries times sqrt(2) (so that
    ``svec(X) . svec(Y) = trace(X Y)``), as ``PSDTriangleConeT`` expects.
    """
    r, c, scale = _svec_index(F.shape[-1])
    return F[..., r, c] * scale


@functools.lru_cache(maxsize=16)
def _svec_index(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns and scale factors of :func:`_svec` for m x m matrices."""
    c, r = np.tril_indices(m)  # the lower triangle by rows is the upper one by columns
    return r, c, np.where(r == c, 1.0, math.sqrt(2.0))


class _Lmis:
    """A semidefinite program ``min c^T z`` s.t. ``F_k(z) = C_k + sum_j z_j A_jk >= 0``.

    Built once from numpy arrays and handed to Clarabel directly (no modelling layer): each
    block is one ``PSDTriangleConeT`` with ``s = svec(F_k(z)) = b - A z``. A block may carry a
    second coefficient set ``D_jk`` multiplied by a scalar parameter ``t`` (the decay rate of
    the bisection), so ``F_k(z) = C_k + sum_j z_j (A_jk + t D_jk)``; re-solving for a new
    ``t`` only rebuilds the sparse matrix.
    """

    def __init__(self, n_z: int) -> None:
        self.n_z = n_z
        self._A: list[np.ndarray] = []
        self._D: list[np.ndarray] = []
        self._b: list[np.ndarray] = []
        self._sizes: list[int] = []
        self._stacked: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.n_solves = 0
        """Solves asked for."""
        self.n_cached = 0
        """Of those, answered from the solution cache."""

    def psd(
        self, coeff: np.ndarray, const: np.ndarray, param_coeff: np.ndarray | None = None
    ) -> None:
        """Add ``const + sum_j z_j (coeff[j] + t param_coeff[j]) >= 0`` (symmetric blocks)."""
        m = const.shape[0]
        self._A.append(-_svec(coeff).T)  # (m(m+1)/2, n_z)
        self._D.append(
            np.zeros_like(self._A[-1]) if param_coeff is None else -_svec(param_coeff).T
        )
        self._b.append(_svec(const))
        self._sizes.append(m)
        self._stacked = None

    def psd_blocks(
        self, coeff: np.ndarray, const: np.ndarray, param_coeff: np.ndarray | None = None
    ) -> None:
        """:meth:`psd` for K blocks of one size at once: ``coeff`` (K, n_z, m, m), ``const``
        (K, m, m), ``param_coeff`` (K, n_z, m, m); the same program as K calls of :meth:`psd`,
        bit for bit (the same operations on each entry)."""
        m = const.shape[-1]
        self._A.extend(-np.swapaxes(_svec(coeff), 1, 2))  # K of (m(m+1)/2, n_z)
        if param_coeff is None:
            self._D.extend(np.zeros_like(self._A[-1]) for _ in range(const.shape[0]))
        else:
            self._D.extend(-np.swapaxes(_svec(param_coeff), 1, 2))
        self._b.extend(_svec(const))
        self._sizes.extend([m] * const.shape[0])
        self._stacked = None

    def stack(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The blocks stacked: ``A``, ``D`` (the coefficients of ``t``) and ``b``.

        Stacked once (on the first call; :meth:`solve` calls it) and kept until a block is
        added.
        """
        if self._stacked is None:
            self._stacked = (np.vstack(self._A), np.vstack(self._D), np.concatenate(self._b))
        return self._stacked

    def solve(
        self, c: np.ndarray, solver_options: dict[str, Any], t: float = 0.0
    ) -> tuple[str, np.ndarray | None]:
        """Clarabel's status (as rcopt records it) and ``z`` (None unless solved).

        The answer is looked up first in the solution cache (:func:`_cached_solve`): the same
        program, bit for bit, with the same settings and Clarabel version gives the same
        answer, so a repeated run does not solve it again; :attr:`n_cached` counts the
        answers taken from there. Every caller re-checks the returned ``z`` in numpy either
        way, so the cache only skips the search, never the proof.
        """
        A0, D, b = self.stack()
        A = A0 + t * D if t else A0
        status, x, cached = _cached_solve(self.n_z, np.asarray(c, float), A, b,
                                          tuple(self._sizes), dict(solver_options))
        self.n_solves += 1
        self.n_cached += cached
        return status, x


#: Environment variable that turns the SDP solution cache off (``0``).
SDP_CACHE_ENV = "RCOPT_SDP_CACHE"


def _clarabel_solve(
    n_z: int, c: np.ndarray, A: np.ndarray, b: np.ndarray, sizes: tuple[int, ...],
    solver_options: dict[str, Any],
) -> tuple[str, np.ndarray | None]:
    """One Clarabel solve of ``min c^T z`` s.t. ``b - A z`` in the PSD cones of ``sizes``."""
    import clarabel
    from scipy import sparse

    cones = [clarabel.PSDTriangleConeT(m) for m in sizes]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in solver_options.items():
        setattr(settings, key, value)
    P = sparse.csc_matrix((n_z, n_z))
    try:
        solution = clarabel.DefaultSolver(P, c, sparse.csc_matrix(A), b, cones, settings)
        result = solution.solve()
    except Exception as err:  # Clarabel raises its own PanicException and ValueError
        return f"solver_error: {err}", None
    status = _STATUS.get(str(result.status), f"solver_error: {result.status}")
    x = np.asarray(result.x, dtype=float)
    return status, (x if status in _SOLVED and np.all(np.isfinite(x)) else None)


def _cached_solve(
    n_z: int, c: np.ndarray, A: np.ndarray, b: np.ndarray, sizes: tuple[int, ...],
    solver_options: dict[str, Any],
) -> tuple[str, np.ndarray | None, bool]:
    """:func:`_clarabel_solve`, with its answers kept on disk by the program's content.

    The key is a SHA-256 of everything handed to Clarabel: ``n_z``, the objective ``c``, the
    constraint matrix ``A`` and vector ``b`` (their bytes, as passed), the cone sizes, the
    settings and Clarabel's version. Clarabel is deterministic (one thread), so a hit returns
    what the solve would have returned. The entry is ``rcopt_sdp_<hash>.npz`` in the cache
    folder of compiled code (``$RCOPT_CACHE_DIR``, pruned with it,
    :func:`rcopt._native.prune_cache`); solver errors are not kept. ``$RCOPT_SDP_CACHE = 0``
    turns the cache off. Returns the status, ``z`` and whether it came from the cache.
    """
    import os

    if os.environ.get(SDP_CACHE_ENV, "1").strip() == "0":
        return (*_clarabel_solve(n_z, c, A, b, sizes, solver_options), False)
    import hashlib

    import clarabel

    from rcopt._native import _PREFIX, _usable_cache_dir, prune_cache

    digest = hashlib.sha256()
    for part in (
        f"clarabel {clarabel.__version__} n_z {n_z} sizes {sizes} "
        f"settings {sorted(solver_options.items())!r} shape {A.shape}".encode(),
        np.ascontiguousarray(c, dtype=float).tobytes(),
        np.ascontiguousarray(A, dtype=float).tobytes(),
        np.ascontiguousarray(b, dtype=float).tobytes(),
    ):
        digest.update(len(part).to_bytes(8, "little") + part)
    try:
        folder = _usable_cache_dir()
    except OSError:
        return (*_clarabel_solve(n_z, c, A, b, sizes, solver_options), False)
    path = folder / f"{_PREFIX}sdp_{digest.hexdigest()[:24]}.npz"
    try:
        # one reader at a time: np.load parses the header with ast.literal_eval, which on
        # CPython 3.11 can fail from concurrent threads ("SystemError: AST constructor
        # recursion depth mismatch"); the LMI threads read their caches side by side
        with _NPZ_READ_LOCK, np.load(path, allow_pickle=False) as data:
            status = str(data["status"])
            x = np.array(data["x"], dtype=float) if bool(data["solved"]) else None
        if x is None or x.shape == (n_z,):
            return status, x, True
    except (OSError, KeyError, ValueError):  # absent, or unreadable: solve (and rewrite it)
        pass
    status, x = _clarabel_solve(n_z, c, A, b, sizes, solver_options)
    if status.startswith("solver_error"):
        return status, x, False
    import tempfile

    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".npz", dir=folder)
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, status=np.array(status), solved=np.array(x is not None),
                     x=np.zeros(0) if x is None else x)
        os.replace(tmp, path)
        prune_cache(folder, keep=[path])
    except OSError:  # a read-only or full cache only costs the next run a solve
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return status, x, False


def _p_basis(nx: int, n: int, structure: str) -> np.ndarray:
    """Basis ``E_i`` (shape (nb, nx, nx)) of the symmetric P: full, or blkdiag(P1, P2)."""
    # [1] Eq. (21): V = eps^T P1 eps + tau_tilde^T P2 tau_tilde, i.e. P = blkdiag(P1, P2).
    blocks = [(0, nx)] if structure == "full" else [(0, nx - n), (nx - n, nx)]
    basis = []
    for lo, hi in blocks:
        for i in range(lo, hi):
            for j in range(i, hi):
                E = np.zeros((nx, nx))
                E[i, j] = E[j, i] = 1.0
                basis.append(E)
    return np.array(basis)


def _norm_coeffs(basis: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Coefficients of ``[[s I, G^T P], [P G, s I]]`` in z = [p, s] (without the s column)."""
    nx, n = G.shape
    out = np.zeros((basis.shape[0], n + nx, n + nx))
    # each E_i has at most one 1 per row and column: every entry is one product, exact in
    # any order, so the batched product is the one-at-a-time one bit for bit
    PG = basis @ G
    out[:, n:, :n] = PG
    out[:, :n, n:] = np.transpose(PG, (0, 2, 1))
    return out


def certify_decay(
    system: ErrorSystem,
    *,
    structure: str = "full",
    settings: LmiSettings | None = None,
) -> LmiCertificate:
    r"""Largest certified decay rate alpha of the error system, by bisection on an LMI.

    .. math::

        A(\theta_k)^T P + P A(\theta_k) + 2\alpha P \preceq -(2 r_k s + m) I,
        \qquad I \preceq P \preceq \kappa_{max} I, \quad \|P G\|_2 \le s,

    at every grid point ``theta_k``; ``2 r_k s`` covers the whole theta2 range between grid
    points (:attr:`ErrorSystem.between_grid_factor`, :attr:`ErrorSystem.G`). A trial alpha
    counts as feasible only if Clarabel returns a solution *and* :func:`recheck_lmi` passes.
    Bisection starts from ``alpha < -max Re eig A(theta_k)``, which no quadratic Lyapunov
    function can beat.

    Parameters
    ----------
    system : ErrorSystem
        The augmented error system.
    structure : {'full', 'block'}
        ``P`` unstructured, or ``blkdiag(P1, P2)`` as in Eq. 21 of [1].
    settings : LmiSettings, optional
        ``m = decay_margin`` above (the re-check requires ``recheck_fraction`` of it),
        ``kappa_max = max_condition``, the largest condition number of ``P`` accepted (as
        alpha approaches the slowest eigenvalue, ``P`` must become ill-conditioned), the
        bisection's ``decay_rel_tol`` and ``max_bisections``, and Clarabel's budget; default
        ``LmiSettings()``.

    Returns
    -------
    LmiCertificate
        ``kind='decay'``, with ``alpha`` the largest verified decay rate (1/s).

    Examples
    --------
    >>> from rcopt.dynamics import planar_arm
    >>> arm = planar_arm([5, 3], [1, 1], inertias=[2, 5])
    >>> sys = error_system(arm, 100.0, 20.0, observer_gain=40.0)
    >>> cert = certify_decay(sys)
    >>> cert.certified, 5.0 < cert.alpha < 10.0
    (True, True)
    """
    structure = check_choice("structure", structure, ("full", "block"))
    cfg = _DEFAULT_SETTINGS if settings is None else settings
    margin, max_condition = cfg.decay_margin, cfg.max_condition
    recheck_margin = margin * cfg.recheck_fraction
    nx, n = system.n_states, system.n_joints
    t0 = time.perf_counter()
    basis = _p_basis(nx, n, structure)
    nb = basis.shape[0]
    # z = [p; s]: P = sum_i p_i E_i and the bound s >= ||P G||_2. The program is built once;
    # the bisection only changes alpha, which multiplies P in the grid LMIs.
    eye = np.eye(nx)
    zero_s = np.zeros((1, nx, nx))
    P_c = np.concatenate([basis, zero_s])
    prog = _Lmis(nb + 1)
    # Homogeneous in P: normalise lambda_min(P) >= 1 and bound the condition number.
    prog.psd(P_c, -eye)
    prog.psd(-P_c, max_condition * eye)
    norm_c = np.concatenate([_norm_coeffs(basis, system.G), np.eye(n + nx)[None]])
    prog.psd(norm_c, np.zeros((n + nx, n + nx)))
    for A, fac in zip(system.A_grid(), system.between_grid_factor, strict=True):
        lin = np.concatenate([np.einsum("ji,bjk->bik", A, basis) + basis @ A, fac * eye[None]])
        # -(A^T P + P A + 2 alpha P + (2 r_k s + m) I) >= 0
        prog.psd(-lin, -margin * eye, param_coeff=-2.0 * P_c)
    objective = np.zeros(nb + 1)  # feasibility: a central, well-verified P
    history: list[dict[str, Any]] = []

    def attempt(a: float) -> tuple[bool, str, np.ndarray | None, LmiVerification | None]:
        status, z = prog.solve(objective, cfg.solver_options, t=a)
        # The numpy verification is the judge: an 'optimal_inaccurate' P that verifies is a
        # valid certificate, an 'optimal' one that does not verify is not.
        Pv = np.tensordot(z[:nb], basis, axes=1) if z is not None else None
        ver = None
        if Pv is not None:
            ver = recheck_lmi(
                system,
                Pv,
                kind="decay",
                alpha=a,
                margin=recheck_margin,
                dense_factor=cfg.dense_factor,
            )
        history.append({"alpha": a, "status": status, "verified": bool(ver and ver.passed)})
        return ver is not None and ver.passed, status, Pv, ver

    unstable = _unstable_points(system)
    best: tuple[float, str, np.ndarray | None, LmiVerification | None] | None = None
    lo, hi = 0.0, -_spectral_abscissa(system)
    # The bisection's first step, alpha = hi / 2, comes first: a P verified there is verified
    # for alpha = 0 too (A^T P + P A + 2 alpha P decreases with alpha, P > 0), so alpha = 0 is
    # solved only when it fails, and the steps are those of the bisection from [0, hi].
    ok, steps = False, 0
    if hi > 0 and cfg.max_bisections > 0:
        steps = 1
        ok, status, Pv, ver = attempt(0.5 * hi)
        if ok:
            lo, best = 0.5 * hi, (0.5 * hi, status, Pv, ver)
        else:
            hi = 0.5 * hi
    if not ok:
        ok, status, Pv, ver = attempt(0.0)
        if ok:
            best = (0.0, status, Pv, ver)
    if best is not None:
        for _ in range(cfg.max_bisections - steps):
            if hi - lo <= cfg.decay_rel_tol * max(lo, 1e-12):
                break
            mid = 0.5 * (lo + hi)
            ok_m, st_m, P_m, ver_m = attempt(mid)
            if ok_m:
                lo, best = mid, (mid, st_m, P_m, ver_m)
            else:
                hi = mid
        alpha_bracket = (lo, hi)
    else:
        alpha_bracket = (math.nan, math.nan)
    stats = {
        "solve_time_s": time.perf_counter() - t0,
        "n_solves": len(history),
        "cached_solves": prog.n_cached,
        "bisection": history,
        "alpha_bracket": alpha_bracket,
        "spectral_bound": -_spectral_abscissa(system),
        "max_condition": max_condition,
        "solver": "CLARABEL",
        "solver_options": cfg.solver_options,
    }
    if best is None:
        reasons = [r for r in (unstable,) if r]
        if status not in _SOLVED:
            reasons.append(f"Clarabel found no P even for alpha = 0 (status {status})")
        elif ver is not None and not ver.passed:
            reasons.append(f"the solver's P for alpha = 0 failed verification: {ver.reason}")
        return LmiCertificate(
            kind="decay",
            structure=structure,
            P=Pv,
            alpha=None,
            gamma=None,
            success=status in _SOLVED,
            status=status,
            certified=False,
            reason="; ".join(reasons) or "not certified",
            verification=ver,
            margin=margin,
            stats=stats,
        )
    a_best, st_best, P_best, ver_best = best
    return LmiCertificate(
        kind="decay",
        structure=structure,
        P=P_best,
        alpha=a_best,
        gamma=None,
        success=True,
        status=st_best,
        certified=True,
        reason="",
        verification=ver_best,
        margin=margin,
        stats=stats,
    )


def certify_gain(
    system: ErrorSystem,
    *,
    structure: str = "block",
    settings: LmiSettings | None = None,
) -> LmiCertificate:
    r"""Smallest certified ISS / L2 gain gamma from ``tau_d_dot`` to ``[e; edot; tau_tilde]``.

    .. math::

        \begin{bmatrix} A(\theta_k)^T P + P A(\theta_k) + I & P B_w \\
        B_w^T P & -\mu I \end{bmatrix}
        \preceq -\begin{bmatrix}(2 r_k s + m) I & 0\\ 0 & m I\end{bmatrix},
        \qquad P \succeq m I, \quad \|P G\|_2 \le s,

    minimising ``mu = gamma^2`` (linear, no bisection). Then
    :math:`\dot V \le -|x|^2 + \gamma^2 |\dot\tau_d|^2` for every theta2 in the range
    (the consistent form of Eqs. 21-27 in [1], formulation.md §2), which is input-to-state
    stability with an L2 gain of at most gamma.

    Parameters
    ----------
    system : ErrorSystem
        The augmented error system.
    structure : {'block', 'full'}
        ``P = blkdiag(P1, P2)`` (Eq. 21 in [1]) or unstructured, for comparison.
    settings : LmiSettings, optional
        ``m = gain_margin`` above (the re-check requires ``recheck_fraction`` of it) and
        Clarabel's budget; default ``LmiSettings()``.

    Returns
    -------
    LmiCertificate
        ``kind='gain'``, with ``gamma`` (s) when certified.

    Examples
    --------
    >>> from rcopt.dynamics import planar_arm
    >>> arm = planar_arm([5, 3], [1, 1], inertias=[2, 5])
    >>> sys = error_system(arm, 100.0, 20.0, observer_gain=40.0)
    >>> cert = certify_gain(sys)
    >>> cert.certified, abs(cert.gamma - 0.025) < 0.0025
    (True, True)
    """
    # Differences to [1]: Eqs. (22)-(27) are not symmetrised and mix tau_d, tau_tilde and
    # exponents of gamma; this is the consistent bounded-real LMI of formulation.md §2.
    structure = check_choice("structure", structure, ("block", "full"))
    cfg = _DEFAULT_SETTINGS if settings is None else settings
    margin = cfg.gain_margin
    nx, n = system.n_states, system.n_joints
    m = nx + n
    t0 = time.perf_counter()
    basis = _p_basis(nx, n, structure)
    nb = basis.shape[0]
    prog = _Lmis(nb + 2)  # z = [p; s; mu]
    Bw = system.B_w
    eye = np.eye(nx)
    P_c = np.concatenate([basis, np.zeros((2, nx, nx))])
    prog.psd(P_c, -margin * eye)
    norm_c = np.concatenate(
        [_norm_coeffs(basis, system.G), np.eye(n + nx)[None], np.zeros((1, n + nx, n + nx))]
    )
    prog.psd(norm_c, np.zeros((n + nx, n + nx)))
    const = np.zeros((m, m))
    const[:nx, :nx] = (1.0 + margin) * eye
    const[nx:, nx:] = margin * np.eye(n)
    mu_c = np.zeros((m, m))
    mu_c[nx:, nx:] = -np.eye(n)
    for A, fac in zip(system.A_grid(), system.between_grid_factor, strict=True):
        s_c = np.zeros((m, m))
        s_c[:nx, :nx] = fac * eye
        lin = np.zeros((nb + 2, m, m))
        # A^T E_i + E_i A, E_i B_w for all i at once (one product per entry: bit for bit the
        # one-at-a-time products, see _norm_coeffs)
        lin[:nb, :nx, :nx] = np.einsum("ji,bjk->bik", A, basis) + basis @ A
        EB = basis @ Bw
        lin[:nb, :nx, nx:] = EB
        lin[:nb, nx:, :nx] = np.transpose(EB, (0, 2, 1))
        lin[nb], lin[nb + 1] = s_c, mu_c
        prog.psd(-lin, -const)  # -(const + sum_j z_j lin_j) >= 0
    objective = np.zeros(nb + 2)
    objective[nb + 1] = 1.0  # minimise mu = gamma^2
    status, z = prog.solve(objective, cfg.solver_options)
    success = z is not None
    stats = {
        "solve_time_s": time.perf_counter() - t0,
        "n_solves": 1,
        "cached_solves": prog.n_cached,
        "solver": "CLARABEL",
        "solver_options": cfg.solver_options,
    }
    unstable = _unstable_points(system)
    if not success:
        reasons = [r for r in (unstable,) if r]
        reasons.append(f"Clarabel found no P (status {status})")
        return LmiCertificate(
            kind="gain",
            structure=structure,
            P=None,
            alpha=None,
            gamma=None,
            success=False,
            status=status,
            certified=False,
            reason="; ".join(reasons),
            verification=None,
            margin=margin,
            stats=stats,
        )
    Pv = np.tensordot(z[:nb], basis, axes=1)
    gamma = float(math.sqrt(max(float(z[nb + 1]), 0.0)))
    ver = recheck_lmi(
        system,
        Pv,
        kind="gain",
        gamma=gamma,
        margin=margin * cfg.recheck_fraction,
        dense_factor=cfg.dense_factor,
    )
    reason = "" if ver.passed else f"the solver's P failed the numpy verification: {ver.reason}"
    return LmiCertificate(
        kind="gain",
        structure=structure,
        P=Pv,
        alpha=None,
        gamma=gamma,
        success=True,
        status=status,
        certified=ver.passed,
        reason=reason,
        verification=ver,
        margin=margin,
        stats=stats,
    )
