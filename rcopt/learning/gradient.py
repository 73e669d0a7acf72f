r"""The gradient learning law on the exact adjoint of the model's closed loop.

.. math::

    u_{l,i+1} = u_{l,i} + \beta\, J_q^T e_i = u_{l,i} - \beta\, G^T e_i, \qquad
    G = \frac{\partial e}{\partial u_l} = -J_q,

with :math:`e_i = q_r - q` the error measured in trial i and G the Jacobian of the model's trial
map (:class:`~rcopt.learning.TrialMap`) around trial i. :math:`G^T e_i` is one reverse sweep
through the trial (CasADi's adjoint of the RK4 step, accumulated backwards): no N x N matrix.
It is the steepest descent of :math:`\tfrac12\lVert e\rVert^2` in u_l.

**Convergence (the condition this law needs).** On the model's linearisation the error
evolves as :math:`e_{i+1} = (I - \beta G G^T)\, e_i`, whose eigenvalues are
:math:`1 - \beta\sigma_j^2` for the singular values :math:`\sigma_j` of G. So

.. math::

    \lVert e_{i+1}\rVert_2 \le \lVert e_i\rVert_2 \;\;\forall e_i
    \iff 0 < \beta < 2 / \lVert G\rVert_2^2 ,

and error components along small singular values (high frequencies: the loop is low-pass)
fall slowly, as :math:`(1 - \beta\sigma_j^2)^i`. The step size is
:math:`\beta = \phi / \hat\sigma^2` with :math:`\hat\sigma` the power-method estimate of
:math:`\lVert G\rVert_2` (:func:`~rcopt.learning.operator_norm`, one JVP and one VJP per
iteration) at the first update, and the step fraction :math:`\phi` = ``step_fraction``
(default 1): the bound holds as long as :math:`\hat\sigma^2 > (\phi/2)\,\sigma_{\max}^2`, i.e.
with the default a factor 2 of margin for the estimate, which is a lower bound. For the plant
(a different arm than the model) the condition is :math:`\lVert I - \beta G_p G^T\rVert < 1`;
its scope is the model unless checked on the plant's own trial map.

**Step rules** (``step_rule``). ``"norm"``: the fixed beta above. ``"line-search"``: steepest
descent with the exact step on the model's linearisation around trial i,

.. math::

    \beta_i = \phi\,\frac{\lVert G^T e_i\rVert^2}{\lVert G G^T e_i\rVert^2},

which needs no norm estimate and is monotone on the model's linearisation for every
0 < phi < 2 (the error is a quadratic in beta along the direction; beta = 0 is admissible), at
the cost of one JVP more per update (the parameter-optimal / steepest-descent ILC of Owens,
"Iterative Learning Control", Springer 2016, ch. 7). ``"conjugate"``: the direction
:math:`p_i = G^T e_i + \gamma_i p_{i-1}`, Polak-Ribiere+
:math:`\gamma_i = \max(0, \langle g_i, g_i - g_{i-1}\rangle/\lVert g_{i-1}\rVert^2)`, with
the exact step :math:`\beta_i = \phi\langle g_i, p_i\rangle/\lVert G p_i\rVert^2` (restart
with :math:`p_i = g_i` when p is not a descent direction): on a linear model this is CG on the
normal equations, which reaches the least-squares error in at most rank(G) updates in exact
arithmetic, against the :math:`(1 - \beta\sigma_j^2)^i` of steepest descent; each update is
still monotone on the model's linearisation (Nocedal and Wright, "Numerical Optimization",
2nd ed. 2006, §5.2). The painting loop is so ill-conditioned (the error lives on the top
~10 % of G's singular values, spread over three decades) that neither reaches the PD law's
trial-80 error in 10 trials in the Euclidean norm.

**Preconditioning** (``preconditioner``). Steepest descent of
:math:`\tfrac12\lVert e\rVert^2` in the norm :math:`\lVert v\rVert_H^2 = v^THv`,
:math:`H = G_1^TQ_eG_1 + R` of the model's linearisation :math:`G_1` around the first trial,
has the direction :math:`H^{-1}G^Te_i` (G^T e_i still the exact adjoint around trial i); H^-1
is one feed-forward sweep of the Riccati factorisation of H, computed once
(:meth:`~rcopt.learning.NormOptimalSolver.apply_inverse_hessian`). The step stays the exact
one along that direction on the model's linearisation around trial i, so each update is
still monotone there; ``"conjugate"`` then is preconditioned CG (Polak-Ribiere+ in the H inner
product, :math:`\gamma_i = \max(0, \langle g_i - g_{i-1}, z_i\rangle/\langle g_{i-1},
z_{i-1}\rangle)`, :math:`z = H^{-1}g`). With :math:`G = G_1` and a unit step the direction is
the norm-optimal step: the preconditioner moves the ill-conditioning into H, and the law
keeps what the gradient law adds, the adjoint and the exact step of the current trial.

**Step bound** (``max_step``; the plant condition of the line search). On the plant the
error of a step :math:`\beta` along the model's adjoint evolves, in the long-horizon
frozen-loop picture of :mod:`rcopt.learning.plant_symbol`, by
:math:`L(\beta) = I - \beta G_pG^*` (Euclidean) or :math:`I - \beta G_pH^{-1}G^*Q_e`
(preconditioned: the norm-optimal update with Q_e = ``preconditioner_q_e``, R =
``preconditioner_r``, S = 0 and the step as its step fraction). The line search's
:math:`\beta_i` depends on each trial's error, so no fixed map describes it; but at each
frequency :math:`\beta \mapsto \lVert L(\beta)\rVert_W` is convex (the norm of an affine
function of beta, in the W-norm of the analysis, which does not depend on beta) and equals 1
at :math:`\beta = 0`, so

.. math::

    \lVert L(\beta)\rVert_W \le 1 - \frac{\beta}{\beta_{\max}}
    \bigl(1 - \lVert L(\beta_{\max})\rVert_W\bigr), \qquad 0 < \beta \le \beta_{\max}:

a contraction proven at :math:`\beta_{\max}` holds, scaled, for every smaller step, whatever
the trial chooses. The certificate's form of it (the relative symbol, sigma < 1 - margin for
every step) takes the two ends of the gain's range, :math:`\beta \to 0` and
:math:`\beta_{\max}` (:func:`~rcopt.learning.plant_symbol.plant_symbol_analysis` with
``step_range``). ``max_step`` cuts each step to :math:`\min(\beta_i, \beta_{\max})`: still in
:math:`(0, \phi\beta_i^*]`, so still monotone on the model's linearisation, and now covered on
the plant; :func:`~rcopt.learning.plant_symbol.largest_proven_step` finds the largest
:math:`\beta_{\max}` the condition proves (``[ilc].max_step = "auto"``). The conjugate rule is
not covered: its direction :math:`p_i = z_i + \gamma_ip_{i-1}` carries the earlier trials'
errors, so its update is not a map of :math:`e_i` alone, and ``max_step`` is refused with it.

**In the problem file** (docs/problem-format.md): ``[ilc].step_rule`` is :attr:`step_rule`,
``preconditioner = "model-inverse"`` a :class:`~rcopt.learning.NormOptimalSolver` on the same
trial map with Q_e = 1 and R = ``preconditioner_weight``, ``adjoint_around = "each-trial" |
"first-trial"`` :attr:`adjoint_around`, ``max_step`` (a number or ``"auto"``)
:attr:`max_step` (:func:`rcopt.simulation.learning_law`).

**Cost of an update.** Around each trial the whole update is one compiled CasADi function
(:meth:`GradientILC._build_update`): the model's trial by a forward sweep that keeps a tape of
the step's expensive primal values (sine-cosine pairs and divisions: the partial derivatives
the adjoint and the tangent read), the reverse sweep for G^T e from that tape
(:meth:`~rcopt.learning.TrialMap.tape_graph`), for the line-search rules H^-1 g
(:meth:`InverseHessianSweep.expression`, the feed-forward recursion with e = 0, u_l = 0), the
conjugate direction and its restart, the tangent sweep for G p from the same tape, and the
slope and curvature as dot products in the graph; the tape never leaves the generated code
and nothing is reversed (the backward sweeps read their inputs in time order,
:func:`~rcopt.learning._trial_map.accumulate`). ``"norm"``: the forward and reverse sweeps
alone (the power method runs once, at the first update, on the plain products). With
``adjoint_around = "first trial"`` the products are the stored linearisation's (two LTV
sweeps), cheaper than a trial. A step that is not made of scalar operations (no tape) takes
the plain :meth:`~rcopt.learning.TrialMap.vjp_and_states` and
:meth:`~rcopt.learning.TrialMap.jvp_at_states`. Every product equals the plain
:meth:`~rcopt.learning.TrialMap.vjp`, :meth:`~rcopt.learning.TrialMap.jvp` and
:meth:`~rcopt.learning.NormOptimalSolver.apply_inverse_hessian` to round-off.
docs/learning.md measures each against the plant trial it updates.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rcopt._native import compile_and_load
from rcopt._validation import check_choice, check_scalar
from rcopt.errors import BuildError, CompilerNotFoundError, InputError
from rcopt.learning._interface import TrialData, check_signal, operating_disturbance
from rcopt.learning._operator import NormEstimate, inner, operator_norm
from rcopt.learning._trial_map import (
    SWEEP_CFLAGS,
    TrialMap,
    TrialPoint,
    accumulate,
    buffered_call,
)
from rcopt.learning.norm_optimal import NormOptimalGains, NormOptimalSolver

__all__ = ["GradientState", "GradientILC", "InverseHessianSweep", "STEP_RULES"]

#: The step rules of :class:`GradientILC`.
STEP_RULES = ("norm", "line-search", "conjugate")


class InverseHessianSweep:
    r""":math:`z = H^{-1}g`, :math:`H = G^TQ_eG + R + S` of a stored linearisation and its
    Riccati gains (:class:`~rcopt.learning.NormOptimalGains`), the preconditioner of
    :class:`GradientILC`: the value of
    :meth:`~rcopt.learning.NormOptimalSolver.apply_inverse_hessian` (to round-off) by the
    feed-forward recursion with e = 0 and u_l = 0 written for that case,

    .. math::

        v_k = B_k^T p_{k+1} + g_k, \quad p_k = A_k^T p_{k+1} + K_k^T v_k, \quad
        p_N = 0; \qquad \delta x_{k+1} = A_k\delta x_k + B_k(K_k\delta x_k - H_{uu,k}^{-1}v_k),
        \quad z_k = H_{uu,k}^{-1}v_k - K_k\delta x_k,

    (:math:`(A_k + B_kK_k)^Tp = A_k^Tp + K_k^TB_k^Tp`), and :math:`z_N = g_N/(r + s)`. The
    backward pass reads the gain tables in time order from the last step to the first
    (:func:`~rcopt.learning._trial_map.accumulate`): no table is reversed. One compiled call
    (:attr:`function`), or part of a law's own graph (:meth:`expression`).
    """

    def __init__(self, n_joints: int, nx: int, n_steps: int, *, backend: str = "auto"
                 ) -> None:
        check_choice("backend", backend, ("auto", "compiled", "vm"))
        n, N = int(n_joints), int(n_steps)
        self.n_joints, self.nx, self.n_steps = n, int(nx), N
        nx = self.nx
        p, a, b = ca.SX.sym("p_next", nx), ca.SX.sym("A", nx * nx), ca.SX.sym("B", nx * n)
        kv, hv, g = ca.SX.sym("K", n * nx), ca.SX.sym("Hinv", n * n), ca.SX.sym("g", n)
        A, B = ca.reshape(a, nx, nx), ca.reshape(b, nx, n)
        K, H = ca.reshape(kv, n, nx), ca.reshape(hv, n, n)
        v = B.T @ p + g
        back = ca.Function("inverse_hessian_backward_step", [p, a, b, kv, hv, g],
                           [A.T @ p + K.T @ v, H @ v],
                           ["p_next", "A", "B", "K", "Hinv", "g"], ["p", "Hinv_v"],
                           {"cse": True})
        dx, hvk = ca.SX.sym("dx", nx), ca.SX.sym("Hinv_v", n)
        du = K @ dx - hvk
        fwd = ca.Function("inverse_hessian_forward_step", [dx, a, b, kv, hvk],
                          [A @ dx + B @ du, -du], ["dx", "A", "B", "K", "Hinv_v"],
                          ["dx_next", "z"], {"cse": True})
        #: The backward and forward steps, for a law's graph that runs them inside its own
        #: sweeps (:meth:`rcopt.learning._trial_map.TapeGraph.vjp`, ``then``; ``jvp``, ``before``).
        self.steps = (back, fwd)
        self._sweeps = (accumulate("inverse_hessian_backward", back, N, reverse=True,
                                   last_only=True),
                        accumulate("inverse_hessian_forward", fwd, N, last_only=True))
        tables = self.table_symbols()
        g_in, rs = ca.MX.sym("g", n, N + 1), ca.MX.sym("r_plus_s", n)
        self.function = ca.Function(
            "inverse_hessian", [*tables, g_in, rs], [self.expression(tables, g_in, rs)],
            ["A", "B", "K", "Hinv", "g", "r_plus_s"], ["z"])
        fun = self.function
        self.backend = "vm"
        if backend != "vm":
            try:
                fun = compile_and_load(fun, SWEEP_CFLAGS, purpose="compile the preconditioner",
                                       alternative="use backend='vm'")[0]
                self.backend = "compiled"
            except (CompilerNotFoundError, BuildError):
                if backend == "compiled":
                    raise
        self._fun = fun
        self._buffers = threading.local()

    def table_symbols(self) -> list[ca.MX]:
        """Symbols of the gain tables A, B, K, Hinv (one column per step), as
        :meth:`expression` and :meth:`inputs` order them."""
        n, nx, N = self.n_joints, self.nx, self.n_steps
        return [ca.MX.sym(name, rows, N) for name, rows in
                (("A", nx * nx), ("B", nx * n), ("K", n * nx), ("Hinv", n * n))]

    def expression(self, tables: list[ca.MX], g: ca.MX, r_plus_s: ca.MX) -> ca.MX:
        """:math:`H^{-1}g` as an expression: ``tables`` of :meth:`table_symbols`, g of shape
        (n, N + 1) (one column per sample), ``r_plus_s`` (n, 1); shape (n, N + 1)."""
        N, nx = self.n_steps, self.nx
        _, hv = self._sweeps[0](ca.DM.zeros(nx), *tables, g[:, :N])
        return self.forward_expression(tables, hv, g, r_plus_s)

    def forward_expression(self, tables: list[ca.MX], hv: ca.MX, g: ca.MX, r_plus_s: ca.MX
                           ) -> ca.MX:
        """The forward half of :meth:`expression`: z from the backward pass's
        :math:`H_{uu,k}^{-1}v_k` (``hv``, shape (n, N)), shape (n, N + 1)."""
        _, z = self._sweeps[1](ca.DM.zeros(self.nx), *tables[:3], hv)
        return ca.horzcat(z, g[:, self.n_steps] / r_plus_s)

    @staticmethod
    def inputs(gains: NormOptimalGains) -> list[np.ndarray]:
        """The gains' arrays for the inputs of :meth:`table_symbols` and ``r_plus_s``."""
        return [np.ascontiguousarray(t, dtype=float) for t in
                (gains.A, gains.B, gains.K, gains.Hinv, np.add(gains.r, gains.s))]

    def apply(self, gains: NormOptimalGains, g: Any) -> np.ndarray:
        """:math:`H^{-1}g`, shape (N + 1, n_joints) (g's shape)."""
        N, n = self.n_steps, self.n_joints
        gv = np.asarray(g, dtype=float)
        if gv.shape != (N + 1, n):
            raise InputError(f"g has shape {gv.shape}; expected ({N + 1}, {n}).")
        local = self._buffers.__dict__
        if "entry" not in local:  # the call buffer (and work vector), once per thread
            local["entry"] = self._fun.buffer()
        buf, trigger = local["entry"]
        tables = self.inputs(gains)
        ins = [*tables[:4], np.ascontiguousarray(gv), tables[4]]
        for i, a in enumerate(ins):
            buf.set_arg(i, memoryview(a))
        z = np.empty((N + 1, n))  # C-contiguous: casadi's (n, N + 1)
        buf.set_res(0, memoryview(z))
        trigger()
        return z


@dataclass(frozen=True, kw_only=True)
class GradientState:
    """What :class:`GradientILC` carries from trial to trial."""

    u_l: np.ndarray
    """Learning input of the next trial, shape (N + 1, n_joints), N m."""
    step_size: float | None = None
    """beta, (N m)^2/rad^2 per unit error; None before the first update."""
    jacobian_norm: NormEstimate | None = None
    """The estimate of ||G||_2 that beta was set from (``step_rule = "norm"``)."""
    gradient: np.ndarray | None = None
    """G^T e of the last update, shape (N + 1, n_joints) (``step_rule = "conjugate"``)."""
    direction: np.ndarray | None = None
    """The last search direction p, u_{l,i+1} = u_{l,i} - beta p (``"conjugate"``)."""
    preconditioned: np.ndarray | None = None
    """H^-1 G^T e of the last update with a preconditioner (``"conjugate"``)."""
    preconditioner_gains: NormOptimalGains | None = None
    """The linearisation whose H = G^T Q_e G + R preconditions the steps (from the first
    update), or None."""
    predicted_decrease: float | None = None
    """||e_i||^2 - ||e_i - beta G p||^2, the decrease of the squared error the model's
    linearisation predicts for the last update, rad^2 (line-search rules)."""
    clamped: bool = False
    """The last update's step was the line search's exact step cut to
    :attr:`GradientILC.max_step`."""
    exact_step: float | None = None
    """phi times the exact step of the last update before the cut (line-search rules)."""


@dataclass(frozen=True, kw_only=True)
class GradientILC:
    r"""Gradient learning law :math:`u_{l,i+1} = u_{l,i} - \beta G^T e_i` (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> from rcopt.dynamics import planar_arm
    >>> from rcopt.simulation import ClosedLoopRollout
    >>> from rcopt.learning import TrialMap, TrialData
    >>> arm = planar_arm([5.0, 3.0], [1.0, 1.0])
    >>> r = ClosedLoopRollout(arm, arm, observer_form="A", n_steps=30, sample_time_s=1e-3,
    ...                       backend="vm")
    >>> law = GradientILC(trial_map=TrialMap(r, backend="vm"), x0=np.zeros(6),
    ...                   stages=np.zeros((30, 24)), params=np.array([100.0, 100, 20, 20, 40, 40]))
    >>> s = law.initial_state(31)
    >>> e = np.ones((31, 2)); z = 0 * e
    >>> s = law.update(s, TrialData(e=e, de=z, u_l=law.learning_input(s), tau_hat=z))
    >>> bool(s.step_size > 0), law.learning_input(s).shape
    (True, (31, 2))
    """

    trial_map: TrialMap
    """The model's trial map (its rollout: the model in closed loop with itself)."""
    x0: np.ndarray
    """Initial state (q, dq, z) of every trial, shape (nx,)."""
    stages: np.ndarray
    """The model rollout's stage table (reference; no disturbance), shape (N, 3 m)."""
    params: np.ndarray
    """Kp, Kd, observer gain, shape (3 n_joints,)."""
    step_fraction: float = 1.0
    """phi: beta = phi / ||G||^2 (``"norm"``) or phi times the exact line-search step; monotone
    on the model's linearisation for 0 < phi < 2 (default 1)."""
    step_rule: str = "norm"
    """``"norm"``: beta = phi / ||G||^2, fixed after the first update; ``"line-search"``:
    steepest descent with the exact step on the model's linearisation around each trial;
    ``"conjugate"``: conjugate directions (Polak-Ribiere+) with the exact step (module
    docstring)."""
    preconditioner: NormOptimalSolver | None = None
    """With a line-search rule: steepest descent in the norm of
    :math:`H = G_1^TQ_eG_1 + R` of the model's linearisation around trial 1, direction
    :math:`H^{-1}G^Te_i` by one Riccati feed-forward sweep (module docstring); None: the
    Euclidean norm."""
    adjoint_around: str = "each trial"
    """``"each trial"``: G^T e and G p of the model's trial map around trial i (exact
    adjoint); ``"first trial"`` (needs a preconditioner): of the stored linearisation around
    the first trial (:meth:`~rcopt.learning.NormOptimalSolver.vjp_from_gains`), cheaper than a
    trial; monotone then on that linearisation."""
    preconditioner_q_e: Any = 1.0
    """Q_e of the preconditioner, per joint, 1/rad^2."""
    preconditioner_r: Any = 1e-10
    """R of the preconditioner, per joint, 1/(N m)^2 (> 0)."""
    max_step: float | None = None
    r"""With ``step_rule = "line-search"``: each step is cut to
    :math:`\beta_i \le \beta_{\max}` (``None``: not cut, as before), in (N m)^2/rad^2 per unit
    error along G^T e, dimensionless (the norm-optimal step fraction) along H^-1 G^T e. The
    plant condition is proven for every step in :math:`(0, \beta_{\max}]` at once (module
    docstring, "Step bound"), so the cut makes the line search's plant condition provable."""
    max_step_note: str = ""
    """Where :attr:`max_step` comes from, for :meth:`describe_gains` (e.g. the largest step
    the plant condition proves)."""
    norm_iterations: int = 30
    """Most power iterations for ||G||_2."""
    use_measured_disturbance: bool = True
    """Linearise around trial i (the model driven by the trial's observer estimate tau_hat) or,
    False, around the nominal model without disturbance."""
    seed: int = 0
    """Seed of the power method's random start."""
    _n: int = field(default=0, init=False, repr=False)
    _inverse_hessian: InverseHessianSweep | None = field(default=None, init=False, repr=False,
                                                         compare=False)
    _tape: bool = field(default=False, init=False, repr=False, compare=False)
    _update_function: ca.Function | None = field(default=None, init=False, repr=False,
                                                 compare=False)
    _buffers: Any = field(default_factory=threading.local, init=False, repr=False,
                          compare=False)

    def __post_init__(self) -> None:
        phi = check_scalar("step_fraction", self.step_fraction, positive=True)
        if phi >= 2.0:
            raise InputError(
                f"step_fraction = {phi:g}; expected 0 < step_fraction < 2 (beta ||G||^2 < 2 is "
                "the monotone-convergence bound on the model)."
            )
        check_choice("step_rule", self.step_rule, STEP_RULES)
        check_choice("adjoint_around", self.adjoint_around, ("each trial", "first trial"))
        if self.max_step is not None:
            check_scalar("max_step", self.max_step, positive=True)
            if self.step_rule != "line-search":
                raise InputError(
                    f"max_step = {self.max_step!r} with step_rule = {self.step_rule!r}; expected "
                    "step_rule = 'line-search' (the 'norm' step is fixed; a 'conjugate' "
                    "direction carries the previous ones, which the step bound does not cover)."
                )
        if self.adjoint_around == "first trial" and self.preconditioner is None:
            raise InputError("adjoint_around = 'first trial' without a preconditioner; "
                             "expected a NormOptimalSolver (it stores the linearisation).")
        if self.preconditioner is not None:
            if self.step_rule == "norm":
                raise InputError("step_rule = 'norm' with a preconditioner; expected "
                                 "'line-search' or 'conjugate' (the step of a preconditioned "
                                 "direction is the exact one on the model).")
            if self.preconditioner.trial_map.n_steps != self.trial_map.n_steps:
                raise InputError(
                    f"the preconditioner's trial map has {self.preconditioner.trial_map.n_steps}"
                    f" steps; expected the law's {self.trial_map.n_steps}.")
        object.__setattr__(self, "_n", self.trial_map.n_joints)
        if self.preconditioner is not None:
            tm = self.preconditioner.trial_map
            object.__setattr__(self, "_inverse_hessian", InverseHessianSweep(
                tm.n_joints, tm.nx, tm.n_steps, backend=self.preconditioner.backend))
        # G^T e, then G p at the same point: from the tape where the step has one, the whole
        # update one compiled function
        object.__setattr__(self, "_tape", self.adjoint_around == "each trial" and (
            self.trial_map.enable_tape()))
        if self._tape:
            object.__setattr__(self, "_update_function", self._build_update())

    @property
    def n_samples(self) -> int:
        """N + 1."""
        return self.trial_map.n_steps + 1

    def initial_state(self, n_samples: int) -> GradientState:
        """u_l = 0, no step size yet."""
        if int(n_samples) != self.n_samples:
            raise InputError(
                f"n_samples = {n_samples}; expected N + 1 = {self.n_samples} of the trial map."
            )
        return GradientState(u_l=np.zeros((self.n_samples, self._n)))

    def learning_input(self, state: GradientState) -> np.ndarray:
        return np.array(state.u_l, dtype=float)

    def point(self, trial: TrialData | None) -> TrialPoint:
        """The operating point of the model's trial around ``trial``."""
        shape = (self.n_samples, self._n)
        d = operating_disturbance(trial if self.use_measured_disturbance else None, shape)
        return TrialPoint(x0=self.x0, d=d, stages=self.stages, params=self.params)

    def jacobian_norm(self, point: TrialPoint, u_l: Any) -> NormEstimate:
        """Power-method estimate of ||G||_2 at ``u_l`` (one JVP and one VJP per iteration)."""
        tm = self.trial_map
        x = tm.states(point, u_l)  # one forward sweep for every JVP of the power method
        return operator_norm(
            lambda v: tm.jvp_at_states(point, u_l, x, v), lambda w: tm.vjp(point, u_l, w),
            (self.n_samples, self._n), iterations=self.norm_iterations, seed=self.seed,
        )

    def describe_gains(self) -> str:
        """One line naming the law and its step size rule."""
        around = "trial i" if self.use_measured_disturbance else "the nominal model"
        if self.step_rule == "norm":
            rule = (f"beta = {self.step_fraction:g} / ||G||^2 (power method, at most "
                    f"{self.norm_iterations} iterations)")
        else:
            kind = "steepest descent" if self.step_rule == "line-search" else (
                "conjugate directions (Polak-Ribiere+)")
            rule = f"{kind}, {self.step_fraction:g} x the exact step on the model"
            if self.adjoint_around == "first trial":
                rule += ", adjoint of the first trial's linearisation"
            if self.preconditioner is not None:
                rule += (", preconditioned by H = G^T Q_e G + R of the first trial (R = "
                         f"{np.asarray(self.preconditioner_r, dtype=float).tolist()})")
            if self.max_step is not None:
                unit = "" if self.preconditioner is not None else " (N m)^2/rad^2"
                rule += f", each step cut to beta <= {self.max_step:.6g}{unit}" + (
                    f" ({self.max_step_note})" if self.max_step_note else "")
        return f"gradient law on the model's adjoint around {around}, {rule}"

    def update(self, state: GradientState, trial: TrialData) -> GradientState:
        """One gradient step from the measured error of the trial."""
        shape = (self.n_samples, self._n)
        e = check_signal("TrialData.e", trial.e, shape)
        pt = self.point(trial)
        if self.step_rule != "norm":
            if self._update_function is not None:
                return self._fused_update(state, pt, e)
            return self._line_search_update(state, pt, e)
        beta, est = state.step_size, state.jacobian_norm
        if beta is None:
            est = self.jacobian_norm(pt, state.u_l)
            if not est.norm > 0.0:
                raise InputError(
                    "the model's trial map has ||G|| = 0 (u_l does not reach e); expected a "
                    "closed loop in which the learning torque moves the arm."
                )
            beta = self.step_fraction / est.norm**2
        if self._update_function is not None:  # the tape's forward and reverse sweeps
            g = self._call_update(pt, state.u_l, e, [])[0]
        else:
            g = self.trial_map.vjp(pt, state.u_l, e)  # G^T e, one reverse sweep
        return GradientState(u_l=state.u_l - beta * g, step_size=beta, jacobian_norm=est)

    def _build_update(self) -> ca.Function:
        r"""The update around trial i as one CasADi function (compiled like the trial map):

        ``gradient_update_<rule>[_model_inverse](x0, held, stages, params, e[, A, B, K,
        Hinv, r_plus_s][, g_prev, z_prev, p_prev, previous]) -> (g[, z, p, slope,
        curvature])``, signals of shape (n, N + 1) (numpy (N + 1, n)): the model's trial
        with its tape, :math:`g = G^Te` by the reverse sweep, :math:`z = H^{-1}g`
        (:meth:`InverseHessianSweep.expression`), the direction p (conjugate: Polak-Ribiere+
        :math:`\gamma` from the previous g, z, p when ``previous`` = 1, restart p = z when
        :math:`\langle g, p\rangle \le 0`), :math:`Gp` by the tangent sweep and
        slope :math:`\langle g, p\rangle`, curvature :math:`\lVert Gp\rVert^2`. The tape
        and the products never leave the generated code: one call per update, each input
        passed as its numpy buffer; ``held`` is u_l over d per sample, shape (2 n, N + 1)
        (numpy (N + 1, 2 n), made by :meth:`_call_update`: built in the graph, it would be
        four copies of the trial's inputs). ``"norm"``: ``(x0, held, stages, params, e) ->
        g``."""
        tm, pre = self.trial_map, self._inverse_hessian
        N, n, nx = tm.n_steps, tm.n_joints, tm.nx
        x0 = ca.MX.sym("x0", nx)
        stages = ca.MX.sym("stages", tm._stage_width, N)
        params = ca.MX.sym("params", tm._n_params)
        e = ca.MX.sym("e", n, N + 1)
        held = ca.MX.sym("held", 2 * n, N + 1)
        ins, names = [x0, held, stages, params, e], ["x0", "held", "stages", "params", "e"]
        graph = tm.tape_graph(x0, held, stages, params)
        name = "gradient_update_" + self.step_rule.replace("-", "_")
        if self.step_rule == "norm":
            g = graph.vjp(e)  # G^T e, one reverse sweep from the tape
            return self._compiled(ca.Function(name, ins, [g], names, ["g"]))
        Gp = None
        if pre is None:
            g = z = graph.vjp(e)
        else:
            tables = pre.table_symbols()
            rs = ca.MX.sym("r_plus_s", n)
            ins += [*tables, rs]
            names += ["A", "B", "K", "Hinv", "r_plus_s"]
            name += "_model_inverse"
            back, fwd = pre.steps
            # G^T e and the backward half of H^-1 G^T e in one reverse sweep
            g, hv = graph.vjp(e, then=(back, ca.DM.zeros(nx), tables))
            if self.step_rule == "line-search":  # p = z: its forward half in the tangent's
                Gp, z_N = graph.jvp(None, before=(fwd, ca.DM.zeros(nx), [*tables[:3], hv]))
                z = ca.horzcat(z_N, g[:, N] / rs)
            else:
                z = pre.forward_expression(tables, hv, g, rs)
        p = z
        if self.step_rule == "conjugate":
            g_prev, z_prev = ca.MX.sym("g_prev", n, N + 1), ca.MX.sym("z_prev", n, N + 1)
            p_prev, previous = ca.MX.sym("p_prev", n, N + 1), ca.MX.sym("previous")
            ins += [g_prev, z_prev, p_prev, previous]
            names += ["g_prev", "z_prev", "p_prev", "previous"]
            gamma = ca.if_else(previous, ca.fmax(
                0.0, ca.dot(g - g_prev, z) / ca.dot(g_prev, z_prev)), 0.0)
            conj = z + gamma * p_prev
            p = ca.if_else(ca.dot(g, conj) > 0.0, conj, z)  # not a descent direction: restart
        if Gp is None:
            Gp = graph.jvp(p)  # G p, the tangent sweep from the same tape
        return self._compiled(ca.Function(
            name, ins, [g, z, p, ca.dot(g, p), ca.dot(Gp, Gp)], names,
            ["g", "z", "p", "slope", "curvature"]))

    def _compiled(self, fun: ca.Function) -> ca.Function:
        if self.trial_map.backend != "compiled":
            return fun
        return compile_and_load(fun, SWEEP_CFLAGS, purpose="compile the gradient update",
                                alternative="use backend='vm'")[0]

    def _call_update(self, pt: TrialPoint, u: np.ndarray, e: np.ndarray,
                     extra: list[np.ndarray]) -> list[np.ndarray]:
        """One call of the update function through its buffer (made once per thread); the
        outputs as numpy arrays (signals (N + 1, n), scalars of shape (1, 1))."""
        args = [np.ascontiguousarray(a, dtype=float) for a in
                (pt.x0, np.hstack((u, pt.d)), pt.stages, pt.params, e, *extra)]
        return buffered_call(self._buffers, self._update_function, args)

    def _fused_update(self, state: GradientState, pt: TrialPoint, e: np.ndarray
                      ) -> GradientState:
        """:meth:`_line_search_update`'s update around trial i by one call of
        :meth:`_build_update`'s function."""
        u, pre = state.u_l, self.preconditioner
        gains = state.preconditioner_gains
        extra: list[np.ndarray] = []
        if pre is not None and self._inverse_hessian is not None:
            if gains is None:  # around the first trial
                gains = pre.gains(pt, u, self.preconditioner_q_e, self.preconditioner_r, 0.0)
            extra += self._inverse_hessian.inputs(gains)
        if self.step_rule == "conjugate":
            zero = np.zeros_like(u)
            previous = state.direction is not None and state.gradient is not None
            g_prev = state.gradient if previous else zero
            z_prev = state.preconditioned if state.preconditioned is not None else g_prev
            extra += [g_prev, z_prev if previous else zero,
                      state.direction if previous else zero, np.array(float(previous))]
        g, z, p, slope_, curvature_ = self._call_update(pt, u, e, extra)
        return self._step(u, g, None if pre is None else z, p, gains, float(slope_[0, 0]),
                          float(curvature_[0, 0]))

    def _step(self, u: np.ndarray, g: np.ndarray, zs: np.ndarray | None, p: np.ndarray,
              gains: NormOptimalGains | None, slope: float, curvature: float) -> GradientState:
        """The exact line-search step along ``p`` from ``slope = <G^T e, p>`` and ``curvature
        = ||G p||^2`` (``step_fraction`` of it), and the state it leaves."""
        if not curvature > 0.0 or not slope > 0.0:  # e is orthogonal to G's range: no step
            return GradientState(u_l=u, step_size=0.0, gradient=g, direction=p,
                                 preconditioned=zs, preconditioner_gains=gains,
                                 predicted_decrease=0.0)
        exact = self.step_fraction * slope / curvature
        # the step bound of the plant condition (module docstring, "Step bound")
        clamped = self.max_step is not None and exact > self.max_step
        beta = float(self.max_step) if clamped else exact
        # ||e - beta G p||^2 = ||e||^2 - 2 beta <G^T e, p> + beta^2 ||G p||^2
        decrease = 2.0 * beta * slope - beta**2 * curvature
        return GradientState(u_l=u - beta * p, step_size=beta, gradient=g, direction=p,
                             preconditioned=zs, preconditioner_gains=gains,
                             predicted_decrease=decrease, clamped=bool(clamped),
                             exact_step=exact)

    def _line_search_update(self, state: GradientState, pt: TrialPoint, e: np.ndarray
                            ) -> GradientState:
        tm, u = self.trial_map, state.u_l
        gains = state.preconditioner_gains
        if self.preconditioner is not None and gains is None:  # around the first trial
            gains = self.preconditioner.gains(pt, u, self.preconditioner_q_e,
                                              self.preconditioner_r, 0.0)
        stored = self.adjoint_around == "first trial"
        pre = self.preconditioner
        tape = x = None
        if stored and pre is not None and gains is not None:
            g = pre.vjp_from_gains(gains, e)  # G_1^T e
        elif self._tape:
            # G^T e, and the tape of the model's trial for G p at the same point
            g, tape = tm.vjp_and_tape(pt, u, e)
        else:
            g, x = tm.vjp_and_states(pt, u, e)  # G^T e and the states of the model's trial
        if self._inverse_hessian is not None and gains is not None:
            z = self._inverse_hessian.apply(gains, g)  # H^-1 G^T e
        else:
            z = g
        p = z
        if self.step_rule == "conjugate" and state.direction is not None and (
                state.gradient is not None):
            g_prev = state.gradient
            z_prev = g_prev if state.preconditioned is None else state.preconditioned
            gamma = max(0.0, inner(g - g_prev, z) / inner(g_prev, z_prev))
            p = z + gamma * state.direction
            if not inner(g, p) > 0.0:  # not a descent direction: restart
                p = z
        zs = None if self.preconditioner is None else z
        # G p: the tangent sweep from the VJP's tape (no expensive primal value again), or at the
        # states of the VJP's forward sweep
        if tape is not None:
            Gp = tm.jvp_from_tape(pt, u, tape, p)
        elif x is not None:
            Gp = tm.jvp_at_states(pt, u, x, p)
        else:
            Gp = pre.jvp_from_gains(gains, p)
        return self._step(u, g, zs, p, gains, inner(g, p), inner(Gp, Gp))
