r"""The model-based laws' convergence condition for the plant: a proven long-horizon symbol bound.

The gradient law (:mod:`rcopt.learning.gradient`, fixed step, or a line search whose steps
are bounded: every step in a range at once, ``step_range``) and the norm-optimal law
(:mod:`rcopt.learning.norm_optimal`) step on the **model's** Jacobian G while the error is the
**plant's**. This module proves, for the plant of the file (or every plant of
``[uncertainty]``), the frozen-configuration, long-horizon version of their monotone
convergence, with the frozen mode loops :mod:`rcopt.plant_ilc` builds for the PD law (the same
RK4-sampled loop, observer A included). docs/learning.md has the derivation in words.

**The frozen loop in joint space.** At a frozen configuration the learning torque u_l reaches
the error through :math:`w = M_n^{-1}u_l` and, per eigenvector of :math:`M_p^{-1}M_n`
(eigenvalue :math:`\rho_j`), the scalar mode loop :math:`P_\rho(z) = c(zI-\Phi_\rho)^{-1}
\Gamma_\rho`, :math:`c = [1, 0, 0]` (:func:`rcopt.plant_ilc.mode_loop` with output e). With
T the eigenvectors normalised by :math:`T^TM_nT = I` and :math:`D = \mathrm{diag}(P_{\rho_j})`,
the long-horizon symbols (Laurent operators, :math:`G^T \leftrightarrow G(z)^*`) are

.. math::

    G(z) = P_1(z)\,M_n^{-1}, \qquad G_p(z) = T D(z) T^{-1} M_n^{-1} .

Gradient law, :math:`u^+ = u - \beta G^Te` (Euclidean adjoint, as the law computes it):

.. math::

    L(z) = I - \beta G_p G^* = I - \beta\,\overline{P_1}\, T D T^{-1}\, M_n^{-2} .

Norm-optimal law with :math:`Q_e = qI`, :math:`R = rI`, S = 0 and step fraction g,
:math:`\Delta u = -gH^{-1}G^TQ_e e`, :math:`H = G^TQ_eG + R`:

.. math::

    L(z) = I - g\,\overline{P_1}\, T D T^{-1}\,(|P_1|^2 I + \varepsilon M_n^2)^{-1},
    \qquad \varepsilon = r/q .

Both are :math:`L = I - FA` with F normal in the :math:`M_n` inner product (eigenvalues
:math:`f_j`, eigenvectors T) and A a positive function of :math:`M_n` (self-adjoint in that
inner product, eigenvalues in :math:`[a_-, a_+]`); the modes do **not** decouple (A and F do not
commute unless M_n is a multiple of I or :math:`\rho` is the same for both modes). In the norm
:math:`\lVert x\rVert_W^2 = x^*M_nAx`,

.. math::

    A - L^*AL = A\,(F + F^* - F^*AF)\,A \succeq A\,(F + F^* - a_+F^*F)\,A ,

and :math:`F + F^* - a_+F^*F = \sum_j (2\,\mathrm{Re} f_j - a_+|f_j|^2)\,P_j`: L is
non-expansive in the W-norm at that frequency if :math:`|1 - a_+f_j| \le 1` for both modes.
Write :math:`a_+f_j = \kappa_\omega\Delta_j` with the mismatch :math:`\Delta_j =
P_{\rho_j}/P_1` and the model's own learning gain at that frequency,
:math:`\kappa_\omega = \beta|P_1|^2/\lambda_{\min}(M_n)^2` (gradient) or
:math:`g|P_1|^2/(|P_1|^2 + \varepsilon\lambda_{\min}(M_n)^2)` (norm-optimal): on the model
(:math:`\Delta = 1`) the worst direction contracts by :math:`|1 - \kappa_\omega|`. Per mode,
:math:`1 - |1 - \kappa_\omega\Delta|^2 = \kappa_\omega(2\mathrm{Re}\Delta -
\kappa_\omega|\Delta|^2)`, so the number

.. math::

    \sigma_\rho(\omega) = 1 - \frac{1 - |1 - \kappa_\omega\Delta_\rho|^2}
    {1 - |1 - \kappa_\omega|^2}
    = 1 - \frac{2\,\mathrm{Re}\,\Delta_\rho - \kappa_\omega|\Delta_\rho|^2}{2 - \kappa_\omega}

is the share of the model's per-frequency contraction that the plant loses (0 on the model,
< 1 iff the mode is non-expansive, > 1 where it grows), and with
:math:`\bar\sigma = \sup_{\omega,\rho}\sigma_\rho(\omega) < 1`,
:math:`A - L^*AL \succeq (1 - \bar\sigma)\,\kappa_\omega(2 - \kappa_\omega)\,(a_-/a_+)\,A`:

.. math::

    \lVert L(z)\rVert_W^2 \le 1 - (1 - \bar\sigma)\,\kappa_\omega(2 - \kappa_\omega)\,
    \frac{a_-}{a_+} ,

the plant keeps at least the fraction :math:`1 - \bar\sigma` of the model's own learning at
every frequency. :func:`relative_symbol_bound` proves an upper bound of :math:`\bar\sigma`
over frequency and the plant's rho range by the branch and bound of
:func:`rcopt.plant_ilc.symbol_bound` (its cells and its RK4 polynomials in rho), on the
exact polynomials :math:`P_\rho = n_\rho/a_\rho` in (z, rho) (:class:`_Mismatch`), with the
model's own gain :math:`\kappa_\omega < 2` proven on every cell. :math:`\sigma` is monotone
in :math:`\kappa_\omega` at each (omega, rho) (its derivative has the sign of
:math:`|\Delta|^2 - \mathrm{Re}\Delta`), so the gain's range over the configurations covered
(:math:`\lambda_{\min}(M_n(\theta_2))`: concave in :math:`\cos\theta_2`, so its minimum is
at an end of the cover's range of :math:`\cos\theta_2`; its maximum bounded by a grid and
Weyl's inequality) and over the step fractions of a relaxation schedule is covered by its two
ends: two bounds, the larger decides.

**Why a relative symbol, and the "<= 1" of the nominal condition.** The error map itself has
:math:`\sup_\omega\lVert L(z)\rVert = 1` already on the model: where :math:`|P_1| \to 0` (high
frequency) the law learns nothing and :math:`|1 - \kappa_\omega| \to 1`; a bound such as
0.99997 of that norm would not be a certificate (the margin rule of :mod:`rcopt.plant_ilc`),
and a margin below 1 can never be met. :math:`\bar\sigma` is 0 on the model and is what the
verdict compares with ``1 - margin``: certified means the plant keeps at least ``margin`` of
the model's contraction at every frequency, so the error never grows in the W-norm and every
frequency the model learns is learnt on the plant (at the model's own, possibly tiny, rate
where :math:`|P_1|` is small: the verdict does not claim a uniform contraction, which the model
does not have either). The unreachable first sample e(t_0) of the finite trial is a boundary
effect of the horizon, outside the long-horizon symbol.

**What is covered.** The frozen configuration (M_n, M_p held, as the PD law's analysis) at
every configuration of a :class:`ConfigurationCover`, the bi-infinite (long-horizon)
operator, the linearisation the law steps on taken equal to the nominal loop's (its
operating point drops out of the frozen loop). The frozen picture is a statement per
configuration, so it needs the configurations the arm is in during the trials, and only
those: the configuration-wide extremes (:math:`\lambda_{\min}(M_n)` at
:math:`\cos\theta_2 = 1`, the rho range at either end of [-1, 1]) are not needed for
soundness where the arm never goes there. :func:`reference_cover` gives the interval of
theta2 that holds every configuration of a trial whose theta2 tracking error stays below a
margin (0.1 rad, :data:`COVER_MARGIN_RAD`); :func:`rcopt.law_comparison.plant_condition` uses
it for the trial's reference after checking that the plant's first trial and the model's
trial the law linearises around stay in it (else every configuration,
:func:`every_configuration`, the default here). Both the rho range and
the gain's range are taken over the cover's :math:`\cos\theta_2` range, independently (a box:
conservative, sound). Not
covered: the finite horizon (the adjoint is anti-causal, so the trial's :math:`G_pG^T` is the
compression of :math:`G_pP_NG^T`, which depends on N, not a compression of the Laurent
operator: unlike the PD law's causal :math:`I - S_\Delta H`, a finite-section argument does not
apply), the variation of M along the trajectory, the line-search rules without a step bound
(their step depends on each trial's error: not a fixed linear map; with a bound,
``step_range`` covers every step below it at once), the conjugate rule (its direction
carries the earlier trials' errors), weights that differ between joints, S > 0, and
whether the trials after the first stay in the cover.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import eigh, matrix_balance

from rcopt._validation import check_choice, check_scalar
from rcopt.box_certificate import TASK_BOX_MARGIN_RAD
from rcopt.errors import InputError
from rcopt.learning.analysis import LawConvergence, _result
from rcopt.plant_ilc import (
    SCOPES,
    InertiaRatioRange,
    _mode_matrices,
    _rk4_polynomials,
    _spectral_norm,
    inertia_matrices,
    inertia_ratio_range,
    rk4_discretise,
    uncertainty_vertices,
)
from rcopt.stability import _cos_range

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.problem import ProblemSpec

__all__ = [
    "STATUS",
    "ROUNDING",
    "COVER_MARGIN_RAD",
    "ConfigurationCover",
    "every_configuration",
    "reference_cover",
    "GainBound",
    "RelativeSymbolBound",
    "PlantSymbolAnalysis",
    "relative_symbol",
    "model_gain_bound",
    "relative_symbol_bound",
    "plant_symbol_analysis",
    "plant_symbol_condition",
    "ProvenStep",
    "largest_proven_step",
    "gradient_max_step",
]

#: The status of a condition proven by the long-horizon symbol (it is not the finite trial's).
STATUS = "proven (long-horizon symbol)"

#: Added to every cell's bound of sigma for the rounding of the polynomial evaluation: against
#: the resolvent of :func:`rcopt.plant_ilc.mode_symbol`, Delta agrees to 2.3e-7 relative near
#: the Nyquist frequency (P has a zero close to z = -1) and 3e-10 near z = 1 (tests).
ROUNDING = 1e-6

#: Margin of the configuration cover around the reference's theta2 range, rad
#: (:func:`reference_cover`): the room the task's joint box of the URDF certificate leaves for
#: the trials' tracking error (:data:`rcopt.box_certificate.TASK_BOX_MARGIN_RAD`).
COVER_MARGIN_RAD = TASK_BOX_MARGIN_RAD


# --------------------------------------------------------------------------------------------
# The configurations covered
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ConfigurationCover:
    r"""The frozen configurations a plant condition covers: an interval of theta2 and the
    exact range of :math:`\cos\theta_2` over it (M_n and M_p of a two-link arm depend on
    :math:`\cos\theta_2` only, so the range of cos is what the proof uses)."""

    theta2_min_rad: float
    """Lower end of the theta2 interval, rad."""
    theta2_max_rad: float
    """Upper end of the theta2 interval, rad."""
    cos_range: tuple[float, float]
    r"""Exact range of :math:`\cos\theta_2` over the interval."""
    margin_rad: float
    """How much wider than the reference's range the interval is on each side, rad (0 for
    every configuration)."""
    label: str
    """What the cover is, in words."""

    def contains(self, q: Any, radius_rad: float = 0.0) -> np.ndarray:
        r"""Whether each configuration of ``q`` (shape (..., 2), rad) is covered, i.e. its
        :math:`\cos\theta_2` lies in :attr:`cos_range` (1e-12 of rounding allowed); with
        ``radius_rad`` > 0, whether every theta2 within that distance of it is (the exact
        range of cos over :math:`[\theta_2 - r, \theta_2 + r]`, as :func:`reference_cover`).
        """
        th = np.asarray(q, dtype=float)[..., 1]
        r = check_scalar("radius_rad", radius_rad, nonnegative=True)
        a, b = th - r, th + r
        c_lo, c_hi = np.minimum(np.cos(a), np.cos(b)), np.maximum(np.cos(a), np.cos(b))
        two_pi = 2.0 * math.pi
        c_hi = np.where(np.floor(b / two_pi) * two_pi >= a, 1.0, c_hi)  # a multiple of 2 pi
        c_lo = np.where(np.floor((b - math.pi) / two_pi) * two_pi + math.pi >= a, -1.0, c_lo)
        lo, hi = self.cos_range
        return (c_lo >= lo - 1e-12) & (c_hi <= hi + 1e-12)

    def describe(self) -> str:
        """The interval and the range of cos in one phrase."""
        return (f"theta2 in [{self.theta2_min_rad:.4f}, {self.theta2_max_rad:.4f}] rad, "
                f"cos(theta2) in [{self.cos_range[0]:.4f}, {self.cos_range[1]:.4f}]: "
                f"{self.label}")


def every_configuration() -> ConfigurationCover:
    """The cover of every configuration (cos theta2 in [-1, 1])."""
    return ConfigurationCover(theta2_min_rad=-math.pi, theta2_max_rad=math.pi,
                              cos_range=(-1.0, 1.0), margin_rad=0.0,
                              label="every configuration")


def reference_cover(q_r: Any, dq_r: Any, spacing_s: float, *,
                    margin_rad: float = COVER_MARGIN_RAD) -> ConfigurationCover:
    r"""The configurations of a trial: the reference's theta2 range, widened.

    .. math::

        [\min_k\theta_{2,r}(t_k) - w,\ \max_k\theta_{2,r}(t_k) + w], \qquad
        w = \text{margin} + \tfrac{1}{2}\,\text{spacing}\,\max_k|\dot\theta_{2,r}(t_k)| ,

    the second term the reference's motion between its grid points (half the spacing at the
    sampled largest rate). The interval contains every configuration of a trial whose theta2
    tracking error stays below ``margin_rad`` at every time: that is what the frozen-loop
    condition needs of its configurations (module docstring, "What is covered").

    Parameters
    ----------
    q_r, dq_r : array_like, shape (K, 2)
        The reference and its rate on a uniform grid (the trial's half-step grid, so that the
        RK4 stages are grid points), rad and rad/s.
    spacing_s : float
        The grid's spacing, s.
    margin_rad : float
        Room for the tracking error, rad.

    Returns
    -------
    ConfigurationCover

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> q = np.stack([t, -1.0 - 0.5 * t], axis=1)
    >>> c = reference_cover(q, np.gradient(q, t, axis=0), 0.1, margin_rad=0.1)
    >>> round(c.theta2_min_rad, 3), round(c.theta2_max_rad, 3)
    (-1.625, -0.875)
    """
    q = np.asarray(q_r, dtype=float)
    dq = np.asarray(dq_r, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2 or q.shape[0] < 1 or dq.shape != q.shape:
        raise InputError(f"q_r has shape {q.shape} and dq_r {dq.shape}; expected the same "
                         "(K, 2) shape of a two-link arm's reference.")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        raise InputError("q_r or dq_r is not finite; expected a reference of finite values.")
    h = check_scalar("spacing_s", spacing_s, positive=True)
    m = check_scalar("margin_rad", margin_rad, nonnegative=True)
    between = 0.5 * h * float(np.max(np.abs(dq[:, 1])))
    lo = float(np.min(q[:, 1])) - m - between
    hi = float(np.max(q[:, 1])) + m + between
    if hi - lo >= 2.0 * math.pi:
        return every_configuration()
    return ConfigurationCover(
        theta2_min_rad=lo, theta2_max_rad=hi, cos_range=_cos_range(lo, hi), margin_rad=m,
        label=(f"the trial's reference {m:g} rad wider on each side (and "
               f"{between:.2g} rad for its motion between grid points): every configuration "
               f"of a trial whose theta2 tracking error stays below {m:g} rad"))


# --------------------------------------------------------------------------------------------
# Cells of (frequency, rho): the e-output mode loop and a bound of its variation
# --------------------------------------------------------------------------------------------


class _Loop:
    """The e-output mode loop ``A(rho) = A0 + rho A1``, balanced (H(z) is unchanged)."""

    def __init__(self, Kp: float, Kd: float, observer_gain: float | None, h: float) -> None:
        A0, A1, B0, B1 = _mode_matrices(float(Kp), float(Kd),
                                        None if observer_gain is None else float(observer_gain))
        n = A0.shape[0]
        C = np.zeros(n)
        C[0] = 1.0
        _, (scale, _) = matrix_balance(np.abs(A0) + np.abs(A1), permute=False, separate=True)
        self.A0 = (A0 * scale[None, :]) / scale[:, None]
        self.A1 = (A1 * scale[None, :]) / scale[:, None]
        self.B0, self.B1, self.C = B0 / scale, B1 / scale, C * scale
        self.h = h

    def stable(self, rho: float) -> bool:
        Phi, _ = rk4_discretise(self.A0 + rho * self.A1, self.B0 + rho * self.B1, self.h)
        return bool(np.max(np.abs(np.linalg.eigvals(Phi))) < 1.0 - 1e-12)

    def cells(self, w: np.ndarray, dw: np.ndarray, r: np.ndarray, dr: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per cell: P at the centre, a proven bound of |P - P_c| on the cell (inf where the
        resolvent bound fails), and the parts of the bound due to frequency and to rho
        (the bound of :func:`rcopt.plant_ilc.symbol_bound`, output e)."""
        h = self.h
        n = self.A0.shape[0]
        Phi_p, Gam_p = _rk4_polynomials(r, self.A0, self.A1, self.B0, self.B1, h)
        powers = dr[:, None] ** np.arange(1, 5)[None]
        eps_phi = np.sum(_spectral_norm(Phi_p[:, 1:]) * powers, axis=1)
        eps_gam = np.sum(np.linalg.norm(Gam_p[:, 1:], axis=2) * powers, axis=1)
        z = np.exp(1j * w * h)
        Rc = np.linalg.inv(z[:, None, None] * np.eye(n)[None] - Phi_p[:, 0])
        nR = _spectral_norm(Rc)
        RG = np.einsum("bij,bj->bi", Rc, Gam_p[:, 0])
        CR = np.einsum("j,bji->bi", self.C, Rc)
        Pc = RG @ self.C
        dz = 2.0 * np.sin(np.minimum(0.5 * dw * h, 0.5 * math.pi))
        eps = dz + eps_phi
        ok = eps * nR < 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            nRG = (np.linalg.norm(RG, axis=1) + nR * eps_gam) / (1.0 - eps * nR)
            nCR = np.linalg.norm(CR, axis=1)
            dP = nCR * (eps * nRG + eps_gam)
        dP = np.where(ok, dP * (1.0 + 1e-12) + 1e-300, np.inf)
        return Pc, dP, nCR * dz * nRG, nCR * (eps_phi * nRG + eps_gam)


def _pmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of two polynomials in (z, t) given as coefficient arrays [power of z, of t]."""
    out = np.zeros((a.shape[0] + b.shape[0] - 1, a.shape[1] + b.shape[1] - 1))
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if a[i, j] != 0.0:
                out[i : i + b.shape[0], j : j + b.shape[1]] += a[i, j] * b
    return out


def _padd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros((max(a.shape[0], b.shape[0]), max(a.shape[1], b.shape[1])))
    out[: a.shape[0], : a.shape[1]] += a
    out[: b.shape[0], : b.shape[1]] += b
    return out


def _pdet(m: list[list[np.ndarray]]) -> np.ndarray:
    """Determinant of a small matrix of polynomials (Laplace expansion along the first row)."""
    if len(m) == 1:
        return m[0][0]
    out = np.zeros((1, 1))
    for j in range(len(m)):
        minor = [row[:j] + row[j + 1 :] for row in m[1:]]
        term = _pmul(m[0][j], _pdet(minor))
        out = _padd(out, term if j % 2 == 0 else -term)
    return out


class _Mismatch:
    r""":math:`\Delta_\rho(z) = P_\rho(z)/P_1(z)` from exact polynomials in (z, rho).

    :math:`P_\rho = n_\rho(z)/a_\rho(z)` with :math:`a_\rho = \det(zI - \Phi_\rho)` and
    :math:`n_\rho = c\,\mathrm{adj}(zI - \Phi_\rho)\Gamma_\rho`, polynomials in z and
    :math:`t = \rho - \rho_0` (RK4: :math:`\Phi`, :math:`\Gamma` of degree 4 in rho), so
    :math:`\Delta = n_\rho a_1/(a_\rho n_1)`. On a cell the Taylor expansion of a polynomial
    about the centre is finite, so :math:`|F(z, \rho) - F(z_c, \rho_c)| \le
    \sum_{(k, m) \ne 0} |F_{km}|\,d_z^k d_\rho^m` exactly (:math:`F_{km}` the Taylor
    coefficients at the centre, :math:`|z - z_c| \le d_z`). Unlike a resolvent norm bound this
    keeps the cancellations inside :math:`c(zI - \Phi)^{-1}\Gamma` (a loop of relative degree
    two: :math:`|P| \sim h^2` at high frequency while :math:`\lVert\Gamma\rVert \sim h`).
    """

    def __init__(self, loop: _Loop, rho0: float) -> None:
        h, self.rho0 = loop.h, float(rho0)
        self._h = h
        Phi, Gam = _rk4_polynomials(np.array([self.rho0]), loop.A0, loop.A1, loop.B0,
                                    loop.B1, h)
        Phi, Gam = Phi[0], Gam[0]  # (5, n, n), (5, n): coefficients in t = rho - rho0
        n = Phi.shape[1]
        M = [[np.zeros((2, 5)) for _ in range(n)] for _ in range(n)]
        for i in range(n):
            for j in range(n):
                M[i][j][0] = -Phi[:, i, j]
            M[i][i][1, 0] += 1.0
        self.a = _pdet(M)
        num = np.zeros((1, 1))
        for i in np.flatnonzero(loop.C):
            for j in range(n):  # adj(M)[i, j] = (-1)^(i+j) det(M without row j and column i)
                minor = [row[:i] + row[i + 1 :] for k, row in enumerate(M) if k != j]
                cof = _pdet(minor) * ((-1) ** (i + j) * loop.C[i])
                num = _padd(num, _pmul(cof, Gam[:, j][None, :]))
        self.n = num
        t1 = 1.0 - self.rho0  # the model: rho = 1
        self.a1 = self.a @ t1 ** np.arange(self.a.shape[1])
        self.n1 = self.n @ t1 ** np.arange(self.n.shape[1])

    @staticmethod
    def _shift(c: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Taylor coefficients about x0 (per cell, (b,)) of a polynomial with coefficients c
        (..., K) in x: shape (b, ..., K)."""
        K = c.shape[-1]
        k = np.arange(K)
        binom = np.array([[math.comb(int(q), int(p)) if q >= p else 0 for q in k] for p in k],
                         dtype=float)
        expo = np.clip(k[None, :] - k[:, None], 0, None)
        B = binom[None] * np.where(k[None, :] >= k[:, None], 1.0, 0.0)[None] \
            * x0[:, None, None] ** expo[None]  # (b, p, q)
        return np.einsum("bpq,...q->b...p", B, c)

    def _taylor2(self, c: np.ndarray, z: np.ndarray, t: np.ndarray) -> np.ndarray:
        ct = self._shift(c, t)  # (b, Kz, Kt): shifted in t
        kz = np.arange(c.shape[0])
        binom = np.array([[math.comb(int(q), int(p)) if q >= p else 0 for q in kz]
                          for p in kz], dtype=float)
        expo = np.clip(kz[None, :] - kz[:, None], 0, None)
        Bz = binom[None] * z[:, None, None] ** expo[None]  # (b, p, q), zero below q < p
        return np.einsum("bpq,bqm->bpm", Bz, ct)

    def cells(self, w: np.ndarray, dw: np.ndarray, r: np.ndarray, dr: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per cell: Delta at the centre, a proven bound of |Delta - Delta_c| on the cell (inf
        where a denominator may vanish), and the relative parts due to frequency and rho."""
        z = np.exp(1j * w * self._h)
        dz = 2.0 * np.sin(np.minimum(0.5 * dw * self._h, 0.5 * math.pi))
        t = r - self.rho0
        out = []
        for c in (self.n, self.a):
            T = self._taylor2(c, z, t)
            pz = dz[:, None] ** np.arange(T.shape[1])[None]
            pr = dr[:, None] ** np.arange(T.shape[2])[None]
            A = np.abs(T) * pz[:, :, None] * pr[:, None, :]
            A[:, 0, 0] = 0.0
            out.append((T[:, 0, 0], A.sum(axis=(1, 2)), A[:, 1:, :].sum(axis=(1, 2)),
                        A[:, 0, 1:].sum(axis=1)))
        for c in (self.n1, self.a1):
            T = self._taylor2(c[:, None], z, np.zeros_like(t))[:, :, 0]
            A = np.abs(T) * dz[:, None] ** np.arange(T.shape[1])[None]
            A[:, 0] = 0.0
            out.append((T[:, 0], A.sum(axis=1), A.sum(axis=1), np.zeros_like(w)))
        (nc, dn, nw, nr), (ac, da, aw, ar), (n1c, dn1, n1w, _), (a1c, da1, a1w, _) = out
        num_c, den_c = nc * a1c, ac * n1c
        d_num = np.abs(nc) * da1 + np.abs(a1c) * dn + dn * da1
        d_den = np.abs(ac) * dn1 + np.abs(n1c) * da + da * dn1
        with np.errstate(divide="ignore", invalid="ignore"):
            Dc = num_c / den_c
            dD = (d_num + np.abs(Dc) * d_den) / (np.abs(den_c) - d_den)
            part_w = nw / np.abs(nc) + aw / np.abs(ac) + n1w / np.abs(n1c) + a1w / np.abs(a1c)
            part_r = nr / np.abs(nc) + ar / np.abs(ac)
        ok = (np.abs(ac) > da) & (np.abs(n1c) > dn1) & (np.abs(den_c) > d_den) & np.isfinite(dD)
        dD = np.where(ok, dD * (1.0 + 1e-12) + 1e-300, np.inf)
        p1 = (np.abs(n1c), dn1, np.abs(a1c), da1)  # |P_1| = |n_1|/|a_1| with their bounds
        return Dc, dD, part_w, part_r, p1


def _initial_cells(h: float, r_lo: float, r_hi: float) -> tuple[np.ndarray, ...]:
    nyq = math.pi / h
    edges_w = np.unique(np.concatenate([[0.0], np.geomspace(0.05, nyq, 400),
                                        np.linspace(0.0, nyq, 401)]))
    n_rho = 1 if r_hi == r_lo else 8
    edges_r = np.linspace(r_lo, r_hi, n_rho + 1)
    wc, dw = 0.5 * (edges_w[1:] + edges_w[:-1]), 0.5 * (edges_w[1:] - edges_w[:-1])
    rc, dr = 0.5 * (edges_r[1:] + edges_r[:-1]), 0.5 * (edges_r[1:] - edges_r[:-1])
    W, R = np.meshgrid(np.arange(wc.size), np.arange(rc.size), indexing="ij")
    return wc[W.ravel()], dw[W.ravel()], rc[R.ravel()], dr[R.ravel()]


def _branch_and_bound(
    evaluate: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]],
    cells: tuple[np.ndarray, ...], tol: float, decide_at: float | None, max_cells: int,
    what: str, slack: float = 0.0,
) -> tuple[float, float, float, float, bool, int]:
    """Refine cells until every cell's upper bound is within ``tol`` of the best centre value
    (or, with ``decide_at`` and ``slack`` > 0, within ``slack (decide_at - best)`` of it).

    ``evaluate(w, dw, r, dr) -> (value, upper, split_rho)``. Returns (upper, lower, omega at
    lower, rho at lower, refined, cells evaluated).
    """
    w, dw, r, dr = cells
    best = (-math.inf, 0.0, float(r[0]))
    settled, refined, total = -math.inf, True, 0
    while w.size:
        total += w.size
        if total > max_cells:
            raise InputError(f"{what}: accuracy = {tol:g} not reached within max_cells = "
                             f"{max_cells} (best so far {best[0]:.6g}); expected a coarser "
                             "accuracy or a larger budget.")
        value, upper, split_r = evaluate(w, dw, r, dr)
        i = int(np.argmax(value))
        if value[i] > best[0]:
            best = (float(value[i]), float(w[i]), float(r[i]))
        gap = tol if decide_at is None else max(tol, slack * (decide_at - best[0]))
        done = upper <= best[0] + gap
        if np.any(done):
            settled = max(settled, float(np.max(upper[done])))
        keep = ~done
        if not np.any(keep):
            break
        if decide_at is not None and best[0] >= decide_at:
            settled = max(settled, float(np.max(upper[keep])))
            refined = False
            break
        cw, cdw, cr, cdr, sr = w[keep], dw[keep], r[keep], dr[keep], split_r[keep] & (dr[keep] > 0)
        hw, hr = 0.5 * cdw, 0.5 * cdr
        w = np.concatenate([np.where(sr, cw, cw - hw), np.where(sr, cw, cw + hw)])
        dw = np.concatenate([np.where(sr, cdw, hw)] * 2)
        r = np.concatenate([np.where(sr, cr - hr, cr), np.where(sr, cr + hr, cr)])
        dr = np.concatenate([np.where(sr, hr, cdr)] * 2)
    return max(settled, best[0]), best[0], best[1], best[2], refined, total


# --------------------------------------------------------------------------------------------
# The bounds
# --------------------------------------------------------------------------------------------


def _gain(p: np.ndarray, scale: float, floor: float | None) -> np.ndarray:
    """The model's learning gain kappa_omega from p = |P_1|^2 (module docstring)."""
    return scale * p if floor is None else scale * p / (p + floor)


def relative_symbol(
    omega_rad_s: Any, rho: float, *, kappa_scale: float, kappa_floor: float | None,
    Kp: float, Kd: float, observer_gain: float | None, sample_time_s: float,
) -> np.ndarray:
    r"""The share of the model's per-frequency contraction the plant loses (sampled), shape (F,):

    .. math::

        \sigma_\rho(\omega) = 1 - \frac{1 - |1 - \kappa_\omega\Delta_\rho|^2}
        {1 - |1 - \kappa_\omega|^2}
        = 1 - \frac{2\,\mathrm{Re}\,\Delta_\rho - \kappa_\omega|\Delta_\rho|^2}
        {2 - \kappa_\omega},

    :math:`\Delta_\rho = P_\rho/P_1`, :math:`\kappa_\omega` = ``kappa_scale p`` or
    ``kappa_scale p / (p + kappa_floor)``, :math:`p = |P_1|^2` (module docstring).

    Examples
    --------
    >>> s = relative_symbol([1.0, 100.0, 3000.0], 1.0, kappa_scale=0.5, kappa_floor=1e-12,
    ...                     Kp=100, Kd=20, observer_gain=40, sample_time_s=1e-3)
    >>> np.allclose(s, 0.0)
    True
    """
    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    loop = _Loop(Kp, Kd, observer_gain, h)
    zeros = np.zeros_like(w)
    P, _, _, _ = loop.cells(w, zeros, np.full_like(w, float(rho)), zeros)
    P1, _, _, _ = loop.cells(w, zeros, np.ones_like(w), zeros)
    D = P / P1
    k = _gain(np.abs(P1) ** 2, float(kappa_scale), kappa_floor)
    return 1.0 - (2.0 * D.real - k * np.abs(D) ** 2) / (2.0 - k)


@dataclass(frozen=True, kw_only=True)
class GainBound:
    """A proven upper bound of :math:`\\sup_\\omega |P_1(e^{j\\omega h})|`, the model's mode
    loop from :math:`w = M_n^{-1}u_l` to e, rad per rad/s^2."""

    upper: float
    """The proven bound."""
    lower: float
    """The largest value attained at a cell centre."""
    omega_rad_s: float
    """Where ``lower`` is attained."""
    n_cells: int
    """Cells evaluated."""


def model_gain_bound(*, Kp: float, Kd: float, observer_gain: float | None,
                     sample_time_s: float, accuracy: float = 1e-4,
                     max_cells: int = 1_000_000) -> GainBound:
    r"""Prove :math:`\sup_\omega|P_1|` of the nominal mode loop (relative ``accuracy``).

    Examples
    --------
    >>> b = model_gain_bound(Kp=100, Kd=20, observer_gain=40, sample_time_s=1e-3)
    >>> bool(b.lower <= b.upper <= 1.0001 * b.lower), round(b.lower * 100, 3)
    (True, 1.0)
    """
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    tol = check_scalar("accuracy", accuracy, positive=True)
    loop = _Loop(Kp, Kd, observer_gain, h)
    if not loop.stable(1.0):
        raise InputError(f"the nominal sampled loop (Kp = {Kp}, Kd = {Kd}, observer gain = "
                         f"{observer_gain}, h = {h:g} s) is not stable; expected a stable loop.")
    scale = 1.0 / float(Kp)  # the DC gain sets the scale of the absolute tolerance

    def evaluate(w, dw, r, dr):
        P, dP, _, _ = loop.cells(w, dw, r, dr)
        return np.abs(P), np.abs(P) + dP, np.zeros(w.size, dtype=bool)

    up, lo, wb, _, _, total = _branch_and_bound(
        evaluate, _initial_cells(h, 1.0, 1.0), tol * scale, None, max_cells, "model_gain_bound")
    return GainBound(upper=up, lower=lo, omega_rad_s=wb, n_cells=total)


@dataclass(frozen=True, kw_only=True)
class RelativeSymbolBound:
    r"""A proven upper bound of :math:`\sup\sigma_\rho(\omega)` (:func:`relative_symbol`) over
    :math:`|z| = 1` and a rho range."""

    upper: float
    """The proven upper bound (to floating-point rounding)."""
    lower: float
    """The largest value attained at a cell centre: the supremum lies in [lower, upper]."""
    accuracy: float
    """The requested ``upper - lower``."""
    omega_rad_s: float
    """Where ``lower`` is attained, rad/s."""
    rho: float
    """Where ``lower`` is attained."""
    rho_min: float
    """The rho range covered, lower end."""
    rho_max: float
    """The rho range covered, upper end."""
    gain_at_worst: float
    r"""The model's learning gain :math:`\kappa_\omega` where ``lower`` is attained."""
    growth_per_trial: float | None
    r"""Where ``lower`` > 1: :math:`|1 - \kappa_\omega\Delta_\rho|` there, the growth per
    trial of that mode's error at that frequency (long horizon); None otherwise."""
    stable: bool
    r""":math:`\Phi_\rho` Schur stable for every rho of the range, :math:`P_1` without a zero on
    the unit circle and :math:`\kappa_\omega < 2` everywhere (proven by the cells)."""
    refined: bool
    """``upper - lower <= accuracy`` reached."""
    n_cells: int
    """Cells evaluated."""
    elapsed_s: float
    """Wall time, s."""


def relative_symbol_bound(
    *, Kp: float, Kd: float, observer_gain: float | None, sample_time_s: float,
    rho_min: float, rho_max: float, kappa_scale: float, kappa_floor: float | None = None,
    accuracy: float = 1e-4, decide_at: float | None = None, slack: float = 0.0,
    max_cells: int = 4_000_000,
) -> RelativeSymbolBound:
    r"""Prove an upper bound of :math:`\sup_{\omega,\rho}\sigma_\rho(\omega)`
    (:func:`relative_symbol`).

    The quotient :math:`\Delta = P_\rho/P_1 = n_\rho a_1/(a_\rho n_1)` of exact polynomials
    in (z, rho) (:class:`_Mismatch`): per cell of (frequency, rho) each polynomial F has the
    proven variation :math:`|F - F_c| \le d_F` of its finite Taylor expansion, so with
    :math:`N = n_\rho a_1`, :math:`D = a_\rho n_1` (:math:`d_N \le |n_c|d_{a_1} + |a_{1c}|d_n
    + d_nd_{a_1}`, likewise :math:`d_D`) and :math:`|D_c| > d_D`,

    .. math::

        |\Delta - \Delta_c| \le d_\Delta = \frac{d_N + |\Delta_c|\,d_D}{|D_c| - d_D},

    and :math:`|P_1| \in [(|n_{1c}| - d_{n_1})/(|a_{1c}| + d_{a_1}), (|n_{1c}| + d_{n_1})/
    (|a_{1c}| - d_{a_1})]` gives an interval :math:`[\kappa_-, \kappa_+]` of the (increasing
    in :math:`|P_1|`) gain. With :math:`\kappa_+ < 2`, the numerator
    :math:`2\mathrm{Re}\Delta - \kappa|\Delta|^2 \ge \nu = 2(\mathrm{Re}\Delta_c - d_\Delta)
    - \kappa_+(|\Delta_c| + d_\Delta)^2` and the cell's bound is :math:`1 - \nu/(2 -
    \kappa_-)` for :math:`\nu \ge 0`, :math:`1 - \nu/(2 - \kappa_+)` otherwise. Cells are
    split (in frequency or in rho, whichever share is larger) until none exceeds the best
    attained value by more than ``accuracy``. A cell where :math:`a_\rho` or :math:`n_1` may
    vanish, or :math:`\kappa_+ \ge 2`, has an infinite bound: a finite result proves that
    :math:`\Phi_\rho` has no eigenvalue on the unit circle for any rho of the range (with
    stability at rho_min and rho = 1: Schur stable), that :math:`P_1` has no zero on it and
    that the model's own gain stays below 2. Frequencies in :math:`[-\pi/h, 0]` give the
    conjugate values.

    Parameters
    ----------
    Kp, Kd, observer_gain, sample_time_s
        As :func:`rcopt.plant_ilc.mode_loop`.
    rho_min, rho_max : float
        The range of rho (:func:`rcopt.plant_ilc.inertia_ratio_range`).
    kappa_scale, kappa_floor : float
        The gain :math:`\kappa_\omega` = ``kappa_scale |P_1|^2`` (gradient: beta /
        lambda_min(M_n)^2) or ``kappa_scale |P_1|^2 / (|P_1|^2 + kappa_floor)`` (norm-optimal:
        the step fraction g and (r/q) lambda_min(M_n)^2). ``kappa_scale = 0`` is the limit of
        vanishing steps, :math:`\sigma = 1 - \mathrm{Re}\,\Delta_\rho` (the end
        :math:`\beta \to 0` of a range of steps, :func:`plant_symbol_analysis`'s
        ``step_range``).
    accuracy, decide_at, max_cells
        As :func:`rcopt.plant_ilc.symbol_bound`.
    slack : float
        With ``decide_at``: a cell is settled once its bound is within
        ``max(accuracy, slack (decide_at - lower))`` of the best value attained (a verdict
        against ``decide_at`` needs no more); the bound is still proven, ``upper - lower`` may
        then exceed ``accuracy`` (``refined`` is False).

    Returns
    -------
    RelativeSymbolBound

    Examples
    --------
    >>> b = relative_symbol_bound(Kp=100, Kd=20, observer_gain=40, sample_time_s=1e-3,
    ...                           rho_min=0.9, rho_max=1.0, kappa_scale=1.0,
    ...                           kappa_floor=1e-12)
    >>> bool(b.lower <= b.upper <= b.lower + 1e-4 and b.upper < 1), b.stable
    (True, True)
    """
    t0 = time.perf_counter()
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    tol = check_scalar("accuracy", accuracy, positive=True)
    k_scale = check_scalar("kappa_scale", kappa_scale, nonnegative=True)
    k_floor = None if kappa_floor is None else check_scalar("kappa_floor", kappa_floor,
                                                            positive=True)
    r_lo = check_scalar("rho_min", rho_min, positive=True)
    r_hi = check_scalar("rho_max", rho_max, positive=True)
    if r_hi < r_lo:
        raise InputError(f"rho_max = {r_hi!r} < rho_min = {r_lo!r}; expected a range.")
    loop = _Loop(Kp, Kd, observer_gain, h)
    stable = loop.stable(r_lo) and loop.stable(1.0)
    mis = _Mismatch(loop, 0.5 * (r_lo + r_hi))

    def evaluate(w, dw, r, dr):
        D, dD, pw, pr, (n1, dn1, a1, da1) = mis.cells(w, dw, r, dr)
        with np.errstate(divide="ignore", invalid="ignore"):
            p_c = (n1 / a1) ** 2
            p_lo = (np.maximum(n1 - dn1, 0.0) / (a1 + da1)) ** 2
            p_hi = (n1 + dn1) ** 2 / np.maximum(a1 - da1, 0.0) ** 2
        k_c, k_lo, k_hi = (_gain(p, k_scale, k_floor) for p in (p_c, p_lo, p_hi))
        aD = np.abs(D)
        with np.errstate(divide="ignore", invalid="ignore"):
            value = 1.0 - (2.0 * D.real - k_c * aD**2) / (2.0 - k_c)
        # where the model's own gain is >= 2 the model itself does not converge: sigma is
        # unbounded there, which settles the verdict (no refinement can lower it)
        value = np.where(k_c >= 2.0, np.inf, value)
        nu = 2.0 * (D.real - dD) - k_hi * (aD + dD) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            upper = 1.0 - nu / np.where(nu >= 0.0, 2.0 - k_lo, 2.0 - k_hi)
        ok = np.isfinite(dD) & (k_hi < 2.0) & np.isfinite(upper) & (a1 > da1)
        upper = np.where(ok, upper + ROUNDING * (1.0 + np.abs(upper)), np.inf)
        return value, upper, pr > pw

    up, lo, wb, rb, refined, total = _branch_and_bound(
        evaluate, _initial_cells(h, r_lo, r_hi), tol, decide_at, max_cells,
        "relative_symbol_bound", slack)
    refined = refined and up - lo <= tol
    # the gain and the growth where the supremum is attained
    zeros = np.zeros(1)
    Dw, _, _, _, (n1, _, a1, _) = mis.cells(np.array([wb]), zeros, np.array([rb]), zeros)
    k_w = float(_gain((n1 / a1) ** 2, k_scale, k_floor)[0])
    growth = float(abs(1.0 - k_w * Dw[0])) if lo > 1.0 else None
    return RelativeSymbolBound(
        upper=up, lower=lo, accuracy=tol, omega_rad_s=wb, rho=rb, rho_min=r_lo, rho_max=r_hi,
        gain_at_worst=k_w, growth_per_trial=growth,
        stable=bool(stable and math.isfinite(up)), refined=refined, n_cells=total,
        elapsed_s=time.perf_counter() - t0)


@dataclass(frozen=True, kw_only=True)
class PlantSymbolAnalysis:
    """The model-based law's plant condition of a problem file (:func:`plant_symbol_analysis`)."""

    law: str
    """``"gradient"`` or ``"norm-optimal"``."""
    scope: str
    """One of :data:`rcopt.plant_ilc.SCOPES`."""
    analysed: bool
    """False when the loop or the law is outside what this covers (``reason`` says why)."""
    kappa: float
    """The largest learning gain of the frozen model (module docstring); NaN when not
    analysed."""
    kappa_how: str
    """How kappa was obtained, in words."""
    rho_range: InertiaRatioRange | None
    """The proven rho range."""
    configurations: ConfigurationCover | None = None
    """The frozen configurations covered (the rho range and the gain's range are over
    them); None when not analysed."""
    bound: RelativeSymbolBound | None
    """The proven bound of sup sigma (the larger of the gain's two ends)."""
    margin: float
    """Certified only if ``bound.upper < 1 - margin``."""
    accuracy: float
    """Requested accuracy of the bound (below the margin)."""
    holds: bool
    """sup sigma < 1 - margin, proven (long-horizon, frozen configuration)."""
    reason: str
    """The numbers behind the verdict."""
    elapsed_s: float
    """Wall time, s."""


def _gains(spec: ProblemSpec) -> tuple[dict[str, Any] | None, str]:
    c, o = spec.controller, spec.observer
    if spec.n_joints != 2:
        return None, f"the arm has {spec.n_joints} joints; the rho range is for two-link arms"
    if o.enabled and o.form != "A":
        return None, ("observer B's gain Y M_n^-1(q) does not commute with M_p^-1 M_n, so the "
                      "loop does not decouple into modes; the analysis covers observer A and "
                      "no observer")
    vectors = {"[controller].Kp": c.Kp, "[controller].Kd": c.Kd}
    if o.enabled:
        vectors["[observer].gain"] = o.gain
    for key, v in vectors.items():
        if len(set(v)) != 1:
            return None, (f"{key} = {list(v)} differs between joints; the loop decouples into "
                          "the modes of M_p^-1 M_n only with the same gains on every joint")
    return {"Kp": float(c.Kp[0]), "Kd": float(c.Kd[0]),
            "observer_gain": float(o.gain[0]) if o.enabled else None}, ""


def _model_and_plants(spec: ProblemSpec, scope: str) -> tuple[tuple[np.ndarray, np.ndarray],
                                                               list[tuple[np.ndarray, np.ndarray]]]:
    r = spec.robot
    model = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    if scope == "nominal model":
        return model, [model]
    if scope == "plant of the file":
        t = spec.plant.resolved(r)
        return model, [inertia_matrices(t["masses"], t["lengths"], t["com"], t["inertias"])]
    return model, uncertainty_vertices(spec)


def _uniform(name: str, v: Any) -> float | None:
    a = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
    return float(a[0]) if a.size and np.all(a == a[0]) else None


def plant_symbol_analysis(
    spec: ProblemSpec,
    law: str,
    *,
    step_size: float | None = None,
    q_e: Any = 1.0,
    r: Any = None,
    s: Any = 0.0,
    relaxation: Any = 1.0,
    scope: str = "plant of the file",
    configurations: ConfigurationCover | None = None,
    margin: float = 1e-3,
    accuracy: float = 1e-4,
    slack: float = 0.1,
    step_range: bool = False,
) -> PlantSymbolAnalysis:
    r"""Prove the long-horizon plant condition :math:`s < 1 - \text{margin}` of a model-based law.

    Parameters
    ----------
    spec : ProblemSpec
        The problem (its controller, observer, model, plant and sample time).
    law : {"gradient", "norm-optimal"}
        The law analysed.
    step_size : float, optional
        beta of the gradient law's fixed step, (N m)^2/rad^2 (needed for ``"gradient"``).
    q_e, r, s : array_like, shape (n,)
        The norm-optimal weights (uniform over the joints, S = 0).
    relaxation : float or sequence of float
        The norm-optimal step fractions in (0, 2) (the law's own are in (0, 1]; the
        preconditioned line search of :class:`~rcopt.learning.GradientILC` is this update
        with its step as the fraction); kappa is their largest.
    scope : str
        One of :data:`rcopt.plant_ilc.SCOPES`.
    configurations : ConfigurationCover, optional
        The frozen configurations proven (the rho range and the range of
        :math:`\lambda_{\min}(M_n)` are taken over its :math:`\cos\theta_2` range); default
        :func:`every_configuration`. :func:`reference_cover` gives a trial's; whether the
        trials (of every plant of ``scope``) stay in it is the caller's to check
        (:func:`rcopt.law_comparison.plant_condition` checks the plant's first trial).
    margin, accuracy : float
        As :func:`rcopt.plant_ilc.plant_ilc_analysis` (margin > accuracy).
    slack : float
        As :func:`relative_symbol_bound`: the bound is refined to within
        ``max(accuracy, slack (1 - margin - attained))`` of the attained value.
    step_range : bool
        Prove the condition for **every** step in (0, ``step_size``] (gradient) or every step
        fraction in (0, max ``relaxation``] (norm-optimal): the condition of a line search
        whose step is clamped to that bound (:attr:`rcopt.learning.GradientILC.max_step`).
        The gain :math:`\kappa_\omega` is proportional to the step, so its range is
        :math:`[0, \kappa_{\max}]` and, sigma being monotone in it at each (omega, rho), the
        two ends bound every step between: the end :math:`\beta \to 0`
        (:math:`\sigma = 1 - \mathrm{Re}\,\Delta_\rho`) and the largest step at the
        smallest :math:`\lambda_{\min}(M_n)`. (Convexity says the same without the margin:
        at each frequency :math:`\beta \mapsto \lVert I - \beta G_pG^*\rVert_W` is
        convex, a norm of an affine function of beta in a norm that does not depend on beta,
        and 1 at beta = 0, so :math:`\lVert L(\beta)\rVert_W \le 1 - (\beta/\beta_{\max})
        (1 - \lVert L(\beta_{\max})\rVert_W)`: no step below a proven one lets the error
        grow; the end beta -> 0 adds that the plant keeps ``margin`` of the model's learning.)

    Returns
    -------
    PlantSymbolAnalysis
    """
    t0 = time.perf_counter()
    check_choice("law", law, ("gradient", "norm-optimal"))
    check_choice("scope", scope, SCOPES)
    acc = check_scalar("accuracy", accuracy, positive=True)
    marg = check_scalar("margin", margin, positive=True)
    if not marg > acc:
        raise InputError(f"margin = {marg!r} is not larger than accuracy = {acc!r}; expected a "
                         "margin above the accuracy of the bound.")
    h = spec.simulation.sample_time_s
    base = {"law": law, "scope": scope, "margin": marg, "accuracy": acc}

    def not_analysed(why: str) -> PlantSymbolAnalysis:
        return PlantSymbolAnalysis(**base, analysed=False, kappa=math.nan, kappa_how="",
                                   rho_range=None, bound=None, holds=False, reason=why,
                                   elapsed_s=time.perf_counter() - t0)

    gains, why = _gains(spec)
    if gains is None:
        return not_analysed(why)
    cover = every_configuration() if configurations is None else configurations
    model, plants = _model_and_plants(spec, scope)
    rr = inertia_ratio_range(model, plants, cos_range=cover.cos_range)
    lam_lo, lam_hi = _lambda_min_range(model, cover.cos_range)
    where_c = ("every configuration" if cover.cos_range == (-1.0, 1.0)
               else f"cos(theta2) in [{cover.cos_range[0]:.4f}, {cover.cos_range[1]:.4f}]")
    if law == "gradient":
        if step_size is None:
            raise InputError("plant_symbol_analysis(law='gradient') needs step_size (beta).")
        beta = check_scalar("step_size", step_size, positive=True)
        gb = model_gain_bound(**gains, sample_time_s=h, accuracy=acc)
        ends = [(beta / lam_lo**2, None),
                (0.0, None) if step_range else (beta / lam_hi**2, None)]
        kappa = beta * gb.upper**2 / lam_lo**2
        steps = f"every beta in (0, {beta:.6g}]" if step_range else f"beta = {beta:.6g}"
        how = (f"kappa_omega = beta |P_1|^2 / lambda_min(M_n)^2, {steps}, "
               f"lambda_min in [{lam_lo:.6g}, {lam_hi:.6g}] over {where_c}; its "
               f"largest value beta sup|P_1|^2 / lambda_min^2 <= {kappa:.6g} (the frozen "
               f"model's beta ||G||^2; sup|P_1| <= {gb.upper:.6g} proven)")
    else:
        qv, rv = _uniform("q_e", q_e), _uniform("r", r)
        if qv is None or rv is None:
            return not_analysed(f"weights q_e = {np.ravel(q_e).tolist()}, r = "
                                f"{np.ravel(r).tolist()} differ between joints; the symbol is "
                                "derived for weights that are the same on every joint")
        if np.any(np.asarray(s, dtype=float) > 0):
            return not_analysed("with S > 0 the law converges to a balance of error and input; "
                                "the error-norm condition is not its property")
        if not rv > 0:
            return not_analysed(f"r = {rv!r}: the W-norm of the analysis needs R > 0")
        gs = np.atleast_1d(np.asarray(getattr(relaxation, "fractions", relaxation),
                                      dtype=float)).ravel()
        if gs.size == 0 or not np.all((gs > 0) & (gs < 2)):
            raise InputError(f"relaxation = {relaxation!r}; expected step fractions in (0, 2) "
                             "(the law's own in (0, 1]).")
        eps = rv / qv
        ends = [(float(gs.max()), eps * lam_lo**2),
                (0.0, None) if step_range else (float(gs.min()), eps * lam_hi**2)]
        kappa = float(gs.max())
        fractions = (f"every g in (0, {gs.max():.6g}]" if step_range else
                     f"g in [{gs.min():g}, {gs.max():g}] (the step fractions used)")
        how = (f"kappa_omega = g |P_1|^2 / (|P_1|^2 + (r/q) lambda_min(M_n)^2), {fractions}, "
               f"r/q = {eps:.3g}, lambda_min in [{lam_lo:.6g}, {lam_hi:.6g}] over {where_c}")
    # sigma is monotone in kappa_omega at each (omega, rho) (its derivative has the sign of
    # |Delta|^2 - Re Delta), so the two ends of the gain's range bound every gain between
    bounds = [relative_symbol_bound(**gains, sample_time_s=h, rho_min=rr.rho_min,
                                    rho_max=rr.rho_max, kappa_scale=k, kappa_floor=f,
                                    accuracy=acc, decide_at=1.0 - marg, slack=slack)
              for k, f in dict.fromkeys(ends)]
    bound = max(bounds, key=lambda b: (b.upper, b.lower))
    stable = all(b.stable for b in bounds)
    holds = bool(stable and bound.upper < 1.0 - marg)
    # the comparison with 1 - margin follows the bound it compares (not the details after it)
    head = f"sup sigma <= {bound.upper:.6f}"
    detail = (f"(attained {bound.lower:.6f} at "
              f"{bound.omega_rad_s:.4g} rad/s, rho = {bound.rho:.4f}, gain "
              f"{bound.gain_at_worst:.3g}) over rho in [{rr.rho_min:.4f}, {rr.rho_max:.4f}] "
              f"({scope}, RK4 at h = {h:g} s; {len(bounds)} gain end(s)); {how}; frozen "
              f"configurations: {cover.describe()}")
    where = f"{head} {detail}"
    if not stable and bound.gain_at_worst >= 2.0:
        reason = (f"the model's own gain reaches 2 ({bound.gain_at_worst:.4g} at "
                  f"{bound.omega_rad_s:.3g} rad/s): at the worst configuration covered the "
                  f"frozen model itself is not monotone with this step; {where}")
    elif not stable:
        reason = (f"the sampled loop is not stable for every rho, P_1 vanishes on the unit "
                  f"circle, or the model's own gain reaches 2 on a cell; {where}")
    elif holds:
        every = (" and every step up to the bound (sigma is monotone in the gain, which is "
                 "proportional to the step: the ends, step -> 0 and the bound, cover every step "
                 "between; and by convexity of step -> ||I - step G_p G^*||_W at each frequency, "
                 "1 at step 0, the contraction at the bound carries over to every smaller step, "
                 "scaled by step / bound)" if step_range else "")
        reason = (f"{head} < 1 - margin = {1.0 - marg:g}: the plant keeps at least "
                  f"{1.0 - bound.upper:.3g} of the model's contraction at every frequency"
                  f"{every}; monotone in the W-norm for the long-horizon operator at every frozen "
                  f"configuration covered; the finite trial is not covered; {detail}")
    else:
        reason = f"{head} >= 1 - margin = {1.0 - marg:g}"
        if bound.growth_per_trial is not None:
            reason += (f": on the plant the error near {bound.omega_rad_s:.3g} rad/s grows by "
                       f"{bound.growth_per_trial:.6g} per trial (long horizon)")
        reason += f"; {detail}"
    return PlantSymbolAnalysis(**base, analysed=True, kappa=kappa, kappa_how=how, rho_range=rr,
                               configurations=cover, bound=bound, holds=holds, reason=reason,
                               elapsed_s=time.perf_counter() - t0)


def _lambda_min_range(model: tuple[np.ndarray, np.ndarray],
                      cos_range: tuple[float, float] = (-1.0, 1.0)) -> tuple[float, float]:
    """Proven [min, upper bound of max] of lambda_min(M_n(c)) over c = cos(theta2) in
    ``cos_range``.

    lambda_min is concave in c (M_n affine in c), so its minimum is at an end of the range;
    its maximum is at most the largest value on a grid plus its Lipschitz constant ||M_1||_2
    times half the spacing (Weyl's inequality). The default range gives today's grid of
    [-1, 1] exactly."""
    M0, M1 = model
    c_lo, c_hi = (float(v) for v in cos_range)
    c = np.linspace(c_lo, c_hi, 201)
    lam = np.array([eigh(M0 + ci * M1, eigvals_only=True)[0] for ci in c])
    lip = float(np.linalg.norm(M1, 2))
    return float(min(lam[0], lam[-1])), float(lam.max() + lip * 0.5 * (c[1] - c[0]))


def plant_symbol_condition(spec: ProblemSpec, law: str, **options: Any) -> LawConvergence:
    """:func:`plant_symbol_analysis` as a :class:`~rcopt.learning.LawConvergence` (status
    :data:`STATUS`, value the proven bound of sup sigma, limit ``1 - margin``), for ``rcopt
    verify``.

    ``options`` are :func:`plant_symbol_analysis`'s keywords.
    """
    a = plant_symbol_analysis(spec, law, **options)
    cond = "sup sigma < 1 - margin (relative learning symbol; frozen, long horizon)"
    scope = a.scope
    if not a.analysed or a.bound is None:
        return _result(law, cond, math.nan, 1.0 - a.margin, scope, "not analysed", a.reason,
                       details=a)
    return _result(law, cond, a.bound.upper, 1.0 - a.margin, scope, STATUS,
                   f"{a.reason}; the bound in {a.elapsed_s:.3g} s", holds=a.holds, details=a)


@dataclass(frozen=True, kw_only=True)
class ProvenStep:
    """The largest step bound the plant condition proves for every step below it
    (:func:`largest_proven_step`)."""

    law: str
    """``"gradient"`` (beta of the Euclidean direction G^T e) or ``"norm-optimal"`` (the step
    fraction along H^-1 G^T Q_e e: the preconditioned line search)."""
    step: float | None
    """The bound: the condition is proven for every step in (0, step]; (N m)^2/rad^2 per unit
    error for ``"gradient"``, dimensionless for ``"norm-optimal"``. None: no step is proven."""
    limit: float
    """Where the search started: the step at which the frozen model's own gain reaches 2
    (``"gradient"``: 2 lambda_min(M_n)^2 / sup|P_1|^2 over the cover; ``"norm-optimal"``: 2)."""
    analysis: PlantSymbolAnalysis | None
    """:func:`plant_symbol_analysis` with ``step_range`` at :attr:`step` (None without one)."""
    evaluations: int
    """Bounds of sigma computed by the search (:func:`relative_symbol_bound` calls)."""
    reason: str
    """How the bound was found, or why there is none."""
    elapsed_s: float
    """Wall time, s."""


def largest_proven_step(
    spec: ProblemSpec,
    law: str,
    *,
    q_e: Any = 1.0,
    r: Any = None,
    scope: str = "plant of the file",
    configurations: ConfigurationCover | None = None,
    margin: float = 1e-3,
    accuracy: float = 1e-4,
    slack: float = 0.1,
    rtol: float = 0.05,
    max_evaluations: int = 60,
    max_cells: int = 150_000,
) -> ProvenStep:
    r"""The largest step :math:`\beta_{\max}` for which :func:`plant_symbol_analysis` with
    ``step_range=True`` proves the plant condition for every step in :math:`(0, \beta_{\max}]`.

    The condition over (0, beta] is the larger of two bounds of sup sigma
    (:func:`plant_symbol_analysis`, ``step_range``): the end beta -> 0, the same for every
    beta and computed once, and the end beta, which alone moves. Together they are
    :math:`\sup_{0 < \beta' \le \beta}\bar\sigma(\beta')`, non-decreasing in beta, so the set
    of proven bounds is an interval and a bisection finds its end: halving down from
    :attr:`ProvenStep.limit` (the model's own gain 2, never proven) to the first proven step,
    then bisecting between the largest proven and the smallest refused step until they are
    within ``rtol`` of each other. The result is the largest step proven (not the bracket's
    middle): its analysis is recomputed and returned. Close to the limit the model's own
    contraction :math:`|1 - \kappa_\omega|` tends to 1 and a proof needs ever more cells; a
    bound that needs more than ``max_cells`` counts as refused, so the search costs a few
    seconds (a step that close to the limit would hardly learn on the model either).

    Parameters
    ----------
    spec : ProblemSpec
    law : {"gradient", "norm-optimal"}
        ``"gradient"``: the Euclidean direction, beta in (N m)^2/rad^2; ``"norm-optimal"``
        with ``q_e``, ``r`` (S = 0): the step fraction of the preconditioned direction.
    q_e, r : array_like
        The preconditioner's weights (``"norm-optimal"``).
    scope, configurations, margin, accuracy, slack
        As :func:`plant_symbol_analysis`.
    rtol : float
        Relative width of the final bracket.
    max_evaluations : int
        Most bounds of sigma computed.
    max_cells : int
        Most cells of one bound of the search (:func:`relative_symbol_bound`); more: refused.

    Returns
    -------
    ProvenStep

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> b = largest_proven_step(load_problem(problems_dir() / "painting.toml"), "gradient")
    >>> bool(0.5 * b.limit < b.step < b.limit), b.analysis.holds
    (True, True)
    """
    t0 = time.perf_counter()
    check_choice("law", law, ("gradient", "norm-optimal"))
    tol = check_scalar("rtol", rtol, positive=True)
    budget = int(check_scalar("max_evaluations", max_evaluations, integer=True, positive=True))
    marg = check_scalar("margin", margin, positive=True)
    acc = check_scalar("accuracy", accuracy, positive=True)
    opts: dict[str, Any] = {"scope": scope, "configurations": configurations, "margin": marg,
                            "accuracy": acc, "slack": slack, "step_range": True}
    if law == "norm-optimal":
        opts.update(q_e=q_e, r=r, s=0.0)
    h = spec.simulation.sample_time_s

    def none(limit: float, n: int, why: str) -> ProvenStep:
        return ProvenStep(law=law, step=None, limit=limit, analysis=None, evaluations=n,
                          reason=why, elapsed_s=time.perf_counter() - t0)

    # the ends of the gain's range that the analysis takes (the same numbers it derives)
    probe = plant_symbol_analysis(spec, law, **opts, **(
        {"step_size": 1.0} if law == "gradient" else {"relaxation": 1.0}))
    if not probe.analysed:
        return none(math.nan, 0, probe.reason)
    gains, _ = _gains(spec)
    assert gains is not None and probe.configurations is not None and probe.rho_range is not None
    rr = probe.rho_range
    model, _ = _model_and_plants(spec, scope)
    lam_lo, _ = _lambda_min_range(model, probe.configurations.cos_range)
    if law == "gradient":
        gb = model_gain_bound(**gains, sample_time_s=h, accuracy=acc)
        limit = 2.0 * lam_lo**2 / gb.upper**2

        def end(beta: float) -> tuple[float, float | None]:
            return beta / lam_lo**2, None
    else:
        qv, rv = _uniform("q_e", q_e), _uniform("r", r)
        assert qv is not None and rv is not None
        limit = 2.0

        def end(beta: float) -> tuple[float, float | None]:
            return beta, (rv / qv) * lam_lo**2

    cells = int(check_scalar("max_cells", max_cells, integer=True, positive=True))

    def proven(k: tuple[float, float | None]) -> bool:
        try:
            b = relative_symbol_bound(**gains, sample_time_s=h, rho_min=rr.rho_min,
                                      rho_max=rr.rho_max, kappa_scale=k[0], kappa_floor=k[1],
                                      accuracy=acc, decide_at=1.0 - marg, slack=slack,
                                      max_cells=cells)
        except InputError:  # not decided within max_cells: refused
            return False
        return bool(b.stable and b.upper < 1.0 - marg)

    n = 3  # the probe's two bounds and this one
    if not proven((0.0, None)):
        return none(limit, n, "no step is proven, however small: the end step -> 0 of the "
                    "condition, sup (1 - Re Delta) over frequency and rho, is not below "
                    f"1 - margin = {1.0 - marg:g} (the plant's phase or gain differs from the "
                    "model's too much for any step along the model's adjoint)")
    lo, hi, refused = 0.0, limit, False
    while n < budget and (lo == 0.0 or hi - lo > tol * lo):
        beta = 0.5 * hi if lo == 0.0 else 0.5 * (lo + hi)
        n += 1
        if proven(end(beta)):
            lo = beta
        else:
            hi, refused = beta, True
    if lo == 0.0:
        return none(limit, n, f"no step above {hi:.3g} refused and none below proven within "
                    f"{budget} bounds of sigma")
    analysis = plant_symbol_analysis(spec, law, **opts, **(
        {"step_size": lo} if law == "gradient" else {"relaxation": lo}))
    n += 2
    what = "beta" if law == "gradient" else "step fraction"
    above = (f"refused at {hi:.6g} (or not proven within {cells} cells)" if refused
             else f"the limit {hi:.6g} not tried")
    reason = (f"the largest {what} proven for every step below it: {lo:.6g} ({above}; "
              f"bisection from {limit:.6g}, where the frozen model's own gain reaches 2, to "
              f"{tol:g} relative; {n} bounds of sigma, {time.perf_counter() - t0:.3g} s)")
    if not analysis.holds:  # the same bounds as the search's: cannot happen but is checked
        return none(limit, n, f"{reason}; but its analysis does not hold: {analysis.reason}")
    return ProvenStep(law=law, step=lo, limit=limit, analysis=analysis, evaluations=n,
                      reason=reason, elapsed_s=time.perf_counter() - t0)


def gradient_max_step(spec: ProblemSpec, q_r: Any, dq_r: Any) -> tuple[float | None, str]:
    """``[ilc].max_step`` of the gradient law as :class:`~rcopt.learning.GradientILC` takes
    it: ``(max_step, note)``; for ``"auto"`` the :func:`largest_proven_step` over the trial's
    configurations (:func:`reference_cover` of the reference ``q_r``, ``dq_r`` on the
    half-step grid; every configuration for an arm without two joints, which the analysis does
    not cover), the Euclidean or the preconditioned direction as ``[ilc].preconditioner``
    says, for the plant of the file or, when the file has ``[uncertainty]``, for every plant
    of that set (so that the members of a study, each with its own ``[plant]``, run the law
    designed for the set, not one tuned to the plant drawn). Raises
    :class:`~rcopt.errors.InputError` when ``"auto"`` finds no step.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> gradient_max_step(load_problem(problems_dir() / "painting.toml"), None, None)
    (None, '')
    """
    il = spec.ilc
    if il.max_step != "auto":
        return (None if il.max_step is None else float(il.max_step)), ""
    pre = il.preconditioner == "model-inverse"
    cover = (reference_cover(q_r, dq_r, 0.5 * spec.simulation.sample_time_s)
             if spec.n_joints == 2 else None)
    # with a set of plants, the bound of every plant of it: the law is designed for the set
    # and does not follow the plant a study draws (rcopt sweep replaces [plant] per member)
    scope = "plant of the file" if spec.uncertainty is None else "uncertainty set"
    found = largest_proven_step(spec, "norm-optimal" if pre else "gradient",
                                r=il.preconditioner_weight, configurations=cover, scope=scope)
    if found.step is None:
        raise InputError(f"{spec.source}: [ilc].max_step = 'auto': no step bound is proven for "
                         f"the {scope} ({found.reason}); expected plants the condition covers, "
                         "or a number for max_step.")
    plants = "" if spec.uncertainty is None else " and every plant of [uncertainty]"
    return found.step, ("'auto': the largest step the plant condition proves over the "
                        f"trial's configurations{plants}")
