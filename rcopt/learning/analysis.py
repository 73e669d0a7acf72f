r"""The convergence analysis beside each learning law: the condition it needs, its value, its
margin, what it covers and whether it is proven or estimated.

Every function returns a :class:`LawConvergence`; ``rcopt verify`` can show its
:meth:`~LawConvergence.summary` and store :meth:`~LawConvergence.as_dict`.

**PD law** (:func:`pd_convergence`): the analyses rcopt already has, not repeated here:
:func:`rcopt.ilc_convergence.ilc_convergence` (the nominal model's lifted operator
:math:`Q(I - S_\Delta H)`) and :func:`rcopt.plant_ilc.plant_ilc_analysis` (the proven symbol
bound for the plant of the file or the uncertainty set).

**Gradient law** (:func:`gradient_convergence`), :math:`u_{i+1} = u_i - \beta G^T e_i` with
:math:`G = \partial e/\partial u_l` of the model. On the model's linearisation
:math:`e_{i+1} = (I - \beta G G^T) e_i`, so

.. math::

    \lVert e_{i+1}\rVert \le \lVert e_i\rVert \;\forall e_i
    \iff 0 < \beta\lVert G\rVert_2^2 \le 2

(Hatonen, Owens and Moore, "Discrete-time gradient-based iterative learning control",
Proc. IEE 2004; Owens, "Iterative Learning Control: An Optimization Paradigm", Springer 2016,
ch. 7). For a plant whose Jacobian is :math:`G_p` the error evolves as
:math:`e_{i+1} = (I - \beta G_p G^T) e_i`, and expanding the square,

.. math::

    \lVert e_{i+1}\rVert^2 = \lVert e_i\rVert^2 - e_i^T\bigl(\beta(G_pG^T + G G_p^T)
    - \beta^2 G G_p^T G_p G^T\bigr) e_i ,

so the iteration is monotone for every e iff
:math:`G_pG^T + GG_p^T - \beta\, G G_p^T G_p G^T \succeq 0`, i.e. iff
:math:`\lVert I - \beta G_p G^T\rVert_2 \le 1` (for the multiplicative form
:math:`G_p = G U` this is the condition :math:`U + U^T - \beta U^T G^T G U \succeq 0` on the
range of :math:`G^T` that Owens, Hatonen and Daley, "Robust monotone gradient-based
discrete-time iterative learning control", Int. J. Robust Nonlinear Control 19 (2009) 634-661,
state for the gradient law). The norm is evaluated directly.

**Norm-optimal law** (:func:`norm_optimal_convergence`),
:math:`\Delta u = -H^{-1}G^TQ_e e`, :math:`H = G^TQ_eG + R` (S = 0). On the model the error
never grows (Amann, Owens and Rogers, IEE Proc. Control Theory Appl. 143 (1996) 217-224):
:math:`\Delta u = 0` is admissible, so :math:`\lVert e_{i+1}\rVert_{Q_e}^2 + \lVert\Delta
u\rVert_R^2 \le \lVert e_i\rVert_{Q_e}^2`, and
:math:`\lVert I - GH^{-1}G^TQ_e\rVert_{Q_e} = \max_j r/(r + q\sigma_j^2) \le 1`. With a step
fraction :math:`0 < g \le 1` (:math:`\Delta u = -gH^{-1}G^TQ_e e`) the error map is
:math:`L_g = I - gGH^{-1}G^TQ_e`; :math:`Q_e^{1/2}GH^{-1}G^TQ_e^{1/2}` is symmetric with
eigenvalues :math:`\lambda_j = q\sigma_j^2/(r + q\sigma_j^2) \in [0, 1)`, so
:math:`\lVert L_g\rVert_{Q_e} = \max_j (1 - g\lambda_j) \le 1` (each factor lies in
:math:`(1 - g, 1]`, >= 0 for g <= 1): the relaxed law is monotone on the model too. Equivalently
:math:`e_{i+1} = (1 - g)e_i + g(e_i + G\Delta u^\star)` is a convex combination of two errors
of norm <= :math:`\lVert e_i\rVert_{Q_e}`. For the plant,
:math:`e_{i+1} = L_p e_i`, :math:`L_p = I - gG_p H^{-1} G^T Q_e`, and monotone convergence in
the :math:`Q_e`-norm for every e holds iff
:math:`\lVert Q_e^{1/2} L_p Q_e^{-1/2}\rVert_2 \le 1` (the robustness question of Owens 2016,
ch. 9, for :math:`G_p = G U`; here the norm is evaluated, not bounded).

*Relaxation schedule* (:class:`~rcopt.learning.RelaxationSchedule`, a fraction :math:`g_i`
per update): the error evolves as :math:`e_{i+1} = L(g_i)\,e_i`, so the error norm never
grows iff :math:`\lVert L(g)\rVert \le 1` for every fraction g the schedule uses. On the
model that holds for each :math:`g \in (0, 1]` (above). For the plant,
:math:`g \mapsto \lVert L(g)\rVert = \lVert I - gX\rVert` (:math:`X` the weighted
:math:`G_pH^{-1}G^TQ_e`) is convex, a norm of an affine function of g: for
:math:`g = (1 - t)g_a + t g_b`, :math:`L(g) = (1 - t)L(g_a) + tL(g_b)`, so
:math:`\lVert L(g)\rVert \le \max(\lVert L(g_a)\rVert, \lVert L(g_b)\rVert)`. The two
extreme fractions of the schedule, evaluated, therefore bound every fraction between them,
and the largest of the two is the largest over the schedule's fractions (both are among them).

**Proven or estimated.** With the dense lifted matrices (small N) the norms are computed by an
SVD: "proven" up to floating point. With products only (the trial maps at N = 6 001) the power
method gives a lower bound of a norm (:func:`~rcopt.learning.operator_norm`): it can show a
condition fails but not that it holds; for the gradient step bound the estimate is made an upper
bound with a stated failure probability by the bound of Kuczynski and Wozniakowski (SIAM J.
Matrix Anal. Appl. 13 (1992) 1094-1122, their bound for the power method): after k power
iterations from a uniformly random start on an m x m positive semi-definite matrix, the
Rayleigh quotient :math:`\xi` satisfies
:math:`P(\xi < (1-\varepsilon)\lambda_{\max}) \le 0.824\sqrt m\,(1-\varepsilon)^{k - 1/2}`:
"estimated", with that probability stated.

**The plant conditions at the trial's size** (:func:`norm_optimal_plant_convergence`, and
:func:`gradient_convergence` with a ``plant`` operator): the operator
:math:`Q_e^{1/2}(I - gG_pH^{-1}G^TQ_e)Q_e^{-1/2}` (or :math:`I - \beta G_pG^T`) is applied
matrix-free, :math:`G^T` and :math:`G_p` by the model's and the plant's trial maps (a VJP and a
JVP, one sweep each) and :math:`H^{-1}` by the Riccati feed-forward sweep, and its norm is
estimated by the Lanczos method on :math:`M^TM` (:func:`_lanczos_norm`). The value is a Ritz
value, a lower bound of the norm: its status is "estimated" (never "proven"), so it never
certifies; a value above the limit is a witness that the condition fails (its Ritz vector
grows). No upper bound is proven at the trial's size. Both
operators have norm >= 1 (e(t_0) is out of the input's reach: :math:`M` is the identity on it),
so what the estimate can show is growth above 1.

**The plant condition proven for the long-horizon symbol**: :mod:`rcopt.learning.plant_symbol`
(the frozen loop of :mod:`rcopt.plant_ilc`, the relative learning symbol of the gradient and
norm-optimal laws, status "proven (long-horizon symbol)"); it is what
:func:`rcopt.law_comparison.plant_condition` reports where it covers the loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rcopt._validation import check_choice, check_scalar, check_vector
from rcopt.errors import InputError
from rcopt.learning._operator import inner, operator_norm
from rcopt.learning._trial_map import TrialMap, TrialPoint

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rcopt.learning.norm_optimal import RelaxationSchedule
    from rcopt.problem import ProblemSpec

__all__ = [
    "LawConvergence",
    "JacobianOperator",
    "power_method_upper_factor",
    "pd_convergence",
    "gradient_convergence",
    "norm_optimal_convergence",
    "norm_optimal_plant_convergence",
]

#: What a result's ``status`` can be: "proven" (for the scope stated), "proven (long-horizon
#: symbol)" (the bi-infinite operator of the frozen loop, :mod:`rcopt.learning.plant_symbol`:
#: not the finite trial, so it does not certify), "estimated", "not analysed".
STATUSES = ("proven", "proven (long-horizon symbol)", "estimated", "not analysed")

#: Largest lifted size for which :meth:`JacobianOperator.matrix` forms the dense matrix.
DENSE_MAX = 4000


@dataclass(frozen=True, kw_only=True)
class LawConvergence:
    """The convergence condition of one learning law, evaluated."""

    law: str
    """``"pd"``, ``"gradient"`` or ``"norm-optimal"``."""
    condition: str
    """The condition, e.g. ``"beta ||G||^2 <= 2"``."""
    value: float
    """Its left-hand side as computed (NaN when not analysed)."""
    limit: float
    """The bound the value must not exceed."""
    margin: float
    """``limit - value``: >= 0 where the condition holds (NaN when not analysed)."""
    holds: bool
    """Whether the condition holds (False when not analysed)."""
    scope: str
    """What it covers: ``"model's linearisation"``, ``"plant's linearisation"``, ``"plant of
    the file"``, ...; never more than what was evaluated."""
    status: str
    """``"proven"``, ``"estimated"`` or ``"not analysed"`` (:data:`STATUSES`)."""
    reason: str
    """The numbers behind it, in words."""
    details: Any = dataclasses.field(default=None, repr=False)
    """The underlying analysis where one exists (PD: the IlcAnalysis or PlantIlcAnalysis)."""

    def summary(self) -> str:
        """One line: law, scope, verdict, status and the numbers."""
        verdict = "not analysed" if self.status == "not analysed" else (
            "holds" if self.holds else "FAILS")
        return (f"{self.law} law, {self.scope}: {self.condition}: {verdict} ({self.status}): "
                f"{self.reason}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (without ``details``; non-finite numbers as None)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "details":
                continue
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            out[f.name] = v
        return out


def _result(law: str, condition: str, value: float, limit: float, scope: str, status: str,
            reason: str, holds: bool | None = None, details: Any = None) -> LawConvergence:
    check_choice("status", status, STATUSES)
    if status == "not analysed":
        return LawConvergence(law=law, condition=condition, value=math.nan, limit=limit,
                              margin=math.nan, holds=False, scope=scope, status=status,
                              reason=reason, details=details)
    ok = bool(value <= limit) if holds is None else holds
    return LawConvergence(law=law, condition=condition, value=float(value), limit=float(limit),
                          margin=float(limit - value), holds=ok, scope=scope, status=status,
                          reason=reason, details=details)


@dataclass(frozen=True, kw_only=True)
class JacobianOperator:
    """A lifted Jacobian G = de/du_l, shape (N + 1, n) -> (N + 1, n), given by products (and,
    for small N, as the dense matrix, rows and columns sample-major k n + j)."""

    apply: Callable[[np.ndarray], np.ndarray]
    """v -> G v."""
    apply_transpose: Callable[[np.ndarray], np.ndarray]
    """w -> G^T w."""
    shape: tuple[int, int]
    """(N + 1, n) of the signals."""
    dense: np.ndarray | None = None
    """The matrix, when known."""

    @classmethod
    def from_matrix(cls, G: Any, shape: tuple[int, int]) -> JacobianOperator:
        """The operator of a dense lifted matrix (rows and columns sample-major)."""
        M = np.asarray(G, dtype=float)
        size = int(shape[0]) * int(shape[1])
        if M.shape != (size, size):
            raise InputError(f"G has shape {M.shape}; expected ({size}, {size}) for signals "
                             f"of shape {tuple(shape)}.")
        return cls(apply=lambda v: (M @ np.reshape(v, -1)).reshape(shape),
                   apply_transpose=lambda w: (M.T @ np.reshape(w, -1)).reshape(shape),
                   shape=(int(shape[0]), int(shape[1])), dense=M)

    @classmethod
    def from_trial_map(cls, trial_map: TrialMap, point: TrialPoint, u_l: Any, *,
                       dense: bool = False) -> JacobianOperator:
        """G of a trial map at ``(point, u_l)`` (JVP and VJP); ``dense=True`` also forms the
        matrix (small N only)."""
        u = np.array(u_l, dtype=float)
        shape = (trial_map.n_steps + 1, trial_map.n_joints)
        return cls(apply=lambda v: trial_map.jvp(point, u, v),
                   apply_transpose=lambda w: trial_map.vjp(point, u, w), shape=shape,
                   dense=trial_map.jacobian_dense(point, u) if dense else None)

    @property
    def size(self) -> int:
        """(N + 1) n."""
        return self.shape[0] * self.shape[1]


def power_method_upper_factor(size: int, iterations: int, failure_probability: float) -> float:
    r"""The factor c >= 1 with :math:`\lambda_{\max} \le c\,\xi_k` except with probability at
    most ``failure_probability``, for the Rayleigh quotient :math:`\xi_k` of k power iterations
    from a random start on a size x size positive semi-definite matrix (module docstring):
    :math:`c = 1/(1-\varepsilon)`, :math:`0.824\sqrt{m}(1-\varepsilon)^{k-1/2} = \delta`.

    Examples
    --------
    >>> round(power_method_upper_factor(12002, 30, 1e-3), 3)
    1.472
    """
    m = int(check_scalar("size", size, integer=True, positive=True))
    k = int(check_scalar("iterations", iterations, integer=True, positive=True))
    delta = check_scalar("failure_probability", failure_probability, positive=True)
    if k < 2 or delta >= 1.0:
        return math.inf
    log_one_minus_eps = (math.log(delta) - math.log(0.824 * math.sqrt(m))) / (k - 0.5)
    return 1.0 if log_one_minus_eps >= 0.0 else math.exp(-log_one_minus_eps)


# --------------------------------------------------------------------------------------------
# PD law: the existing analyses
# --------------------------------------------------------------------------------------------


def pd_convergence(spec: ProblemSpec, *, scope: str = "plant of the file",
                   duration_s: float | None = None) -> LawConvergence:
    """The PD law's convergence, from :func:`rcopt.ilc_convergence.ilc_convergence`
    (``scope="nominal model"``) or :func:`rcopt.plant_ilc.plant_ilc_analysis` (``"plant of
    the file"``, ``"uncertainty set"``).

    Parameters
    ----------
    spec : ProblemSpec
        The problem; its ``[ilc]`` gains are analysed.
    scope : {"nominal model", "plant of the file", "uncertainty set"}
    duration_s : float, optional
        Trial duration for the lifted nominal analysis; default ``spec.duration_s``.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> r = pd_convergence(load_problem(problems_dir() / "painting.toml"))
    >>> r.holds, r.status, r.value < r.limit
    (True, 'proven', True)
    """
    check_choice("scope", scope, ("nominal model", "plant of the file", "uncertainty set"))
    if scope == "nominal model":
        from rcopt.ilc_convergence import ilc_convergence

        il = spec.ilc
        a = ilc_convergence(spec.controller.Kp, spec.controller.Kd, il.kp, il.kd,
                            sample_time_s=spec.simulation.sample_time_s,
                            duration_s=spec.duration_s if duration_s is None else duration_s,
                            Delta_s=il.Delta_s, q_filter_cutoff_hz=il.q_filter_cutoff_hz,
                            form=il.form)
        if not a.analysed:
            return _result("pd", "||Q(I - S H)||_2 < 1", math.nan, 1.0, "nominal model",
                           "not analysed", a.reason, details=a)
        worst = max(a.joints, key=lambda j: j.norm)
        proven = worst.norm_upper_bound is not None
        value = worst.norm_upper_bound if proven else worst.norm
        return _result("pd", "||Q(I - S H)||_2 < 1", float(value), 1.0, "nominal model",
                       "proven" if proven else "estimated", a.reason,
                       holds=a.convergent if not proven else bool(value < 1.0), details=a)
    from rcopt.plant_ilc import plant_ilc_analysis

    p = plant_ilc_analysis(spec, scope=scope)
    if not p.analysed or p.bound is None:
        return _result("pd", "sup |learning symbol| < 1 - margin", math.nan, 1.0 - p.margin,
                       scope, "not analysed", p.reason, details=p)
    proven = p.verdict == "monotone"
    return _result("pd", "sup |learning symbol| < 1 - margin", float(p.bound.upper),
                   1.0 - p.margin, scope, "proven" if proven else "estimated", p.reason,
                   holds=p.certified, details=p)


# --------------------------------------------------------------------------------------------
# Gradient law
# --------------------------------------------------------------------------------------------


def _norm(op_apply: Callable[[np.ndarray], np.ndarray],
          op_transpose: Callable[[np.ndarray], np.ndarray], shape: tuple[int, int],
          dense: np.ndarray | None, iterations: int, seed: int) -> tuple[float, str, int]:
    """||M||_2: exact (SVD of the dense matrix) or a power-method lower bound."""
    if dense is not None:
        return float(np.linalg.norm(dense, 2)), "SVD of the dense lifted matrix", 0
    est = operator_norm(op_apply, op_transpose, shape, iterations=iterations, rtol=1e-9,
                        seed=seed)
    return est.norm, f"power method ({est.iterations} iterations, a lower bound)", est.iterations


@dataclass(frozen=True, kw_only=True)
class _Estimate:
    norm: float
    products: int


def _lanczos_norm(apply: Callable[[np.ndarray], np.ndarray],
                  apply_transpose: Callable[[np.ndarray], np.ndarray], shape: tuple[int, int],
                  *, iterations: int, rtol: float, seed: int) -> _Estimate:
    r"""||M||_2 by the Lanczos method on :math:`M^TM` (with full reorthogonalisation), from a
    seeded random start: the largest Ritz value :math:`\theta_k` of the tridiagonal
    :math:`T_k` after k steps. The Ritz values of a symmetric operator on a Krylov subspace lie
    in its spectrum's hull, so :math:`\sqrt{\theta_k}` is a lower bound of the norm (Golub
    and Van Loan, "Matrix Computations", 4th ed. 2013, §10.1); from the same products it is
    at least the power method's Rayleigh quotient and is not stalled by the cluster of singular
    values near 1 these error maps have (the directions the input hardly reaches). At most
    ``iterations`` steps (2 products each, M and M^T); it stops when :math:`\theta` changes
    by less than ``rtol`` relatively, or exactly when the Krylov space is invariant."""
    rng = np.random.default_rng(seed)
    v = rng.standard_normal(shape)
    v /= math.sqrt(inner(v, v))
    basis: list[np.ndarray] = []
    alpha: list[float] = []
    beta: list[float] = []
    theta_prev, theta, products = 0.0, 0.0, 0
    for _ in range(int(iterations)):
        w = apply_transpose(apply(v))
        products += 2
        a = inner(v, w)
        alpha.append(a)
        basis.append(v)
        for _ in range(2):  # full reorthogonalisation, twice is enough
            for u in basis:
                w = w - inner(u, w) * u
        T = np.diag(alpha) + np.diag(beta, 1) + np.diag(beta, -1)
        theta = float(np.linalg.eigvalsh(T)[-1])
        b = math.sqrt(max(inner(w, w), 0.0))
        if abs(theta - theta_prev) <= rtol * abs(theta) or b <= 1e-14 * max(abs(theta), 1.0):
            break
        theta_prev = theta
        beta.append(b)
        v = w / b
    return _Estimate(norm=math.sqrt(max(theta, 0.0)), products=products)


def _estimated(law: str, condition: str, value: float, scope: str, how: str) -> LawConvergence:
    """A plant condition ||M||_2 <= 1 from a lower bound of the norm: "estimated", never
    "proven"; above 1 the bound is a witness that the condition fails."""
    if not math.isfinite(value):
        return _result(law, condition, math.nan, 1.0, scope, "not analysed",
                       how + "): the Lanczos iteration returned no value")
    holds = bool(value <= 1.0 + 1e-12)
    return _result(law, condition, value, 1.0, scope, "estimated",
                   how + "; a lower bound: " + ("it cannot prove the condition)" if holds else
                                                "above 1, a witness that the error grows along "
                                                "some direction)"), holds=holds)


def gradient_convergence(
    step_size: float,
    model: JacobianOperator,
    *,
    plant: JacobianOperator | None = None,
    step_rule: str = "norm",
    step_fraction: float = 1.0,
    iterations: int = 30,
    failure_probability: float = 1e-3,
    seed: int = 1,
    preconditioned: bool = False,
    adjoint_around: str = "each trial",
) -> LawConvergence:
    r"""Monotone convergence of the gradient law (module docstring).

    What is proven for each option of :class:`rcopt.learning.GradientILC`:

    - ``step_rule = "norm"``: :math:`\beta\lVert G\rVert^2 \le 2` on the model's
      linearisation, proven with the dense G, else estimated (an upper bound from the power
      method that holds except with the stated probability).
    - ``"line-search"`` / ``"conjugate"``: the step is :math:`\phi` times the minimiser of
      :math:`\lVert e - \beta G p\rVert^2`, a quadratic in :math:`\beta`, along a direction
      with :math:`\langle G^Te, p\rangle > 0` (the law restarts a conjugate direction that is
      not one), so the error of the linearisation the step is computed on never grows for
      :math:`0 < \phi < 2`: proven, whatever G is. With ``preconditioned`` the direction is
      :math:`p = H^{-1}G^Te` (or a conjugate one), a descent direction because H is positive
      definite (R > 0): the same proof. The linearisation is the model's around each trial
      (``adjoint_around = "each trial"``) or around the first trial (``"first trial"``: then
      G^T e and G p are the stored first-trial linearisation's, and only on that linearisation
      is the step proven monotone; the model around later trials is not analysed).
    - The plant (``plant``): analysed for the ``"norm"`` rule only.

    Parameters
    ----------
    step_size : float
        beta of the ``"norm"`` rule ((N m)^2/rad^2 per unit error); ignored by the line-search
        rules, whose step is the exact one on the model.
    model : JacobianOperator
        G of the model's linearisation the law steps on.
    plant : JacobianOperator, optional
        :math:`G_p` of the plant (its own trial map, or a dense matrix): then the condition
        is :math:`\lVert I - \beta G_p G^T\rVert_2 \le 1` (``"norm"`` rule only).
    step_rule : {"norm", "line-search", "conjugate"}
        As :attr:`rcopt.learning.GradientILC.step_rule`.
    step_fraction : float
        phi of the line-search rules.
    iterations, failure_probability, seed
        Power method budget (with ``plant`` and no dense matrices: the most Lanczos steps),
        the accepted failure probability of the upper bound, seed.
    preconditioned : bool
        Whether the direction is preconditioned by H = G_1^T Q_e G_1 + R (line-search rules
        only; the caller's H must be positive definite, R > 0).
    adjoint_around : {"each trial", "first trial"}
        As :attr:`rcopt.learning.GradientILC.adjoint_around`: which linearisation the steps
        are exact on, hence the scope of the result.

    Returns
    -------
    LawConvergence

    Examples
    --------
    >>> import numpy as np
    >>> G = np.diag([2.0, 1.0])
    >>> r = gradient_convergence(0.4, JacobianOperator.from_matrix(G, (2, 1)))
    >>> r.holds, round(r.value, 6), r.status
    (True, 1.6, 'proven')
    """
    check_choice("step_rule", step_rule, ("norm", "line-search", "conjugate"))
    check_choice("adjoint_around", adjoint_around, ("each trial", "first trial"))
    if step_rule == "norm" and (preconditioned or adjoint_around != "each trial"):
        raise InputError("step_rule = 'norm' with a preconditioner or adjoint_around = "
                         f"{adjoint_around!r}; expected a line-search rule (as GradientILC).")
    if step_rule != "norm":
        phi = check_scalar("step_fraction", step_fraction, positive=True)
        if plant is not None:
            return _result("gradient", "||e_(i+1)|| <= ||e_i|| on the plant", math.nan, 1.0,
                           "plant's linearisation", "not analysed",
                           "the line-search step depends on each trial's error; this "
                           "condition is analysed for the fixed-step ('norm') rule only (a line "
                           "search with a step bound, [ilc].max_step, has the long-horizon "
                           "symbol's: rcopt.law_comparison.plant_condition)")
        scope = ("model's linearisation around each trial" if adjoint_around == "each trial"
                 else "model's linearisation around the first trial")
        direction = ("H^-1 G^T e (H = G_1^T Q_e G_1 + R positive definite)" if preconditioned
                     else "G^T e")
        if step_rule == "conjugate":
            direction = f"a conjugate direction from {direction}, restarted unless descent"
        return _result("gradient", "0 < phi < 2 (exact line search on the model)", phi, 2.0,
                       scope, "proven",
                       f"phi = {phi:g}: the step is phi times the minimiser of the error along "
                       f"the direction ({direction}), a quadratic in beta; beta = 0 is "
                       "admissible"
                       + ("; later trials' linearisations are not analysed"
                          if adjoint_around == "first trial" else ""),
                       holds=bool(0.0 < phi < 2.0))
    beta = check_scalar("step_size", step_size, positive=True)
    if plant is None:
        if model.dense is not None:
            sigma = float(np.linalg.norm(model.dense, 2))
            value = beta * sigma**2
            return _result("gradient", "beta ||G||^2 <= 2", value, 2.0, "model's linearisation",
                           "proven", f"beta ||G||^2 = {value:.6g} with ||G||_2 = {sigma:.6g} "
                           "(SVD of the dense lifted matrix)")
        est = operator_norm(model.apply, model.apply_transpose, model.shape,
                            iterations=iterations, rtol=0.0, seed=seed)
        c = power_method_upper_factor(model.size, est.iterations - 1, failure_probability)
        value = beta * est.norm**2
        upper = value * c
        return _result("gradient", "beta ||G||^2 <= 2", upper, 2.0, "model's linearisation",
                       "estimated",
                       f"beta ||G||^2 >= {value:.6g} (power method, {est.iterations} "
                       f"iterations) and <= {upper:.6g} except with probability "
                       f"{failure_probability:g} (Kuczynski-Wozniakowski factor {c:.4g})")
    if plant.shape != model.shape:
        raise InputError(f"plant signals have shape {plant.shape}; expected the model's "
                         f"{model.shape}.")

    def apply(v: np.ndarray) -> np.ndarray:
        return v - beta * plant.apply(model.apply_transpose(v))

    def transpose(w: np.ndarray) -> np.ndarray:
        return w - beta * model.apply(plant.apply_transpose(w))

    dense = None
    if model.dense is not None and plant.dense is not None:
        dense = np.eye(model.size) - beta * plant.dense @ model.dense.T
    else:  # matrix-free at the trial's size (module docstring)
        est = _lanczos_norm(apply, transpose, model.shape, iterations=iterations, rtol=1e-10,
                            seed=seed)
        return _estimated("gradient", "||I - beta G_p G^T||_2 <= 1", est.norm,
                          "plant's linearisation",
                          f"||I - beta G_p G^T||_2 >= {est.norm:.9g} (Lanczos on M^T M, "
                          f"{est.products} products with M or M^T, beta = {beta:.6g}")
    norm, how, _ = _norm(apply, transpose, model.shape, dense, iterations, seed)
    status = "proven" if dense is not None else "estimated"
    holds = bool(norm <= 1.0 + 1e-12)
    reason = f"||I - beta G_p G^T||_2 = {norm:.9g} ({how})"
    if dense is None:
        reason += ("; a lower bound can refute the condition, not prove it" if norm <= 1.0
                   else "; above 1: the error grows along some direction")
    return _result("gradient", "||I - beta G_p G^T||_2 <= 1", norm, 1.0,
                   "plant's linearisation", status, reason, holds=holds)


# --------------------------------------------------------------------------------------------
# Norm-optimal law
# --------------------------------------------------------------------------------------------


def norm_optimal_convergence(
    q_e: Any,
    r: Any,
    model: JacobianOperator,
    *,
    plant: JacobianOperator | None = None,
    s: Any = None,
    relaxation: float | RelaxationSchedule | Sequence[float] = 1.0,
) -> LawConvergence:
    r"""Monotone convergence of the norm-optimal law (module docstring).

    Parameters
    ----------
    q_e, r : array_like, shape (n,)
        Weights on the error and the input change per joint (as in
        :class:`rcopt.learning.NormOptimalILC`).
    model : JacobianOperator
        G of the model's linearisation the law steps on (dense for the plant condition).
    plant : JacobianOperator, optional
        :math:`G_p` of the plant, dense: the condition is then
        :math:`\lVert Q_e^{1/2}(I - G_p H^{-1}G^TQ_e)Q_e^{-1/2}\rVert_2 \le 1`.
    s : array_like, shape (n,), optional
        Weight on the input; with s > 0 the law converges to a balance of error and input and
        the error-norm condition is not the right one (reported as not analysed).
    relaxation : float, RelaxationSchedule or sequence of float, optional
        Step fraction g in (0, 1] of the law (:attr:`rcopt.learning.NormOptimalILC.relaxation`),
        a :class:`~rcopt.learning.RelaxationSchedule` or the fractions it uses: the error map
        is :math:`I - g\,G_p H^{-1}G^TQ_e` for each. On the model the bound <= 1 holds for
        every such g (module docstring: a convex combination of e_i and the full step's error);
        for the plant the norm is evaluated at the smallest and the largest fraction, which by
        convexity in g bounds it at every fraction between them: the value is the largest
        norm over the schedule's fractions.

    Returns
    -------
    LawConvergence

    Examples
    --------
    >>> import numpy as np
    >>> G = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> r = norm_optimal_convergence([1.0], [1.0], JacobianOperator.from_matrix(G, (2, 1)))
    >>> r.holds, r.value, r.status
    (True, 1.0, 'proven')
    """
    n = model.shape[1]
    q = check_vector("q_e", np.broadcast_to(np.asarray(q_e, dtype=float), (n,)), size=n,
                     positive=True)
    rr = check_vector("r", np.broadcast_to(np.asarray(r, dtype=float), (n,)), size=n,
                      positive=True)
    if s is not None and np.any(np.asarray(s, dtype=float) > 0):
        return _result("norm-optimal", "||e_(i+1)||_Q <= ||e_i||_Q", math.nan, 1.0,
                       "model's linearisation", "not analysed",
                       "with S > 0 the law converges to a balance of error and input, not "
                       "to e = 0; its monotone quantity is the cost, not the error")
    gs = _relaxation_fractions(relaxation)
    g_text = _fractions_text(gs)
    rows = model.shape[0]
    if plant is None:
        if model.dense is None:
            return _result("norm-optimal", "||I - G H^-1 G^T Q_e||_Q <= 1", 1.0, 1.0,
                           "model's linearisation", "proven",
                           "Amann-Owens: Delta u = 0 is admissible, so the error never grows "
                           "on the model (the norm is max_j 1 - g q sigma_j^2/(r + q sigma_j^2)"
                           f" <= 1, {g_text})")
        value, how = _worst_norm(q, rr, model.dense, model.dense, rows, gs)
        return _result("norm-optimal", "||I - G H^-1 G^T Q_e||_Q <= 1", value, 1.0,
                       "model's linearisation", "proven",
                       f"||L||_Q = {value:.9g} ({how}; Amann-Owens: <= 1 always)",
                       holds=bool(value <= 1.0 + 1e-12))
    if plant.shape != model.shape:
        raise InputError(f"plant signals have shape {plant.shape}; expected the model's "
                         f"{model.shape}.")
    if model.dense is None or plant.dense is None:
        return _result("norm-optimal", "||I - G_p H^-1 G^T Q_e||_Q <= 1", math.nan, 1.0,
                       "plant's linearisation", "not analysed",
                       "the plant condition needs the dense lifted matrices (small N)")
    value, how = _worst_norm(q, rr, model.dense, plant.dense, rows, gs)
    return _result("norm-optimal", "||I - G_p H^-1 G^T Q_e||_Q <= 1", value, 1.0,
                   "plant's linearisation", "proven", f"||L_p||_Q = {value:.9g} ({how})",
                   holds=bool(value <= 1.0 + 1e-12))


def _relaxation_fractions(relaxation: Any) -> tuple[float, ...]:
    """The distinct step fractions of a number, a schedule (its ``fractions``) or a
    sequence, each checked to lie in (0, 1]."""
    raw = getattr(relaxation, "fractions", relaxation)
    values = raw if isinstance(raw, list | tuple | np.ndarray) else (raw,)
    if len(values) == 0:
        raise InputError("relaxation = []; expected a step fraction in (0, 1] or a schedule.")
    out: list[float] = []
    for v in values:
        g = check_scalar("relaxation", v, positive=True)
        if g > 1:
            raise InputError(f"relaxation = {v!r}; expected a step fraction in (0, 1].")
        if g not in out:
            out.append(g)
    return tuple(out)


def _fractions_text(gs: tuple[float, ...]) -> str:
    if len(gs) == 1:
        return f"step fraction g = {gs[0]:g}"
    return "step fractions g = " + ", ".join(f"{g:g}" for g in gs)


def _worst_norm(q: np.ndarray, r: np.ndarray, G: np.ndarray, Gp: np.ndarray, rows: int,
                gs: tuple[float, ...]) -> tuple[float, str]:
    """max over ``gs`` of ||L(g)||_Q, from the smallest and the largest g (the norm is convex
    in g: module docstring), and how it was found."""
    ends = sorted({min(gs), max(gs)})
    norms = [float(np.linalg.norm(_norm_optimal_error_map(q, r, G, Gp, rows, g), 2))
             for g in ends]
    if len(ends) == 1:
        return norms[0], f"SVD of the dense lifted matrix, {_fractions_text(gs)}"
    return max(norms), ("SVD of the dense lifted matrices at the extreme step fractions "
                        + ", ".join(f"g = {g:g}: {v:.9g}" for g, v in zip(ends, norms,
                                                                           strict=True))
                        + f"; by convexity in g the largest over {_fractions_text(gs)}")


def norm_optimal_plant_convergence(
    q_e: Any,
    r: Any,
    model: JacobianOperator,
    plant: JacobianOperator,
    inverse_hessian: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    relaxation: float | Sequence[float] = 1.0,
    iterations: int = 30,
    rtol: float = 1e-9,
    seed: int = 1,
    scope: str = "plant's linearisation",
) -> LawConvergence:
    r"""The norm-optimal law's condition on the plant,
    :math:`\lVert Q_e^{1/2}(I - g\,G_pH^{-1}G^TQ_e)Q_e^{-1/2}\rVert_2 \le 1`, at any N.

    With the dense matrices of ``model`` and ``plant`` (small N) the norm is an SVD: "proven".
    Otherwise it is applied matrix-free (module docstring, "The plant conditions at the
    trial's size") and estimated by the Lanczos method: "estimated", a lower bound.

    Parameters
    ----------
    q_e, r : array_like, shape (n,)
        The law's weights on the error and the input change per joint (S = 0).
    model : JacobianOperator
        G of the model's linearisation the law steps on.
    plant : JacobianOperator
        :math:`G_p` of the plant, linearised around the same trial.
    inverse_hessian : callable, optional
        v -> :math:`H^{-1}v`, :math:`H = G^TQ_eG + R` of the same G (the Riccati sweep,
        :meth:`rcopt.learning.NormOptimalSolver.apply_inverse_hessian`); needed without the
        dense matrices.
    relaxation : float or sequence of float
        The step fraction(s) g in (0, 1] the law uses. The norm of :math:`I - gX` is a convex
        function of g (the norm of an affine map of g), so its largest value over
        :math:`[g_{\min}, g_{\max}]` is at an end: a schedule is checked at its smallest
        and its largest g.
    iterations, rtol, seed
        Most Lanczos steps per g, the relative change of the estimate it stops at, and the
        seed of its random start.
    scope : str
        What ``model`` and ``plant`` are linearised around, for the result.

    Returns
    -------
    LawConvergence

    Examples
    --------
    >>> import numpy as np
    >>> G = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> model = JacobianOperator.from_matrix(G, (2, 1))
    >>> r = norm_optimal_plant_convergence([1.0], [1.0], model,
    ...                                    JacobianOperator.from_matrix(3 * G, (2, 1)))
    >>> round(r.value, 6), r.holds, r.status
    (1.0, True, 'proven')
    """
    n = model.shape[1]
    q = check_vector("q_e", np.broadcast_to(np.asarray(q_e, dtype=float), (n,)), size=n,
                     positive=True)
    rr = check_vector("r", np.broadcast_to(np.asarray(r, dtype=float), (n,)), size=n,
                      positive=True)
    if plant.shape != model.shape:
        raise InputError(f"plant signals have shape {plant.shape}; expected the model's "
                         f"{model.shape}.")
    gs = np.atleast_1d(np.asarray(relaxation, dtype=float)).ravel()
    if gs.size == 0 or not np.all((gs > 0) & (gs <= 1)):
        raise InputError(f"relaxation = {relaxation!r}; expected step fractions in (0, 1].")
    ends = sorted({float(gs.min()), float(gs.max())})
    cond = ("||I - G_p H^-1 G^T Q_e||_Q <= 1" if ends == [1.0]
            else "||I - g G_p H^-1 G^T Q_e||_Q <= 1")
    rows = model.shape[0]
    g_text = ", ".join(f"{g:g}" for g in ends)
    if model.dense is not None and plant.dense is not None:
        value = max(float(np.linalg.norm(_norm_optimal_error_map(q, rr, model.dense,
                                                                 plant.dense, rows, g), 2))
                    for g in ends)
        return _result("norm-optimal", cond, value, 1.0, scope, "proven",
                       f"||L_p||_Q = {value:.9g} (SVD of the dense lifted matrices; g = "
                       f"{g_text})", holds=bool(value <= 1.0 + 1e-12))
    if inverse_hessian is None:
        raise InputError("norm_optimal_plant_convergence without the dense matrices needs "
                         "inverse_hessian (v -> H^-1 v of the model's linearisation).")
    sq = np.sqrt(q)[None, :]

    def operators(g: float) -> tuple[Callable, Callable]:
        # M v = v - g Q^1/2 G_p H^-1 G^T Q^1/2 v,  M^T w = w - g Q^1/2 G H^-1 G_p^T Q^1/2 w
        def apply(v: np.ndarray) -> np.ndarray:
            return v - g * sq * plant.apply(inverse_hessian(model.apply_transpose(sq * v)))

        def transpose(w: np.ndarray) -> np.ndarray:
            return w - g * sq * model.apply(inverse_hessian(plant.apply_transpose(sq * w)))

        return apply, transpose

    value, used = -math.inf, 0
    for g in ends:
        est = _lanczos_norm(*operators(g), model.shape, iterations=iterations, rtol=rtol,
                            seed=seed)
        value, used = max(value, est.norm), used + est.products
    return _estimated("norm-optimal", cond, value, scope,
                      f"||L_p||_Q >= {value:.9g} (Lanczos on L_p^T L_p, {used} products with "
                      f"L_p or L_p^T, g = {g_text}")


def _norm_optimal_error_map(q: np.ndarray, r: np.ndarray, G: np.ndarray, Gp: np.ndarray,
                            rows: int, g: float = 1.0) -> np.ndarray:
    """Q^(1/2) (I - g G_p H^-1 G^T Q) Q^(-1/2), dense."""
    qd, rd = np.tile(q, rows), np.tile(r, rows)
    H = G.T @ (qd[:, None] * G) + np.diag(rd)
    step = Gp @ np.linalg.solve(H, G.T * qd[None, :])
    L = np.eye(G.shape[0]) - (step if g == 1 else g * step)
    sq = np.sqrt(qd)
    return sq[:, None] * L / sq[None, :]
