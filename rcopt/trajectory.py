"""Reference design: from a task's path to a joint-space reference trajectory.

A task-space path (``[path]`` in the problem file) is split into the three parts of [1],
Section 5 (approach, process, retract). Each part receives its control points (knots of the
reference spline), the tool-tip positions at those knots are taken along the path at constant
speed within the part, inverse kinematics turns them into joint waypoints, and a spline method
of :mod:`rcopt.splines` interpolates them with the arm at rest at start and end. The path side
(inverse kinematics, the timed path with its dwells, the knots) is :mod:`rcopt.path`; its
names are re-exported here. A planar arm's inverse kinematics is analytic
(:func:`ik_two_link`); a URDF arm's 3-D path with its tool orientation is solved by
:func:`rcopt.ik.path_ik`, and the same design NLP then runs on its n joints.

Placement modes:

- ``"uniform"``: all knots equally spaced in time over the whole trial (the conventional scheme
  of [1], Figures 5-6); their number is the sum of ``[trajectory].control_points``.
- ``"nonuniform"``: ``control_points[p]`` equal segments within part p, so a part's density
  follows the task's importance (Figures 3-4 of [1]).
- ``"optimized"``: IPOPT moves the knots inside their parts, starting from the better of the
  two above (:func:`design_reference`).

A dwell (``[path].dwell_s``) is a rest: its window is a knot segment of its own on which the
reference holds the waypoint (:func:`knot_layout`, :func:`interpolate_layout`).

A joint-space reference (``[joint_path]``) is used as given: a chain of rest-to-rest quintic
moves :math:`s(u) = 10u^3 - 15u^4 + 6u^5`.

Examples
--------
The quintic reference of the painting task, knots placed by the paper's nonuniform rule:

>>> from rcopt.problem import load_problem, problems_dir
>>> from rcopt.trajectory import design_reference
>>> spec = load_problem(problems_dir() / "painting.toml")
>>> ref = design_reference(spec, "quintic", placement="nonuniform")
>>> ref.solver.success, ref.solver.status, ref.limits_met
(True, 'Solve_Succeeded', True)
>>> bool(ref.objective.max_waypoint_error_m < 1e-9)
True
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import casadi as ca
import numpy as np

from rcopt._heartbeat import Heartbeat
from rcopt._interrupt import raise_if_interrupted
from rcopt._validation import check_choice, check_vector
from rcopt.arms import model_arm
from rcopt.corrections import correction_functions
from rcopt.errors import InputError, SolverError
from rcopt.ik import path_ik, path_rotations
from rcopt.path import (
    KnotLayout,
    dwell_windows,
    ik_two_link,
    knot_layout,
    knot_times,
    sample_path,
    timed_path,
)
from rcopt.problem import PLACEMENTS, SPLINE_METHODS, JointPathSpec, PathSpec, ProblemSpec
from rcopt.splines import Trajectory, interpolate, interpolate_symbolic

__all__ = [
    "Reference",
    "RestToRest",
    "ReferenceDesign",
    "ik_two_link",
    "knot_times",
    "KnotLayout",
    "knot_layout",
    "dwell_windows",
    "interpolate_layout",
    "DesignObjective",
    "SolverStats",
    "sample_path",
    "timed_path",
    "design_reference",
    "reference_for",
    "HEARTBEAT_S",
]


class Reference(Protocol):
    """A joint reference: ``ref(t, nu)`` is the ``nu``-th time derivative, shape (len(t), n)."""

    def __call__(self, t: Any, nu: int = 0) -> np.ndarray: ...  # pragma: no cover


@dataclass(frozen=True)
class RestToRest:
    r"""A chain of rest-to-rest quintic moves through joint waypoints.

    Between waypoints :math:`y_k` and :math:`y_{k+1}`, over duration :math:`d_k`,

    .. math::

        q(t) = y_k + (y_{k+1} - y_k)\, s(u), \quad s(u) = 10u^3 - 15u^4 + 6u^5,
        \quad u = (t - t_k)/d_k,

    which starts and ends each move with zero velocity and acceleration.

    Parameters
    ----------
    waypoints : array_like, shape (m, n_joints)
        Joint waypoints, rad.
    durations : array_like, shape (m - 1,)
        Duration of each move, s.
    """

    waypoints: np.ndarray
    durations: np.ndarray

    def __post_init__(self) -> None:
        y = np.asarray(self.waypoints, dtype=float)
        if y.ndim != 2 or y.shape[0] < 2 or not np.all(np.isfinite(y)):
            raise InputError(
                f"waypoints has shape {y.shape}; expected (m >= 2, n_joints) finite values."
            )
        d = check_vector("durations", self.durations, size=y.shape[0] - 1, positive=True)
        object.__setattr__(self, "waypoints", y)
        object.__setattr__(self, "durations", d)

    @property
    def knots(self) -> np.ndarray:
        """Start time of each move and the end time, s, shape (m,)."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def method(self) -> str:
        """Name of the profile."""
        return "rest_to_rest"

    def __call__(self, t: Any, nu: int = 0) -> np.ndarray:
        """Evaluate the ``nu``-th derivative (0 <= nu <= 5) at times ``t``, shape (len(t), n)."""
        if nu not in range(6):
            raise InputError(f"nu = {nu!r}; expected a derivative order 0..5.")
        t = np.atleast_1d(np.asarray(t, dtype=float))
        knots = self.knots
        k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(self.durations) - 1)
        d = self.durations[k]
        u = np.clip((t - knots[k]) / d, 0.0, 1.0)
        # d^nu s / du^nu of s = 10u^3 - 15u^4 + 6u^5
        coeffs = np.array([0, 0, 0, 10, -15, 6], dtype=float)
        c = np.polynomial.polynomial.polyder(coeffs, nu) if nu else coeffs
        s = np.polynomial.polynomial.polyval(u, c) / d**nu
        dy = self.waypoints[k + 1] - self.waypoints[k]
        base = self.waypoints[k] if nu == 0 else 0.0
        return base + dy * s[:, None]


def _degree(method: str) -> int:
    return {"cubic": 3, "rational": 3, "quintic": 5, "improved": 6}[method]


def interpolate_layout(knots: Any, Q: Any, method: str, layout: KnotLayout) -> Trajectory:
    """The reference of a knot layout: one spline per moving stretch, constant on each rest.

    Each moving stretch (between rests, the start and the end) is :func:`rcopt.splines.interpolate`
    of its knots with zero end velocities, so it starts and ends at rest exactly as a whole
    trial does (every method keeps its own continuity inside the stretch and its rest-to-rest
    end conditions at a dwell); on a rest segment the reference is the waypoint's joint value.
    Without rests it is ``interpolate(knots, Q, method)``.

    Parameters
    ----------
    knots : array_like, shape (n_knots,)
        Knot times, s (the layout's, possibly moved or time-scaled).
    Q : array_like, shape (n_knots, n_joints)
        Joint values at the knots, rad (equal at both ends of a rest).
    method : {"cubic", "improved", "quintic", "rational"}
    layout : KnotLayout

    Returns
    -------
    rcopt.splines.Trajectory
    """
    knots = np.asarray(knots, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if not layout.rest.any():
        return interpolate(knots, Q, method=method)
    n_coef = _degree(method) + 1
    n = Q.shape[1]
    coeffs = np.zeros((knots.size - 1, n_coef, n))
    denom = np.zeros((knots.size - 1, n_coef, 1)) if method == "rational" else None
    for kind, i0, i1 in layout.runs():
        if kind == "rest":
            coeffs[i0, 0, :] = Q[i0]
            if denom is not None:
                denom[i0, 0, 0] = 1.0
            continue
        piece = interpolate(knots[i0 : i1 + 1], Q[i0 : i1 + 1], method=method)
        coeffs[i0:i1] = piece.coefficients
        if denom is not None:
            denom[i0:i1] = piece.denominator
    for arr in (coeffs, denom, knots, Q):
        if arr is not None:
            arr.setflags(write=False)
    zero = np.zeros(n)
    return Trajectory(
        knots=knots,
        waypoints=Q,
        method=method,
        coefficients=coeffs,
        denominator=denom,
        bc="clamped",
        start_velocity=zero,
        end_velocity=zero,
    )


@dataclass(frozen=True, kw_only=True)
class DesignObjective:
    """The terms of the reference-design objective (all evaluated the same way for every
    placement, so that placements compare)."""

    path_error: float
    """Importance-weighted mean squared tool-tip error against the timed path, m^2:
    sum over parts of importance_p * mean |tip(q_r(t)) - p_d(t)|^2; for a URDF arm plus
    ``ORIENTATION_WEIGHT_M2`` |R(q_r(t)) - R_d(t)|_F^2, the tool orientation's error as
    :mod:`rcopt.ik` weighs it."""
    jerk: float
    """Integrated squared joint jerk, sum over joints of int (d^3 q_r/dt^3)^2 dt, rad^2/s^5."""
    duration: float
    """Duration of the reference, s."""
    total: float
    """w_path * path_error + w_jerk * jerk + w_duration * duration (``[design.weights]``)."""
    max_waypoint_error_m: float
    """Largest distance of the tool tip from a process waypoint, m: at its time for a
    waypoint without a dwell, and over the whole dwell window (on the simulation's sample
    grid and both ends) for a waypoint with one."""
    max_limit_ratio: float | None = None
    """Largest |value| / limit of the joint velocity, acceleration and nominal torque over a
    dense grid (the simulation's sample time), across ``[design.limits]``; above 1 a limit is
    exceeded between the NLP's sample points (the design re-solves with tightened limits,
    ``[design.solver].limit_rounds``, before it reports that). None without such limits."""


@dataclass(frozen=True, kw_only=True)
class SolverStats:
    """How IPOPT did on a design NLP."""

    success: bool
    """True when IPOPT reports success."""
    status: str
    """IPOPT's return_status."""
    iterations: int
    """IPOPT iterations."""
    wall_s: float
    """Wall time of the solve, s."""
    initial_objective: float
    """Objective at the starting point."""
    message: str = ""
    """Why the solve failed, naming the constraint that could not be met ("" on success)."""
    limit_rounds: int = 0
    """Re-solves with tightened limits after the first solve (``[design.solver].limit_rounds``
    at most)."""
    probes: tuple[tuple[int, float], ...] = ()
    """The extra limit points of the last solve, (segment, fraction of it): where the dense
    check found a limit exceeded between the NLP's sample points."""


#: Weight of the tool orientation error in a URDF arm's path error, m^2 per unit of
#: :math:`\lVert R - R_d \rVert_F^2` (about 2 rad^-2 times the squared angle): the weight
#: :meth:`rcopt.ik.PoseIk.closest` gives it, so that 0.1 rad counts like 14 mm.
ORIENTATION_WEIGHT_M2 = 0.01

#: A dense limit ratio up to this much above 1 counts as met: IPOPT meets the NLP's
#: constraints to about its tolerance, and the dense grid includes the NLP's sample points.
LIMIT_RATIO_TOL = 1e-6


@dataclass(frozen=True, kw_only=True)
class ReferenceDesign:
    """A designed joint reference and how it was made.

    Attributes
    ----------
    method : str
        Spline method (or ``"rest_to_rest"`` for a joint path).
    placement : str
        Control-point placement (``"given"`` for a joint path).
    knot_times : numpy.ndarray, shape (n_knots,)
        Knot times, s.
    joint_points : numpy.ndarray, shape (n_knots, n_joints)
        Joint waypoints at the knots, rad.
    task_points : numpy.ndarray or None, shape (n_knots, 2) or (n_knots, 3)
        Tool-tip positions at the knots, m, (x, y) or for a URDF arm (x, y, z) (None for a
        joint path).
    part_bounds_s : numpy.ndarray, shape (4,) or None
        Start of approach, process, retract and the end, s.
    trajectory : Reference
        The reference itself, ``trajectory(t, nu)``.
    objective : DesignObjective or None
        The objective's terms (None for a joint path).
    solver : SolverStats or None
        IPOPT's report when the design NLP was solved, else None. ``solver.success`` is
        False for the iterate IPOPT stopped at, returned by ``design_reference(...,
        raise_on_failure=False)``.
    starts : tuple of ReferenceDesign
        For ``placement="optimized"``: the fixed placements ("nonuniform", "uniform") solved
        as its starting points, so that a comparison of placements needs no more solves;
        else empty.
    wall_s : float
        Wall time of this design (model, NLP and checks; not its ``starts``), s.
    """

    method: str
    placement: str
    knot_times: np.ndarray
    joint_points: np.ndarray
    task_points: np.ndarray | None
    part_bounds_s: np.ndarray | None
    trajectory: Any
    objective: DesignObjective | None = None
    solver: SolverStats | None = None
    starts: tuple[ReferenceDesign, ...] = ()
    wall_s: float = 0.0

    @property
    def duration_s(self) -> float:
        """Duration of the reference, s."""
        return float(self.knot_times[-1] - self.knot_times[0])

    @property
    def max_limit_ratio(self) -> float | None:
        """Largest |value| / limit on the dense check (see :class:`DesignObjective`); None
        without limits or objective."""
        return None if self.objective is None else self.objective.max_limit_ratio

    @property
    def limits_met(self) -> bool:
        """True unless the dense check exceeds a limit of ``[design.limits]`` (ratio above
        ``1 + LIMIT_RATIO_TOL``)."""
        r = self.max_limit_ratio
        return r is None or r <= 1.0 + LIMIT_RATIO_TOL


def _joint_path_design(jp: JointPathSpec) -> ReferenceDesign:
    ref = RestToRest(np.asarray(jp.waypoints_rad), np.asarray(jp.segment_durations_s))
    return ReferenceDesign(
        method=ref.method,
        placement="given",
        knot_times=ref.knots,
        joint_points=ref.waypoints,
        task_points=None,
        part_bounds_s=None,
        trajectory=ref,
    )


def _process_corner_times(
    path: PathSpec, *, skip_dwells: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Times at which the timed path is at a process waypoint (arrival, and departure after a
    dwell), and those waypoints; with ``skip_dwells`` only the waypoints without a dwell."""
    tb, pb, idx = timed_path(path)
    a, b = path.parts
    sel = (idx >= a) & (idx <= b)
    if skip_dwells and path.dwell_s is not None:
        sel &= np.asarray(path.dwell_s, dtype=float)[idx] <= 0
    return tb[sel], pb[sel]


def _timed_path_expr(path: PathSpec, t: Any) -> list[Any]:
    """The timed task path p_d(t) of :func:`timed_path` as CasADi expressions of ``t``, one per
    coordinate (x, y for a planar path; x, y, z for a URDF arm's).

    Piecewise linear in t between the breakpoints, so that the path error stays
    differentiable in the (moving) sample times.
    """
    tb, pb, _ = timed_path(path)
    coords = [pb[0, i] + 0 * t for i in range(pb.shape[1])]
    for k in range(len(tb) - 1):
        dt = tb[k + 1] - tb[k]
        step = pb[k + 1] - pb[k]
        if dt <= 0 or not np.any(step):
            continue
        r = ca.fmin(ca.fmax((t - tb[k]) / dt, 0), 1)
        coords = [c + r * step[i] for i, c in enumerate(coords)]
    return coords


def _axis_rotation(axis: np.ndarray, angle: Any) -> Any:
    """Rodrigues' rotation about the unit ``axis`` by ``angle`` (a CasADi scalar), 3 x 3."""
    K = ca.DM([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * ca.mtimes(K, K)


def _timed_rotation_expr(spec: ProblemSpec, t: Any) -> Any:
    r"""The tool orientation R_d(t) along a URDF arm's timed path, a CasADi 3 x 3 of ``t``.

    As :func:`rcopt.ik.path_ik` asks it: each waypoint's part orientation
    (:func:`rcopt.ik.path_rotations`), slerp between the two waypoints of a move,
    :math:`R_d = R_a \exp(r \log(R_a^	op R_b))` with r the fraction of the move's time.
    """
    path = spec.path
    assert path is not None
    tb, _, idx = timed_path(path)
    R_way = path_rotations(spec)
    R = ca.DM(R_way[int(idx[0])]) + 0 * t
    for k in range(len(tb) - 1):
        dt = tb[k + 1] - tb[k]
        Ra, Rb = R_way[int(idx[k])], R_way[int(idx[k + 1])]
        if dt <= 0 or np.allclose(Ra, Rb, atol=1e-15):
            continue
        from scipy.spatial.transform import Rotation  # lazy: verify needs none

        rotvec = Rotation.from_matrix(Ra.T @ Rb).as_rotvec()
        angle = float(np.linalg.norm(rotvec))
        r = ca.fmin(ca.fmax((t - tb[k]) / dt, 0), 1)
        R = ca.mtimes(R, _axis_rotation(rotvec / angle, r * angle))
    return R


def _powers(s: Any, K: int) -> Any:
    return ca.vertcat(*[s**j for j in range(K + 1)])


def _poly_derivative(c: Any, order: int, s: float) -> Any:
    """d^order/ds^order of sum_j c[j] s^j at the number s (0 or 1), a row (1, n_cols)."""
    K1 = c.shape[0]
    out = 0 * c[0, :]
    for j in range(order, K1):
        fall = float(np.prod(np.arange(j - order + 1, j + 1)))
        out = out + fall * s ** (j - order) * c[j, :]
    return out


def _spline_conditions(method: str, rest: np.ndarray, n: int) -> tuple[Any, Any]:
    r"""The spline construction of :func:`rcopt.splines.interpolate_symbolic` as local
    equations, for the design NLP with moving knots.

    With the coefficients :math:`C` (and for "improved" the cubic :math:`P` beneath them)
    as decision variables, each equation involves one knot's two segments only, where the
    construction itself (a tridiagonal solve, a forward substitution) makes every
    coefficient depend on every knot. Per moving stretch (between rests), with
    :math:`h_m = \sigma (\tau_{m+1} - \tau_m)` and :math:`D_r(c, s)` the r-th
    derivative in :math:`s` of a segment's polynomial:

    - interpolation: :math:`c_{m,0} = Q_m`, :math:`\sum_j c_{m,j} = Q_{m+1}`;
    - continuity of the derivatives r = 1..R at each interior knot m (R = 2 for the cubic
      spline, 4 for the C^4 quintic), in the normalised time of a segment of length
      :math:`\bar h = (h_{m-1} + h_m)/2`:
      :math:`(\bar h / h_{m-1})^r D_r(c_{m-1}, 1) - (\bar h / h_m)^r D_r(c_m, 0) = 0`;
    - rest at both ends: zero velocity (cubic), zero velocity and acceleration (quintic:
      formulation.md §4, the C^4 quintic with the end velocities of P and zero end
      accelerations);
    - "improved": :math:`P` meets the cubic's equations and
      :math:`C_m = P_m + \kappa_m` with :math:`\kappa_m` the correction function of
      :func:`rcopt.corrections.correction_functions` of its inputs
      (:func:`rcopt.corrections.paper_correction` written one segment at a time).

    A rest segment holds its first knot's point. The equations have the same unique
    solution as the construction (tests/test_trajectory.py checks this).

    Returns
    -------
    conditions : casadi.Function
        ``design_spline_conditions(tau, Q, sigma, C, P) -> residual``.
    cubic : casadi.Function
        ``design_cubic_coefficients(tau, Q, sigma) -> P``: the cubic beneath "improved"
        (its start values; for the other methods its output is empty).
    """
    n_knots = rest.size + 1
    n_seg = n_knots - 1
    K = _degree(method)
    tau = ca.SX.sym("tau", n_knots)
    Q = ca.SX.sym("Q", n_knots, n)
    sigma = ca.SX.sym("sigma")
    C = ca.SX.sym("C", K + 1, n_seg * n)
    improved = method == "improved"
    P = ca.SX.sym("P", 4 if improved else 0, n_seg * n)
    h = [sigma * (tau[m + 1] - tau[m]) for m in range(n_seg)]

    def seg(X: Any, m: int) -> Any:
        return X[:, m * n : (m + 1) * n]

    def spline_rows(X: Any, i0: int, i1: int, R: int) -> list[Any]:
        rows = []
        for m in range(i0, i1):
            c = seg(X, m)
            rows += [c[0, :] - Q[m, :], ca.sum1(c) - Q[m + 1, :]]
        for k in range(i0 + 1, i1):
            for r in range(1, R + 1):
                # in the normalised time of a segment of the two's mean length: scaled
                # like the coefficients on both sides (IPOPT took 157 iterations on painting
                # cubic with h_k^r D_r(c_{k-1}) - h_{k-1}^r D_r(c_k), 90 with this)
                hh = (h[k - 1] + h[k]) / 2
                rows.append(
                    (hh / h[k - 1]) ** r * _poly_derivative(seg(X, k - 1), r, 1.0)
                    - (hh / h[k]) ** r * _poly_derivative(seg(X, k), r, 0.0)
                )
        for r in range(1, R // 2 + 1):
            rows += [_poly_derivative(seg(X, i0), r, 0.0),
                     _poly_derivative(seg(X, i1 - 1), r, 1.0)]
        return rows

    fns = correction_functions() if improved else None
    rows: list[Any] = []
    for kind, i0, i1 in KnotLayout.runs_of(rest):
        if kind == "rest":
            c = seg(C, i0)
            rows += [c[0, :] - Q[i0, :], ca.vec(c[1:, :]).T]
            if improved:
                rows.append(ca.vec(seg(P, i0)).T)
            continue
        if not improved:
            rows += spline_rows(C, i0, i1, 2 if method == "cubic" else 4)
            continue
        rows += spline_rows(P, i0, i1, 2)
        assert fns is not None
        # [1] Eqs. (32)-(38) as paper_correction chains them, one segment at a time.
        k3_prev = None
        for m in range(i0, i1):
            p, hm = seg(P, m), h[m]
            if i1 - i0 == 1:
                fn, params = fns.single, [2 * p[2, :], 2 * p[2, :] + 6 * p[3, :]]
            elif m == i0:
                fn, params = fns.first, [2 * p[2, :]]
            else:
                ratio = (hm / h[m - 1]) ** 3
                params = [6 * seg(P, m - 1)[3, :] * ratio, 6 * p[3, :], k3_prev * ratio]
                fn = fns.middle
                if m == i1 - 1:
                    fn, params = fns.last, [*params, 2 * p[2, :] + 6 * p[3, :]]
            kappa = ca.mtimes(ca.DM(fn.gain), ca.vertcat(*params))
            rows.append(ca.vec(seg(C, m) - ca.vertcat(p, ca.SX.zeros(3, n)) - kappa).T)
            k3_prev = _poly_derivative(kappa, 3, 1.0)
    residual = ca.vertcat(*[ca.vec(r) for r in rows])
    conditions = ca.Function(
        "design_spline_conditions",
        [tau, Q, sigma, C, P],
        [residual],
        ["tau", "Q", "sigma", "C", "P"],
        ["residual"],
    )
    blocks: list[Any] = []
    if improved:
        for kind, i0, i1 in KnotLayout.runs_of(rest):
            if kind == "rest":
                blocks.append(ca.SX.zeros(4, n))
                continue
            traj = interpolate_symbolic(
                sigma * tau[i0 : i1 + 1], Q[i0 : i1 + 1, :], "cubic", bc="clamped",
                v0=0.0, vT=0.0,
            )
            blocks.extend(traj.coefficients)
    cubic = ca.Function(
        "design_cubic_coefficients",
        [tau, Q, sigma],
        [ca.horzcat(*blocks) if blocks else ca.SX(0, n_seg * n)],
        ["tau", "Q", "sigma"],
        ["P"],
    )
    return conditions, cubic


class _DesignModel:
    """The design NLP's pieces for one problem, method and knot count (built once).

    The reference is sampled at fixed fractions of every segment (``samples_per_segment``),
    so the samples move with the knots and no segment search is needed. The pieces are SX
    functions with few inputs: the spline coefficients of (knots, points), one segment's
    contributions (mapped over the segments; with the timed path at its samples an input,
    so that fixed knots make it a parameter), one extra limit point of a segment and the
    process-waypoint errors. :class:`_DesignNLP` composes them.
    """

    def __init__(self, spec: ProblemSpec, method: str, rest_waypoint: tuple[int, ...]) -> None:
        path = spec.path
        assert path is not None
        self.spec = spec
        self.method = method
        n_knots = len(rest_waypoint) + 1
        self.n_knots = n_knots
        self.nlps: dict[tuple[int, ...], _DesignNLP] = {}
        n = spec.n_joints
        n_seg = n_knots - 1
        self.bounds = np.concatenate([[0.0], np.cumsum(path.durations_s)])
        # A waypoint with a dwell is held by its rest segment; the others are constrained.
        self.tau_c, self.corners = _process_corner_times(path, skip_dwells=True)
        imp = np.asarray(spec.trajectory.importance, dtype=float)
        dur = np.asarray(path.durations_s, dtype=float)
        arm = model_arm(spec)
        self.urdf = spec.robot.is_urdf
        self.dim = int(np.asarray(path.waypoints).shape[1])  # 2 planar, 3 for a URDF arm
        ns = spec.design.solver.samples_per_segment
        # The target at a segment's ns path-error points: positions (coordinate-major), and
        # for a URDF arm the tool orientation (3 x 3, column-major) at each point.
        self.n_target = (self.dim + (9 if self.urdf else 0)) * ns

        # 1. Spline coefficients: (tau, Q, sigma) -> C, segments side by side (K+1, N n).
        tau = ca.SX.sym("tau", n_knots)  # knot times on the nominal time axis, s
        Q = ca.SX.sym("Q", n_knots, n)  # joint points at the knots, rad
        sigma = ca.SX.sym("sigma")  # time scale: the reference takes sigma * T
        # One spline from rest to rest per moving stretch; constant on each rest (dwell).
        K = _degree(method)
        blocks: list[Any] = []
        for kind, i0, i1 in KnotLayout.runs_of(np.asarray(rest_waypoint) >= 0):
            if kind == "rest":
                blocks.append(ca.vertcat(Q[i0, :], ca.SX.zeros(K, n)))
                continue
            traj = interpolate_symbolic(
                sigma * tau[i0 : i1 + 1], Q[i0 : i1 + 1, :], method, bc="clamped", v0=0.0, vT=0.0
            )
            blocks.extend(traj.coefficients)
        coef_fn = ca.Function(
            "design_coefficients",
            [tau, Q, sigma],
            [ca.horzcat(*blocks)],
            ["tau", "Q", "sigma"],
            ["C"],
        )
        self.conditions_fn, self.cubic_coef_fn = _spline_conditions(
            method, np.asarray(rest_waypoint) >= 0, n
        )

        # 2. One segment: (c, tau_a, tau_b, sigma) -> contributions.
        # The path error uses the midpoint rule on ns points per segment; the limits are
        # checked on ns points that include both knots (a cubic's acceleration peaks there).
        sfrac = (np.arange(ns) + 0.5) / ns
        slim = np.linspace(0.0, 1.0, ns)
        j = np.arange(K + 1)

        def power_rows(x: np.ndarray, order: int) -> np.ndarray:
            fall = np.ones_like(j, dtype=float)
            for r in range(order):
                fall = fall * (j - r)
            return np.where(j >= order, fall * x[:, None] ** np.maximum(j - order, 0), 0.0)

        c = ca.SX.sym("c", K + 1, n)
        ta = ca.SX.sym("tau_a")
        tb = ca.SX.sym("tau_b")
        sg = ca.SX.sym("sigma")
        h = sg * (tb - ta)
        q = ca.mtimes(ca.DM(power_rows(sfrac, 0)), c)  # (ns, n), path-error points
        ql = ca.mtimes(ca.DM(power_rows(slim, 0)), c)  # (ns, n), limit points
        dq = ca.mtimes(ca.DM(power_rows(slim, 1)), c) / h
        ddq = ca.mtimes(ca.DM(power_rows(slim, 2)), c) / h**2
        # The timed path and the part's weight (importance / duration) at the path-error
        # points: a function of the knot times only (parameters when the knots are fixed).
        t_nom = ta + ca.DM(sfrac) * (tb - ta)
        targets = _timed_path_expr(path, t_nom)
        if self.urdf:
            # R_d at each point, column-major, after the positions
            targets += [ca.vec(_timed_rotation_expr(spec, t_nom[k])) for k in range(ns)]
        weight = ca.if_else(
            t_nom < self.bounds[1],
            imp[0] / dur[0],
            ca.if_else(t_nom < self.bounds[2], imp[1] / dur[1], imp[2] / dur[2]),
        )
        target_fn = ca.Function(
            "design_target",
            [ta, tb],
            [ca.vertcat(*targets), weight],
            ["tau_a", "tau_b"],
            ["p_d", "weight"],
        )
        pd = ca.SX.sym("p_d", self.n_target)
        wt = ca.SX.sym("weight", ns)
        path_err = 0
        torques = []
        d = self.dim
        for k in range(ns):
            tip = arm.tip(q[k, :].T)
            e2 = sum((tip[i] - pd[i * ns + k]) ** 2 for i in range(d))
            if self.urdf:
                # rcopt.ik's orientation error: w_rot |R - R_d|_F^2 = 2 w_rot (3 - tr R_d^T R)
                R_d = ca.reshape(pd[d * ns + 9 * k : d * ns + 9 * (k + 1)], 3, 3)
                e2 = e2 + ORIENTATION_WEIGHT_M2 * ca.sumsqr(arm.tip_rotation(q[k, :].T) - R_d)
            # Mean over the part: int e^2 dt / T_p on the nominal time axis.
            path_err = path_err + wt[k] * e2 * (tb - ta) / ns
            torques.append(arm.inverse_dynamics(ql[k, :].T, dq[k, :].T, ddq[k, :].T))
        # Exact integrated squared jerk: on a segment, d^3q/dt^3 = h^-3 d^3p/ds^3, so
        # int jerk^2 dt = h^-5 int_0^1 (d^3p/ds^3)^2 ds, a quadratic form in the coefficients.
        jerk = ca.SX(0)
        if K >= 3:
            idx = np.arange(3, K + 1)
            fall = (idx * (idx - 1) * (idx - 2)).astype(float)
            powers = idx - 3
            H = 1.0 / (powers[:, None] + powers[None, :] + 1.0)
            d = c[3:, :] * ca.repmat(ca.DM(fall), 1, n)
            jerk = ca.sum2(ca.sum1(d * ca.mtimes(ca.DM(H), d))) / h**5
        seg_names = ["path_error", "jerk", "dq", "ddq", "torque"]
        seg_core_fn = ca.Function(
            "design_segment_terms",
            [c, ta, tb, sg, pd, wt],
            [path_err, jerk, ca.vec(dq), ca.vec(ddq), ca.vertcat(*torques)],
            ["c", "tau_a", "tau_b", "sigma", "p_d", "weight"],
            seg_names,
        )
        seg_fn = ca.Function(
            "design_segment",
            [c, ta, tb, sg],
            seg_core_fn(c, ta, tb, sg, *target_fn(ta, tb)),
            ["c", "tau_a", "tau_b", "sigma"],
            seg_names,
        )

        # 3. Process waypoints at their times (a segment search for these few points only).
        Csym = ca.SX.sym("C", K + 1, n_seg * n)
        corner_err = []
        for tc, wc in zip(self.tau_c, self.corners, strict=True):
            # The tool tip of each segment's polynomial, kept for the segment holding tc: a
            # sum of one-segment terms, so the Lagrangian's Hessian stays sparse.
            err = 0
            for m in range(n_seg):
                lo, hi = tau[m], tau[m + 1]
                inside = ca.logic_and(tc >= lo, tc < hi) if m < n_seg - 1 else (tc >= lo)
                sc = (tc - lo) / (hi - lo)
                cm = Csym[:, m * n : (m + 1) * n]
                tip_m = arm.tip(ca.mtimes(_powers(sc, K).T, cm).T)
                err = err + ca.if_else(inside, 1, 0) * tip_m
            corner_err.append(err - ca.DM(wc))
        corner_fn = ca.Function(
            "design_waypoints",
            [tau, Csym],
            [ca.vertcat(*corner_err) if corner_err else ca.SX(0, 1)],
            ["tau", "C"],
            ["error"],
        )

        # 4. One extra limit point of a segment, at the fraction s of it.
        sp = ca.SX.sym("s")
        pw = []
        for order in range(3):
            fall = np.ones(K + 1)
            for r in range(order):
                fall = fall * (j - r)
            pw.append(ca.horzcat(*[fall[i] * sp ** (i - order) if i >= order else 0 for i in j]))
        qp = ca.mtimes(pw[0], c).T
        dqp = ca.mtimes(pw[1], c).T / h
        ddqp = ca.mtimes(pw[2], c).T / h**2
        probe_fn = ca.Function(
            "design_probe",
            [c, ta, tb, sg, sp],
            [ca.vertcat(dqp, ddqp, arm.inverse_dynamics(qp, dqp, ddqp))],
            ["c", "tau_a", "tau_b", "sigma", "s"],
            ["limits"],
        )

        self.coef_fn, self.seg_fn, self.corner_fn = coef_fn, seg_fn, corner_fn
        self.probe_fn = probe_fn
        self.target_fn, self.seg_core_fn = target_fn, seg_core_fn
        self.ns = ns
        self.arm = arm
        self.K = K
        tau_x = ca.MX.sym("tau", n_knots)
        Q_x = ca.MX.sym("Q", n_knots, n)
        sigma_x = ca.MX.sym("sigma")
        self.n_samples = n_seg * ns
        self.terms = ca.Function(
            "design_terms",
            [tau_x, Q_x, sigma_x],
            self.outputs(tau_x, Q_x, sigma_x),
            ["tau", "Q", "sigma"],
            ["J", "path_error", "jerk", "corner_error", "dq", "ddq", "torque"],
        )
        # Bounds vectors for dq/ddq (per segment: ns samples of joint 0, then joint 1, ...)
        # and torque (per segment: sample-major, joints inner).
        self.joint_of_dq = np.tile(np.repeat(np.arange(n), ns), n_seg)
        self.joint_of_torque = np.tile(np.arange(n), ns * n_seg)

    def outputs(self, tau: Any, Q: Any, sigma: Any) -> list[Any]:
        """[J, path_error, jerk, corner_error, dq, ddq, torque] as expressions of the knot
        times, joint points and time scale (for the objective of a design; the NLP itself is
        :class:`_DesignNLP`)."""
        n_seg = self.n_knots - 1
        C = self.coef_fn(tau, Q, sigma)
        tau_row = ca.reshape(tau, 1, self.n_knots)
        mapped = self.seg_fn.map(n_seg)
        pe, jk, dqs, ddqs, trq = mapped(C, tau_row[:, :-1], tau_row[:, 1:], sigma)
        path_error = ca.sum2(pe)
        jerk_total = ca.sum2(jk)
        w = self.spec.design.weights
        T = self.spec.duration_s
        total = w.path_error * path_error + w.jerk * jerk_total + w.duration * sigma * T
        corner = self.corner_fn(tau, C)
        return [total, path_error, jerk_total, corner, ca.vec(dqs), ca.vec(ddqs), ca.vec(trq)]

    def corner_segments(self, tau: np.ndarray) -> tuple[tuple[int, ...], np.ndarray]:
        """Segment of each (constrained) process waypoint for knot times ``tau`` and the
        fraction of the segment at which it lies."""
        tk = np.asarray(tau, dtype=float).ravel()
        m = np.clip(np.searchsorted(tk, self.tau_c, side="right") - 1, 0, self.n_knots - 2)
        sc = (self.tau_c - tk[m]) / (tk[m + 1] - tk[m])
        return tuple(int(k) for k in m), sc

    def linear_map(self, tau: Any, sigma: Any) -> tuple[Any, Any]:
        """For fixed knot times: the spline coefficients as a linear map of the joint points,
        ``vec(C) = A vec(Q) + b``, numerically (``casadi.DM``)."""
        n = self.spec.n_joints
        Qs = ca.SX.sym("Q", self.n_knots, n)
        Cs = ca.vec(self.coef_fn(ca.DM(tau), Qs, ca.DM(sigma)))
        A = ca.evalf(ca.jacobian(Cs, ca.vec(Qs)))
        b = ca.evalf(ca.substitute(Cs, ca.vec(Qs), ca.DM.zeros(Qs.numel())))
        return A, b

    def objective(self, tau: np.ndarray, Q: np.ndarray, sigma: float) -> DesignObjective:
        out = self.terms(tau, Q, sigma)
        ce = np.asarray(out[3]).reshape(-1, self.dim)
        return DesignObjective(
            path_error=float(out[1]),
            jerk=float(out[2]),
            duration=float(sigma * self.spec.duration_s),
            total=float(out[0]),
            max_waypoint_error_m=float(np.max(np.linalg.norm(ce, axis=1), initial=0.0)),
        )


def _urdf_reference(
    spec: ProblemSpec, method: str, placement: str, solve: bool
) -> ReferenceDesign:
    """A URDF arm's reference without the design NLP: :func:`rcopt.ik.path_ik` of the timed
    path at the knots of ``placement``, interpolated by ``method`` (rests at the dwells)."""
    if solve or placement == "optimized":
        raise InputError(  # pragma: no cover - design_reference routes these to the NLP
            f"{spec.source}: expected solve=False with placement 'uniform' or 'nonuniform'."
        )
    path = spec.path
    assert path is not None
    t_start = time.perf_counter()
    layout = knot_layout(path, spec.trajectory.control_points, placement)
    arm = model_arm(spec)
    Q = _urdf_knot_points(spec, placement).copy()
    tips = np.asarray(arm.tip.map(Q.shape[0])(Q.T)).T
    return ReferenceDesign(
        method=method,
        placement=placement,
        knot_times=layout.t,
        joint_points=Q,
        task_points=tips,
        part_bounds_s=np.concatenate([[0.0], np.cumsum(path.durations_s)]),
        trajectory=interpolate_layout(layout.t, Q, method, layout),
        wall_s=time.perf_counter() - t_start,
    )


@functools.lru_cache(maxsize=8)
def _urdf_knot_points(spec: ProblemSpec, placement: str) -> np.ndarray:
    """:func:`rcopt.ik.path_ik` at the knots of ``placement`` (the same for every method, so
    solved once per problem), a rest holding its waypoint's joint point exactly."""
    assert spec.path is not None
    layout = knot_layout(spec.path, spec.trajectory.control_points, placement)
    return _urdf_points_at(spec, layout)


def _urdf_points_at(spec: ProblemSpec, layout: KnotLayout) -> np.ndarray:
    """:func:`_urdf_path_ik` at the knots of ``layout``, a rest holding its waypoint's joint
    point exactly (read-only)."""
    Q = _urdf_path_ik(spec, tuple(float(t) for t in layout.t)).at_times(layout.t)
    rest = np.flatnonzero(layout.rest)
    Q[rest + 1] = Q[rest]
    Q.setflags(write=False)
    return Q


@functools.lru_cache(maxsize=8)
def _urdf_path_ik(spec: ProblemSpec, times: tuple[float, ...]) -> Any:
    """:func:`rcopt.ik.path_ik` of the problem's path with the extra ``times`` (the knots),
    solved once per problem and knot layout."""
    return path_ik(spec, model_arm(spec), times=np.asarray(times))


def _initial_points(spec: ProblemSpec, layout: KnotLayout) -> tuple[np.ndarray, np.ndarray]:
    """Tool-tip points of the timed path at the knots and their inverse kinematics (a rest's
    knots get its waypoint exactly)."""
    path = spec.path
    assert path is not None
    x = sample_path(path, layout.t)
    rest = np.flatnonzero(layout.rest)
    w = np.asarray(path.waypoints, dtype=float)
    x[rest] = w[layout.rest_waypoint[rest]]
    x[rest + 1] = w[layout.rest_waypoint[rest]]
    if spec.robot.is_urdf:
        return x, _urdf_points_at(spec, layout).copy()
    l1, l2 = spec.robot.lengths
    return x, ik_two_link(x, l1, l2, elbow=path.elbow, label="knot point")


_LIMIT_KEYS = (
    ("velocity_rad_s", 4, "velocity"),
    ("acceleration_rad_s2", 5, "acceleration"),
    ("torque_Nm", 6, "torque"),
)


class _DesignNLP:
    r"""The design NLP of one model, built once and re-solved with parameters.

    The spline coefficients :math:`C` are decision variables beside the joint points (and the
    knot times and time scale when they move), tied to them by equality constraints
    (:math:`\mathrm{vec}(C) = A\,\mathrm{vec}(Q) + b` for fixed knots, the spline's local
    equations of :func:`_spline_conditions` for moving ones, with the cubic beneath
    "improved" as variables too). Every other term depends on one segment's coefficients
    (and its two knot times) only, so the constraint Jacobian and the Lagrangian's Hessian
    are sparse and cheap, where a graph through the dense coefficient map is not.

    With fixed knots and duration it is parametric (house rule 7): the knot times, the linear
    map from joint points to spline coefficients and the fixed joint points are parameters, so
    one NLP serves every placement with the same knot structure (:meth:`start` sets them).
    With free knots or duration the starting knots are part of the graph. For fixed knots
    each segment has one extra limit point at a parameter fraction of it (velocity,
    acceleration, torque), inactive (infinite bounds) until a dense check asks for it
    (:meth:`solve`), so that a tightening round re-solves this NLP instead of building
    another; for moving knots only the segments in ``probe_segments`` have one, and the NLP
    is expanded to SX with IPOPT's derivative functions assembled per block of constraints
    (:func:`_block_solver`) and, with ``warm``, IPOPT's options for a tightening round
    (:data:`_WARM_ROUND`); given ``reuse``, a knot-moving NLP of the same model, start
    and free variables, it takes the derivative functions of every block it shares with
    that one, so a tightening round builds only the block of its extra limit points.
    """

    def __init__(
        self,
        model: _DesignModel,
        layout: KnotLayout,
        tau0: np.ndarray,
        Q0: np.ndarray,
        *,
        free_knots: bool,
        probe_segments: Sequence[int] = (),
        warm: bool = False,
        reuse: _DesignNLP | None = None,
    ) -> None:
        spec = model.spec
        path = spec.path
        assert path is not None
        settings = spec.design.solver
        n = spec.n_joints
        N1 = model.n_knots
        n_seg = N1 - 1
        K1 = model.K + 1
        free_T = spec.design.free_duration
        self.model = model
        self.free_knots, self.free_T = free_knots, free_T
        self.parametric = not free_knots and not free_T
        # Decision variables: the joint points not fixed (ends and rests); the movable knot
        # times (optimized); sigma; the spline coefficients.
        fixed_q = layout.fixed_knot
        self.free_rows = np.flatnonzero(~fixed_q)
        self.fixed_rows = np.flatnonzero(fixed_q)
        Q_free = ca.MX.sym("Q_free", self.free_rows.size, n)
        xs = [ca.vec(Q_free)]
        lim = spec.design.limits
        lo_q = -np.inf if lim.position_min_rad is None else np.asarray(lim.position_min_rad)
        hi_q = np.inf if lim.position_max_rad is None else np.asarray(lim.position_max_rad)
        if model.urdf:
            # the URDF's joint limits, within [design.limits]' when both are given
            lo_q = np.maximum(lo_q, np.asarray(model.arm.limits.lower, dtype=float))
            hi_q = np.minimum(hi_q, np.asarray(model.arm.limits.upper, dtype=float))
        lbx = [np.repeat(np.broadcast_to(lo_q, (n,)), self.free_rows.size)]
        ubx = [np.repeat(np.broadcast_to(hi_q, (n,)), self.free_rows.size)]
        params: list[Any] = []
        if self.parametric:
            # The coefficient map's structure does not depend on the knot times.
            self._linear = (tau0.copy(), *model.linear_map(tau0, 1.0))
            self.A_sparsity = self._linear[1].sparsity()
            tau_p = ca.MX.sym("tau", N1)
            A_nz = ca.MX.sym("A_nz", self.A_sparsity.nnz())
            b_p = ca.MX.sym("b", self.A_sparsity.size1())
            Qf_p = ca.MX.sym("Q_fixed", self.fixed_rows.size, n)
            self.corner_segments = model.corner_segments(tau0)[0]
            s_p = ca.MX.sym("s_waypoint", len(self.corner_segments))
            pd_p = ca.MX.sym("p_d", model.n_target, n_seg)
            wt_p = ca.MX.sym("weight", model.ns, n_seg)
            params = [tau_p, A_nz, b_p, ca.vec(Qf_p), s_p, ca.vec(pd_p), ca.vec(wt_p)]
        rows: list[Any] = []
        j = jf = 0
        for i in range(N1):
            if fixed_q[i]:
                rows.append(Qf_p[jf, :] if self.parametric else ca.DM(Q0[i : i + 1, :]))
                jf += 1
            else:
                rows.append(Q_free[j, :])
                j += 1
        Q_expr = ca.vertcat(*rows)
        self.movable = np.arange(0)
        tau_expr: Any = tau_p if self.parametric else ca.DM(tau0)
        if free_knots:
            # Knots on a part boundary or at a rest stay there; the others move.
            on_bound = np.isclose(tau0[:, None], model.bounds[None, :], atol=1e-12).any(axis=1)
            self.movable = np.flatnonzero(~on_bound & ~fixed_q)
            tau_free = ca.MX.sym("tau_free", self.movable.size)
            xs.append(tau_free)
            lbx.append(np.zeros(self.movable.size))
            ubx.append(np.full(self.movable.size, spec.duration_s))
            fixed = tau0.copy()
            fixed[self.movable] = 0.0
            P = np.zeros((N1, self.movable.size))
            P[self.movable, np.arange(self.movable.size)] = 1.0
            tau_expr = ca.DM(fixed) + ca.mtimes(ca.DM(P), tau_free)
        sigma_expr: Any = ca.DM(1.0)
        if free_T:
            lo_s, hi_s = settings.time_scale_bounds
            sigma_x = ca.MX.sym("sigma")
            xs.append(sigma_x)
            lbx.append(np.array([lo_s]))
            ubx.append(np.array([hi_s]))
            sigma_expr = sigma_x
        # The spline coefficients of (tau, Q, sigma), and the variables standing for them.
        if self.parametric:
            A_p = ca.MX(self.A_sparsity, A_nz)
            C_of = ca.reshape(ca.mtimes(A_p, ca.vec(Q_expr)) + b_p, K1, n_seg * n)
        else:
            C_of = model.coef_fn(tau_expr, Q_expr, sigma_expr)
        # The coefficients are variables. Fixed knots: a linear equality ties them to the
        # points. Moving knots: the spline's local equations (:func:`_spline_conditions`,
        # for "improved" with the cubic P beneath as variables too), so that every term
        # depends on a few knots' variables, where the spline construction itself (or an
        # equality with it) is dense in all the knots.
        self.lifted = True
        C = ca.MX.sym("C", K1, n_seg * n)
        P = ca.MX.sym("P", 0 if self.parametric else model.cubic_coef_fn.size1_out(0), n_seg * n)
        xs += [ca.vec(C), ca.vec(P)]
        lbx.append(np.full(C.numel() + P.numel(), -np.inf))
        ubx.append(np.full(C.numel() + P.numel(), np.inf))
        s_probe = ca.MX.sym("s_probe", n_seg)
        params.append(s_probe)
        x = ca.vertcat(*xs)
        p = ca.vertcat(*params)
        # (C_of does not depend on the coefficient variables: they are passed as zeros)
        P_of = ca.MX(0, 1) if self.parametric else model.cubic_coef_fn(tau_expr, Q_expr, sigma_expr)
        self.start_coefficients = ca.Function(
            "design_start_coefficients", [x, p], [ca.vertcat(ca.vec(C_of), ca.vec(P_of))],
            ["x", "p"], ["C"]
        )

        # Segment terms, each of one segment's coefficients and knot times.
        tau_row = ca.reshape(tau_expr, 1, N1)
        if self.parametric:
            seg = model.seg_core_fn.map(n_seg)
            pe, jk, dqs, ddqs, trq = seg(C, tau_row[:, :-1], tau_row[:, 1:], 1.0, pd_p, wt_p)
        else:
            seg = model.seg_fn.map(n_seg)
            pe, jk, dqs, ddqs, trq = seg(C, tau_row[:, :-1], tau_row[:, 1:], sigma_expr)
        path_error = ca.sum2(pe)
        jerk_total = ca.sum2(jk)
        w = spec.design.weights
        J = (
            w.path_error * path_error
            + w.jerk * jerk_total
            + w.duration * sigma_expr * spec.duration_s
        )
        # Process waypoints at their times.
        if self.parametric:
            errs = []
            for c, (m, wc) in enumerate(zip(self.corner_segments, model.corners, strict=True)):
                qc = ca.mtimes(_powers(s_p[c], model.K).T, C[:, m * n : (m + 1) * n])
                errs.append(model.arm.tip(qc.T) - ca.DM(wc))
            ce = ca.vertcat(*errs) if errs else ca.MX(0, 1)
        else:
            ce = model.corner_fn(tau_expr, C)
        limit_rows = {
            "velocity_rad_s": ca.vec(dqs),
            "acceleration_rad_s2": ca.vec(ddqs),
            "torque_Nm": ca.vec(trq),
        }
        g, lbg, ubg = [], [], []
        tol = spec.design.waypoint_tolerance_m
        d = model.dim
        n_c = ce.shape[0] // d
        if tol > 0:
            g.append(sum(ce[i::d] ** 2 for i in range(d)))
            lbg.append(np.zeros(n_c))
            ubg.append(np.full(n_c, tol**2))
        else:
            g.append(ce)
            lbg.append(np.zeros(d * n_c))
            ubg.append(np.zeros(d * n_c))
        # (name, size, limit key or None, joint of each row or None)
        self.labels: list[tuple[str, int, str | None, np.ndarray | None]] = [
            ("waypoint", g[-1].shape[0], None, None)
        ]
        for key, _, name in _LIMIT_KEYS:
            limit = getattr(lim, key)
            if limit is not None:
                joint_of = model.joint_of_torque if name == "torque" else model.joint_of_dq
                bound = np.asarray(limit, dtype=float)[joint_of]
                g.append(limit_rows[key])
                lbg.append(-bound)
                ubg.append(bound)
                self.labels.append((name, bound.size, key, joint_of))
        # One extra limit point per segment, at the fraction s_probe[m] of it: (dq, ddq,
        # torque) there, inactive until a dense check exceeds a limit in that segment. With
        # moving knots only the segments asked for get one: IPOPT's iterates there follow
        # the inactive rows (78 instead of 47 iterations on painting cubic).
        self.probe_start = sum(size for _, size, _, _ in self.labels)
        joints = np.arange(n)
        slots = np.arange(n_seg) if self.parametric else np.unique(np.asarray(probe_segments, int))
        self.probe_segments = slots
        if self.parametric:
            probe = model.probe_fn.map(n_seg)
            g.append(ca.vec(probe(C, tau_row[:, :-1], tau_row[:, 1:], sigma_expr, s_probe.T)))
        elif slots.size:
            g.append(
                ca.vertcat(
                    *[
                        model.probe_fn(
                            C[:, m * n : (m + 1) * n],
                            tau_expr[m],
                            tau_expr[m + 1],
                            sigma_expr,
                            s_probe[m],
                        )
                        for m in slots
                    ]
                )
            )
        for _ in slots:
            for key, _, name in _LIMIT_KEYS:
                limit = getattr(lim, key)
                bound = np.full(n, np.inf) if limit is None else np.asarray(limit, float)
                lbg.append(-bound)
                ubg.append(bound)
                self.labels.append((name, n, None if limit is None else key, joints))
        self.probe_rows = 3 * n
        if free_knots:
            # Knot spacing of the moving segments: at least a fraction of the part's nominal
            # segment length (its moving time over its moving segments in the start).
            spacing = tau_expr[1:] - tau_expr[:-1]
            seg_part = layout.part
            moving = ~layout.rest
            counts = np.bincount(seg_part[moving], minlength=3).astype(float).clip(min=1)
            durations = np.asarray(path.durations_s, dtype=float)
            rest_time = np.bincount(
                seg_part[~moving], weights=np.diff(tau0)[~moving], minlength=3
            )
            h_min = (
                settings.min_knot_spacing_fraction
                * (durations - rest_time)[seg_part]
                / counts[seg_part]
            )
            if not moving.all():
                idx = np.flatnonzero(moving)
                spacing = ca.vertcat(*[spacing[int(i)] for i in idx])
                h_min = h_min[idx]
            g.append(spacing)
            lbg.append(h_min)
            ubg.append(np.full(spacing.shape[0], np.inf))
            self.labels.append(("knot spacing", spacing.shape[0], None, None))
        # The coefficients are the spline's.
        if self.parametric:
            g.append(ca.vec(C) - ca.vec(C_of))
        else:
            g.append(model.conditions_fn(tau_expr, Q_expr, sigma_expr, C, P))
        lbg.append(np.zeros(g[-1].shape[0]))
        ubg.append(np.zeros(g[-1].shape[0]))
        self.labels.append(("spline", g[-1].shape[0], None, None))
        self.lbg0, self.ubg0 = np.concatenate(lbg), np.concatenate(ubg)
        self.lbx, self.ubx = np.concatenate(lbx), np.concatenate(ubx)
        nlp = {"x": x, "f": J, "g": ca.vertcat(*g), "p": p}
        opts: dict[str, Any] = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": settings.max_iter,
            "ipopt.tol": settings.tol,
            "ipopt.acceptable_tol": settings.acceptable_tol,
        }
        if warm:
            # A tightening round starts from the last round's solution (:data:`_WARM_ROUND`).
            opts.update(_WARM_ROUND)
        self.warm = warm
        self.lam_x: np.ndarray | None = None
        self.lam_g: np.ndarray | None = None
        # Each block of g by what it is; the extra limit points by their segments.
        keys = ["waypoint"] + [k for k, _, _ in _LIMIT_KEYS if getattr(lim, k) is not None]
        if self.parametric or slots.size:
            keys.append(("probe", tuple(int(m) for m in slots)))
        keys += (["knot spacing"] if free_knots else []) + ["spline"]
        assert len(keys) == len(g)
        self.derivatives: dict[Any, tuple[Any, Any]] = {}
        if not self.parametric and _NLP_EVALUATION["free"] == "sx-blocks":
            if reuse is not None and reuse.model is model and reuse.free_knots == free_knots:
                if np.array_equal(reuse.tau0, tau0) and np.array_equal(reuse.Q0, Q0):
                    self.derivatives = reuse.derivatives
            self.solver = _block_solver(
                "reference_design", x, p, J, g, keys, opts, self.derivatives
            )
        else:
            self.solver = _nlpsol("reference_design", nlp, opts, free=not self.parametric)
        self.objective_fn = ca.Function("design_objective", [x, p], [J], ["x", "p"], ["J"])
        self.n_seg = n_seg
        self.start(tau0, Q0)

    def start(self, tau0: np.ndarray, Q0: np.ndarray) -> None:
        """Set the knot times and joint points to start from (the parameters when parametric)."""
        n = self.model.spec.n_joints
        self.tau0, self.Q0 = tau0, Q0
        x0 = [Q0[self.free_rows, :].ravel(order="F")]
        if self.free_knots:
            x0.append(tau0[self.movable])
        if self.free_T:
            x0.append(np.array([1.0]))
        if self.parametric:
            if np.array_equal(self._linear[0], tau0):
                A, b = self._linear[1:]
            else:
                A, b = self.model.linear_map(tau0, 1.0)
            segments, sc = self.model.corner_segments(tau0)
            if A.sparsity() != self.A_sparsity or segments != self.corner_segments:
                raise SolverError(  # pragma: no cover - _design_nlp keys on the structure
                    "the design NLP's structure does not match these knots"
                )
            pd, wt = self.model.target_fn.map(self.n_seg)(tau0[:-1], tau0[1:])
            self.p_base = np.concatenate(
                [
                    tau0,
                    np.asarray(A.nonzeros(), dtype=float),
                    np.asarray(ca.densify(b)).ravel(),
                    Q0[self.fixed_rows, :].ravel(order="F"),
                    sc,
                    np.asarray(pd).ravel(order="F"),
                    np.asarray(wt).ravel(order="F"),
                ]
            )
        else:
            self.p_base = np.zeros(0)
        self.p = self.parameters(())
        self.x0 = np.concatenate(x0)
        if self.lifted:
            n_coef = self.lbx.size - self.x0.size
            C0 = self.start_coefficients(np.pad(self.x0, (0, n_coef)), self.p)
            self.x0 = np.concatenate([self.x0, np.asarray(C0).ravel()])
        assert self.x0.size == self.lbx.size and n > 0

    def parameters(self, probes: Sequence[tuple[int, float]]) -> np.ndarray:
        """The parameter vector with the extra limit points ``probes`` (segment, fraction)."""
        s = np.full(self.n_seg, 0.5)
        for m, sp in probes:
            s[m] = sp
        return np.concatenate([self.p_base, s])

    def bounds(
        self, factors: dict[str, np.ndarray], probes: Sequence[tuple[int, float]] = ()
    ) -> tuple[np.ndarray, np.ndarray]:
        """lbg, ubg with each limit's rows scaled by its per-joint factor, and the extra limit
        points of the segments not in ``probes`` switched off."""
        lbg, ubg = self.lbg0.copy(), self.ubg0.copy()
        start = 0
        for _name, size, key, joint_of in self.labels:
            if key is not None and key in factors:
                f = factors[key][joint_of]
                lbg[start : start + size] *= f
                ubg[start : start + size] *= f
            start += size
        on = np.isin(self.probe_segments, [m for m, _ in probes])
        rows = self.probe_start + np.arange(self.probe_segments.size * self.probe_rows)
        off = rows[~np.repeat(on, self.probe_rows)]
        lbg[off], ubg[off] = -np.inf, np.inf
        return lbg, ubg

    def solve(
        self,
        x0: np.ndarray,
        factors: dict[str, np.ndarray],
        probes: Sequence[tuple[int, float]] = (),
        lam: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any], float]:
        """IPOPT from ``x0`` (and, for a warm NLP, the multipliers ``lam`` = (lam_x, lam_g));
        returns the solution, its constraint values, IPOPT's stats and the wall time, s."""
        lbg, ubg = self.bounds(factors, probes)
        warm: dict[str, Any] = {}
        if lam is not None:
            warm = {"lam_x0": lam[0], "lam_g0": lam[1]}
        t_start = time.perf_counter()
        sol = self.solver(
            x0=x0, p=self.parameters(probes), lbx=self.lbx, ubx=self.ubx, lbg=lbg, ubg=ubg,
            **warm,
        )
        wall = time.perf_counter() - t_start
        self.lam_x = np.asarray(sol["lam_x"]).ravel()
        self.lam_g = np.asarray(sol["lam_g"]).ravel()
        stats = self.solver.stats()
        if stats.get("return_status") in ("NonIpopt_Exception_Thrown", "User_Requested_Stop"):
            raise_if_interrupted()  # CasADi turned a Ctrl-C/SIGTERM into this status: re-raise it
        return np.asarray(sol["x"]).ravel(), np.asarray(sol["g"]).ravel(), stats, wall

    def multipliers_from(self, other: _DesignNLP) -> tuple[np.ndarray, np.ndarray]:
        """``other``'s last multipliers laid out for this NLP (same model and start, possibly
        fewer extra limit points: those new here start at zero)."""
        assert other.lam_x is not None and other.lam_g is not None
        lam_g = np.zeros(self.lbg0.size)
        a = self.probe_start
        lam_g[:a] = other.lam_g[:a]
        width = self.probe_rows
        for i, m in enumerate(other.probe_segments):
            (j,) = np.flatnonzero(self.probe_segments == m)
            lam_g[a + j * width : a + (j + 1) * width] = other.lam_g[
                a + i * width : a + (i + 1) * width
            ]
        tail = other.lbg0.size - (a + other.probe_segments.size * width)
        lam_g[lam_g.size - tail :] = other.lam_g[other.lam_g.size - tail :]
        return other.lam_x.copy(), lam_g

    def unpack(self, xopt: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        n = self.model.spec.n_joints
        Q = self.Q0.copy()
        nQ = self.free_rows.size * n
        Q[self.free_rows, :] = xopt[:nQ].reshape((self.free_rows.size, n), order="F")
        tau = self.tau0.copy()
        off = nQ
        if self.free_knots:
            tau[self.movable] = xopt[off : off + self.movable.size]
            off += self.movable.size
        sigma = float(xopt[off]) if self.free_T else 1.0
        return tau, Q, sigma

    def failure_hint(
        self,
        gval: np.ndarray,
        factors: dict[str, np.ndarray],
        probes: Sequence[tuple[int, float]] = (),
    ) -> str:
        """Which constraint IPOPT's last point violates most (and the limits active there)."""
        spec = self.model.spec
        lbg, ubg = self.bounds(factors, probes)
        viol = np.maximum(lbg - gval, gval - ubg)
        worst, worst_v = "none", 0.0
        active: list[str] = []
        start = 0
        for name, size, key, joint_of in self.labels:
            part = viol[start : start + size]
            v = float(np.max(part)) if size else 0.0
            if v > worst_v:
                worst, worst_v = name, v
            if key is not None and size:
                at = np.abs(gval[start : start + size]) >= (1 - 1e-6) * ubg[start : start + size]
                if at.any():
                    joints = sorted({int(jj) + 1 for jj in np.asarray(joint_of)[at]})
                    limit = getattr(spec.design.limits, key)
                    active.append(
                        f"[design.limits].{key} = {list(limit)} is reached at {int(at.sum())} "
                        f"sample points (joint {', '.join(map(str, joints))})"
                    )
            start += size
        if worst_v <= 1e-6:
            return (
                "no constraint is violated at the last point; try more iterations "
                "([design.solver].max_iter) or different weights"
            )
        hint = f"the {worst} constraint is violated by {worst_v:.3g} at IPOPT's last point"
        if active and worst not in ("velocity", "acceleration", "torque"):
            hint += "; meanwhile " + "; ".join(active) + ": that limit may be too tight"
        return hint


def _limit_ratios(
    spec: ProblemSpec, traj: Any, arm: Any
) -> tuple[dict[str, np.ndarray], list[tuple[int, float]]]:
    """Per limit key of ``[design.limits]``: max |value| / limit per joint on a dense grid (the
    simulation's sample time, both ends included); and the worst point (segment, fraction) of
    every segment where a limit is exceeded."""
    lim = spec.design.limits
    keys = [k for k, _, _ in _LIMIT_KEYS if getattr(lim, k) is not None]
    if not keys:
        return {}, []
    h = spec.simulation.sample_time_s
    t = np.arange(0.0, traj.duration + 0.5 * h, h)
    d = traj.derivatives(t, 2)
    values: dict[str, np.ndarray] = {}
    for key, nu in (("velocity_rad_s", 1), ("acceleration_rad_s2", 2)):
        if getattr(lim, key) is not None:
            values[key] = np.abs(d[nu]) / np.asarray(getattr(lim, key))
    if lim.torque_Nm is not None:
        tau = np.asarray(arm.inverse_dynamics.map(t.size)(d[0].T, d[1].T, d[2].T)).T
        values["torque_Nm"] = np.abs(tau) / np.asarray(lim.torque_Nm)
    ratios = {k: np.max(v, axis=0) for k, v in values.items()}
    worst = np.max(np.stack(list(values.values())), axis=(0, 2))  # per grid point
    knots = np.asarray(traj.knots, dtype=float)
    seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    probes = []
    for m in np.unique(seg[worst > 1.0 + LIMIT_RATIO_TOL]):
        sel = np.flatnonzero(seg == m)
        i = sel[int(np.argmax(worst[sel]))]
        probes.append((int(m), float((t[i] - knots[m]) / (knots[m + 1] - knots[m]))))
    return ratios, probes


def _limit_ratio(spec: ProblemSpec, traj: Any, arm: Any) -> float | None:
    """Largest |value| / limit of velocity, acceleration and torque on a dense grid."""
    ratios, _ = _limit_ratios(spec, traj, arm)
    return max(float(np.max(r)) for r in ratios.values()) if ratios else None


@functools.lru_cache(maxsize=8)
def _design_model(spec: ProblemSpec, method: str, rest_waypoint: tuple[int, ...]) -> _DesignModel:
    """The design model of a problem, method and knot structure, built once (with its
    parametric NLPs, :attr:`_DesignModel.nlps`)."""
    return _DesignModel(spec, method, rest_waypoint)


#: IPOPT's barrier parameter at the start of a tightening round with moving knots.
_WARM_MU_INIT = 1e-6

#: How far IPOPT pushes the start of a tightening round into the bounds (``bound_push``,
#: ``bound_frac`` and their ``slack_`` twins; IPOPT's default 1e-2), matched to the small
#: barrier parameter so that the slacks of the active limits start near the last solution.
_WARM_PUSH = 1e-6

#: IPOPT's options for a tightening round with moving knots. The round starts from the last
#: round's solution with a small barrier parameter and the slacks pushed only
#: :data:`_WARM_PUSH` into the bounds, but with IPOPT's own initialisation of the
#: multipliers (least squares). With barrier 1e-4 and IPOPT's default pushes (1e-2, as
#: before 2026-12-17) a round took 9-31 iterations, with these 5-20, to the same designs
#: (painting quintic 31 + 27 -> 20 + 10; welding quintic alone ends 3.0e-5 relative higher in J,
#: a neighbouring optimum; docs/benchmarks.md, NLP section). From the last multipliers with the
#: slacks pushed 1e-9 (``warm_start_init_point`` with barrier 1e-3, before 2026-12-16 22:00)
#: the first steps were long and cut short (norm 1e5, alpha 1e-4), and a round took 50-135
#: iterations, at times wandering off to another local optimum. With
#: ``"ipopt.warm_start_init_point": "yes"`` here a round also starts from the last multipliers.
_WARM_ROUND: dict[str, Any] = {
    "ipopt.mu_init": _WARM_MU_INIT,
    "ipopt.bound_push": _WARM_PUSH,
    "ipopt.bound_frac": _WARM_PUSH,
    "ipopt.slack_bound_push": _WARM_PUSH,
    "ipopt.slack_bound_frac": _WARM_PUSH,
}

#: Moving knots: the first solve has the extra limit points of the fixed placement it starts
#: from switched on (``SolverStats.probes`` of that design), where the knots start. A
#: tightening round adds points only in other segments, and one was usually needed there
#: again: welding quintic 3 rounds before, 2 with them.
_START_PROBES = True


def _warm_multipliers() -> bool:
    """Whether a tightening round with moving knots starts from the last multipliers."""
    return _WARM_ROUND.get("ipopt.warm_start_init_point") == "yes"


#: How the design NLP's functions are evaluated, for fixed and for moving knots: "mx"
#: (CasADi's MX virtual machine over the mapped SX pieces), "sx" (expanded to one SX graph,
#: ``expand=True``: each evaluation is cheaper, the build dearer) or, for moving knots only,
#: "sx-blocks" (expanded to SX, with IPOPT's derivative functions assembled from those of each
#: block of constraints, :func:`_block_solver`: the same values, a quarter of the build, and
#: a tightening round builds only its new block). Measured on painting (docs/benchmarks.md):
#: fixed knots solve in a few iterations, so the cheaper MX build wins; moving knots take
#: tens of iterations, so SX does. (CasADi's JIT of the SX functions made no difference to
#: the evaluations and took gcc tens of seconds: not used.)
_NLP_EVALUATION = {"fixed": "mx", "free": "sx-blocks"}


#: Moving knots: True sends the expanded NLP's objective and constraints through CasADi's
#: common subexpression elimination (``casadi.cse``) before their derivatives are taken
#: (painting quintic: 700 000 instead of 773 000 SX instructions in the derivative functions).
#: Off by default: with it the derivatives differ in rounding, which changed IPOPT's path
#: (welding quintic 175 instead of 116 iterations to another local optimum, J -2.6e-3
#: relative; painting cubic 79 instead of 91 to the same J) for callbacks only about 10 %
#: cheaper (docs/benchmarks.md, NLP section; ``benchmarks/design_nlp.py --variants
#: default,cse``).
_CSE_TERMS = False


def _nlpsol(name: str, nlp: dict[str, Any], opts: dict[str, Any], *, free: bool) -> Any:
    """IPOPT on the NLP, evaluated as :data:`_NLP_EVALUATION` says."""
    if _NLP_EVALUATION["free" if free else "fixed"] == "sx":
        opts = {**opts, "expand": True}
    return ca.nlpsol(name, "ipopt", nlp, opts)


def _block_solver(
    name: str,
    x: Any,
    p: Any,
    f: Any,
    g: Sequence[Any],
    keys: Sequence[Any],
    opts: dict[str, Any],
    derivatives: dict[Any, tuple[Any, Any]],
) -> Any:
    r"""IPOPT on the NLP min f(x, p) s.t. g(x, p) = vertcat(g), expanded to SX, with its
    derivative functions assembled from those of each block.

    CasADi's own Jacobian of g colours all rows together, and the rows of the process
    waypoints (each a sum over every segment, so dense in the coefficients) force many
    directions onto the sparse rest: on painting improved 1.6 s for the whole Jacobian
    against 0.2 s for the blocks one by one. So here each block ``g[i]`` gets its Jacobian
    and its term of the Lagrangian's Hessian, :math:`\nabla^2 (\lambda_i^\top g_i)`, as SX
    functions of their own, the objective its gradient and :math:`\nabla^2 (\lambda_f f)`;
    IPOPT's ``jac_g`` stacks the blocks' Jacobians and ``hess_lag`` adds the terms (upper
    triangle). ``derivatives`` maps a block's key (``keys[i]``) to its two functions: those
    found there are re-used (a tightening round of the same NLP with new extra limit points
    builds only the block of those), the others are built and added.
    """
    xs = ca.SX.sym("x", x.numel())
    ps = ca.SX.sym("p", p.numel())
    terms = ca.Function("design_nlp_terms", [x, p], [f, *g]).expand()
    out = terms(xs, ps)
    if _CSE_TERMS:  # one node per distinct subexpression (the same values)
        out = ca.cse(out)
    f_sx, g_sx = out[0], out[1:]
    lam_f = ca.SX.sym("lam_f")
    if "objective" not in derivatives:
        derivatives["objective"] = (
            ca.Function("design_grad_f", [xs, ps], [ca.gradient(f_sx, xs)], ["x", "p"],
                        ["grad_f_x"]),
            ca.Function("design_hess_f", [xs, ps, lam_f],
                        [ca.triu(ca.hessian(lam_f * f_sx, xs)[0])], ["x", "p", "lam_f"],
                        ["hess"]),
        )
    for key, gi in zip(keys, g_sx, strict=True):
        if key in derivatives:
            continue
        lam = ca.SX.sym("lam", gi.numel())
        tag = str(key[0] if isinstance(key, tuple) else key).replace(" ", "_")
        derivatives[key] = (
            ca.Function(f"design_jac_{tag}", [xs, ps], [ca.jacobian(gi, xs)], ["x", "p"],
                        ["jac"]),
            ca.Function(f"design_hess_{tag}", [xs, ps, lam],
                        [ca.triu(ca.hessian(ca.dot(lam, gi), xs)[0])], ["x", "p", "lam"],
                        ["hess"]),
        )
    xm, pm = ca.MX.sym("x", xs.numel()), ca.MX.sym("p", ps.numel())
    lf, lg = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", sum(gi.numel() for gi in g_sx))
    # f and g as functions of their own: an MX call of ``terms`` evaluates all its outputs,
    # so the gradient would evaluate every constraint and the Jacobian the objective too.
    f_fn = ca.Function("design_f", [xs, ps], [f_sx], ["x", "p"], ["f"])
    g_fn = ca.Function("design_g", [xs, ps], [ca.vertcat(*g_sx)], ["x", "p"], ["g"])
    grad_f, hess_f = derivatives["objective"]
    jac = [derivatives[k][0](xm, pm) for k in keys]
    hess = hess_f(xm, pm, lf)
    start = 0
    for key, gi in zip(keys, g_sx, strict=True):
        size = gi.numel()
        if size:
            hess = hess + derivatives[key][1](xm, pm, lg[start : start + size])
        start += size
    fns = {
        "grad_f": ca.Function("nlp_grad_f", [xm, pm], [f_fn(xm, pm), grad_f(xm, pm)],
                              ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [xm, pm], [g_fn(xm, pm), ca.vertcat(*jac)],
                             ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [xm, pm, lf, lg], [hess],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    }
    nlp = {"x": xs, "p": ps, "f": f_sx, "g": ca.vertcat(*g_sx)}
    return ca.nlpsol(name, "ipopt", nlp, {**opts, **fns})


def _design_nlp(
    model: _DesignModel,
    layout: KnotLayout,
    tau0: np.ndarray,
    Q0: np.ndarray,
    *,
    free_knots: bool,
    probe_segments: Sequence[int] = (),
    warm: bool = False,
    reuse: _DesignNLP | None = None,
) -> _DesignNLP:
    """The NLP to solve from (tau0, Q0): the model's parametric one when the knots and the
    duration are fixed (built once per knot structure, with an extra limit point in every
    segment); else one with extra limit points in ``probe_segments``."""
    if free_knots or model.spec.design.free_duration:
        return _DesignNLP(
            model, layout, tau0, Q0, free_knots=free_knots, probe_segments=probe_segments,
            warm=warm, reuse=reuse,
        )
    key = model.corner_segments(tau0)[0]
    nlp = model.nlps.get(key)
    if nlp is None:
        nlp = model.nlps[key] = _DesignNLP(model, layout, tau0, Q0, free_knots=False)
    else:
        nlp.start(tau0, Q0)
    return nlp


#: Seconds between two lines of :func:`design_reference`'s heartbeat during a long IPOPT solve.
HEARTBEAT_S = 10.0

class _Heartbeat(Heartbeat):
    """While the ``with`` block runs (an IPOPT solve), one line on stderr every ``interval_s``
    seconds (:class:`rcopt._heartbeat.Heartbeat`), in the style of rcopt's stage lines::

        [reference quintic] ... IPOPT still running after 10 s (optimized placement, limit round 1)

    Nothing is printed when the block ends first (a short solve), nor with ``interval_s``
    None; ``interval_s = 0`` prints a line at once. IPOPT runs in CasADi's C++ with Python's
    lock released, so the thread gets to run meanwhile.
    """

    def __init__(self, method: str, detail: str, interval_s: float | None) -> None:
        super().__init__(f"[reference {method}] ... IPOPT still running", f" ({detail})",
                         interval_s, name="rcopt-ipopt-heartbeat")


def _solve_design(
    model: _DesignModel,
    layout: KnotLayout,
    tau0: np.ndarray,
    Q0: np.ndarray,
    *,
    free_knots: bool,
    probes0: Sequence[tuple[int, float]] = (),
    placement: str = "",
    heartbeat_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float, SolverStats]:
    """Solve the design NLP from (tau0, Q0); knot times free within their parts if asked.

    The NLP meets the limits at its sample points. When the dense check
    (:func:`_limit_ratios`, the simulation's sample grid) exceeds a limit between them, the
    NLP is solved again from the last solution with the extra limit point of each offending
    segment switched on at its worst instant (for fixed knots the NLP is not rebuilt: those
    points are parameters; for moving knots it is built again with them, re-using the
    derivative functions of every other block, and started from the last round's solution
    with IPOPT's options :data:`_WARM_ROUND`); ``probes0`` are extra limit points switched
    on from the first solve (moving knots: those of the fixed design it starts from,
    :data:`_START_PROBES`); where a limit is
    still exceeded in a segment that already has such a point, that joint's limit is scaled
    by ``(1 - 1e-3) / ratio``.
    At most ``[design.solver].limit_rounds`` such rounds. Every ``heartbeat_s`` seconds of a
    solve a line on stderr says it is still running (:class:`_Heartbeat`; None: silent).
    """
    spec = model.spec
    n = spec.n_joints
    probes: list[tuple[int, float]] = list(probes0)
    nlp = _design_nlp(
        model, layout, tau0, Q0, free_knots=free_knots, probe_segments=[m for m, _ in probes]
    )
    f0 = float(nlp.objective_fn(nlp.x0, nlp.p))
    factors = {
        key: np.ones(n) for key, _, _ in _LIMIT_KEYS if getattr(spec.design.limits, key) is not None
    }
    x = nlp.x0
    lam = None
    iterations, wall, rounds = 0, 0.0, 0
    max_rounds = spec.design.solver.limit_rounds
    while True:
        what = f"{placement} placement" + (f", limit round {rounds}" if rounds else "")
        with _Heartbeat(model.method, what, heartbeat_s):
            xopt, gval, st, w = nlp.solve(x, factors, probes, lam)
        iterations += int(st.get("iter_count", 0))
        wall += w
        success = bool(st.get("success", False))
        if not success or not factors or rounds >= max_rounds:
            break
        tau, Q, sigma = nlp.unpack(xopt)
        traj = interpolate_layout(sigma * tau, Q, model.method, layout)
        ratios, worst = _limit_ratios(spec, traj, model.arm)
        if not worst:
            break
        probed = {m for m, _ in probes}
        new = [p for p in worst if p[0] not in probed]
        if len(new) < len(worst):
            for k, r in ratios.items():
                over = r > 1.0 + LIMIT_RATIO_TOL
                factors[k][over] *= (1.0 - 1e-3) / r[over]
        probes += new
        if not nlp.parametric and (new or not nlp.warm):
            # Moving knots: the next round is an NLP with the new extra limit points, started
            # from this one's solution (:data:`_WARM_ROUND`).
            last = nlp
            nlp = _design_nlp(
                model, layout, tau0, Q0, free_knots=free_knots,
                probe_segments=[m for m, _ in probes], warm=True, reuse=nlp,
            )
            lam = nlp.multipliers_from(last) if _warm_multipliers() else None
        elif nlp.warm and _warm_multipliers():
            lam = (nlp.lam_x, nlp.lam_g)
        x = xopt
        rounds += 1
    status = str(st.get("return_status", "unknown"))
    message = "" if success else nlp.failure_hint(gval, factors, probes)
    tau, Q, sigma = nlp.unpack(xopt)
    if nlp.free_T:
        # The trial must be a whole number of controller samples long.
        h = spec.simulation.sample_time_s
        sigma = round(sigma * spec.duration_s / h) * h / spec.duration_s
    stats = SolverStats(
        success=success,
        status=status,
        iterations=iterations,
        wall_s=wall,
        initial_objective=f0,
        message=message,
        limit_rounds=rounds,
        probes=tuple(probes),
    )
    return tau, Q, sigma, stats


def _check_path_reachable(spec: ProblemSpec) -> None:
    path = spec.path
    assert path is not None
    if spec.n_joints != 2:
        raise InputError(
            f"{spec.source}: [path] with {spec.n_joints} joints: the task-space path needs "
            "inverse kinematics, which rcopt provides analytically for two links; expected a "
            "two-link robot or a [joint_path]."
        )
    l1, l2 = spec.robot.lengths
    ik_two_link(
        np.asarray(path.waypoints),
        l1,
        l2,
        elbow=path.elbow,
        label=f"{spec.source}: [path].waypoints",
    )


def _check_solver_settings(spec: ProblemSpec) -> None:
    s = spec.design.solver
    if not s.min_knot_spacing_fraction < 1.0:
        raise InputError(
            f"{spec.source}: [design.solver].min_knot_spacing_fraction = "
            f"{s.min_knot_spacing_fraction!r}; expected a fraction below 1 of the nominal "
            "segment length."
        )
    lo, hi = s.time_scale_bounds
    if not (0.0 < lo <= 1.0 <= hi):
        raise InputError(
            f"{spec.source}: [design.solver].time_scale_bounds = [{lo!r}, {hi!r}]; expected "
            "[lower, upper] with 0 < lower <= 1 <= upper (the time scale 1 is the given "
            "duration)."
        )


def _check_limits_feasible(spec: ProblemSpec, layout: KnotLayout, Q0: np.ndarray) -> None:
    r"""Necessary conditions of the velocity and acceleration limits, checked before IPOPT.

    The joint values are fixed at the start, the end, both ends of every dwell and (when
    ``waypoint_tolerance_m = 0``) at the process waypoints' times. Between two such instants
    ``t_a < t_b`` joint j moves :math:`|\Delta q_j|`, which needs a velocity of at least
    :math:`|\Delta q_j| / (t_b - t_a)` somewhere; between two rests (zero velocity at both
    ends) it needs an acceleration of at least :math:`4 |\Delta q_j| / (t_b - t_a)^2`, from
    or to one rest :math:`2 |\Delta q_j| / (t_b - t_a)^2`.
    """
    lim = spec.design.limits
    if lim.velocity_rad_s is None and lim.acceleration_rad_s2 is None:
        return
    path = spec.path
    assert path is not None
    points = [(float(t), Q0[i], True) for i, t in enumerate(layout.t) if layout.fixed_knot[i]]
    if spec.design.waypoint_tolerance_m == 0:
        tc, wc = _process_corner_times(path, skip_dwells=True)
        if tc.size:
            if spec.robot.is_urdf:
                # the waypoints are breakpoints of the timed path: path_ik solved them
                qc = _urdf_path_ik(spec, tuple(float(t) for t in layout.t)).at_times(tc)
            else:
                l1, l2 = spec.robot.lengths
                qc = ik_two_link(wc, l1, l2, elbow=path.elbow, label="process waypoint")
            # the unwrapped branch closest to the reference's start values
            for t, q in zip(tc, qc, strict=True):
                k = int(np.argmin(np.abs(layout.t - t)))
                q = q + 2 * np.pi * np.round((Q0[k] - q) / (2 * np.pi))
                points.append((float(t), q, False))
    points.sort(key=lambda p: p[0])
    for (ta, qa, rest_a), (tb, qb, rest_b) in zip(points[:-1], points[1:], strict=True):
        dt = tb - ta
        if dt <= 1e-12:
            continue
        dq = np.abs(qb - qa)
        n_rest = int(rest_a) + int(rest_b)
        accel = {2: 4 * dq / dt**2, 1: 2 * dq / dt**2}.get(n_rest)
        for key, need, unit, what in (
            ("velocity_rad_s", dq / dt, "rad/s", "on average"),
            ("acceleration_rad_s2", accel, "rad/s^2",
             "at least (" + ("from rest to rest" if n_rest == 2 else "from or to rest") + ")"),
        ):
            limit = getattr(lim, key)
            if limit is None or need is None:
                continue
            bad = np.flatnonzero(need > np.asarray(limit) * (1 + 1e-9))
            if bad.size:
                j = int(bad[0])
                raise InputError(
                    f"{spec.source}: [design.limits].{key} = {list(limit)}; joint {j + 1} must "
                    f"move {dq[j]:.4g} rad between t = {ta:.4g} s and {tb:.4g} s (fixed by the "
                    f"path's waypoints, dwells and durations), which needs {need[j]:.4g} {unit} "
                    f"{what}; expected a limit of at least {need[j]:.4g} {unit} for joint "
                    f"{j + 1} (or longer [path].durations_s)."
                )


def _waypoint_error(spec: ProblemSpec, traj: Any, arm: Any, sigma: float) -> float:
    """Largest tool-tip distance from a process waypoint: at its time for a waypoint without a
    dwell, over the dwell window (simulation sample grid and both ends) for one with a dwell."""
    path = spec.path
    assert path is not None
    a, b = path.parts
    tc, wc = _process_corner_times(path, skip_dwells=True)
    ts = [sigma * tc]
    ws = [wc]
    h = spec.simulation.sample_time_s
    w_all = np.asarray(path.waypoints, dtype=float)
    for t0, t1, k in dwell_windows(path):
        if a <= k <= b:
            t = sigma * np.unique(np.concatenate([np.arange(t0, t1, h), [t1]]))
            ts.append(t)
            ws.append(np.broadcast_to(w_all[k], (t.size, w_all.shape[1])))
    t = np.concatenate(ts)
    if t.size == 0:
        return 0.0
    q = np.asarray(traj(t, 0)).reshape(t.size, -1)
    tips = np.asarray(arm.tip.map(t.size)(q.T)).T
    return float(np.max(np.linalg.norm(tips - np.concatenate(ws), axis=1)))


def design_reference(
    spec: ProblemSpec,
    method: str | None = None,
    *,
    placement: str | None = None,
    solve: bool = True,
    raise_on_failure: bool = True,
    reuse: Sequence[ReferenceDesign] = (),
    heartbeat_s: float | None = HEARTBEAT_S,
) -> ReferenceDesign:
    r"""Design the joint reference of a problem for one spline method and placement.

    The design NLP (IPOPT, exact Hessian, CasADi) minimises

    .. math::

        J = w_{path} \sum_p \iota_p \,\overline{|\mathrm{tip}(q_r(t)) - p_d(t)|^2}_p
          + w_{jerk} \sum_j \int \dddot q_{r,j}^2\,dt + w_T\,T

    over the joint points at the knots (and, for ``placement="optimized"``, the knot times
    inside each part), where :math:`p_d(t)` is the task path at constant speed within each
    part and :math:`\iota_p` its importance. For a URDF arm the tool tip is 3-D and the
    squared error adds the orientation's, :math:`w_R \lVert R(q_r) - R_d(t) \rVert_F^2`
    (:data:`ORIENTATION_WEIGHT_M2`, with :math:`R_d` the part's orientation and the slerp
    between two waypoints' as :func:`rcopt.ik.path_ik` has it); the joint limits of the URDF
    bound the joint points, and the NLP starts from :func:`rcopt.ik.path_ik` at the knots.
    Constraints: the process waypoints met at their
    times (exactly, or within ``[design].waypoint_tolerance_m``), the joint position, velocity,
    acceleration and torque limits of ``[design.limits]`` (torque through the nominal inverse
    dynamics with gravity) on the sample grid, rest at start and end (zero end velocities of
    every method; zero end accelerations too for "improved" and "quintic", by construction),
    and a minimum knot spacing. The correction-function conditions of "improved" hold by
    construction of :func:`rcopt.splines.interpolate_symbolic`.

    A dwell (``[path].dwell_s``) is a rest: its window is one segment of the knots
    (:func:`knot_layout`) on which the reference holds the waypoint's joint values, and each
    moving stretch between rests is its own spline from rest to rest
    (:func:`interpolate_layout`), so the tool stays at the waypoint with zero velocity over
    the whole dwell by construction, for every method (with ``[design].free_duration`` the
    time scale :math:`\sigma` stretches the dwells with the rest of the trial, so a dwell then
    lasts :math:`\sigma` ``dwell_s``). The velocity, acceleration and torque
    limits are checked again on a dense grid; where they are exceeded between the NLP's
    sample points, the NLP is solved again with those limits tightened
    (``[design.solver].limit_rounds``); ``ReferenceDesign.limits_met`` says whether they hold.

    Parameters
    ----------
    spec : ProblemSpec
        The problem.
    method : str, optional
        ``"cubic"``, ``"improved"`` or ``"quintic"`` (the design NLP) or ``"rational"`` (only
        with ``solve=False``; with the unit weights used here it equals the cubic B-spline on
        the same knots, since the paper's ref. [29] gives no rule for the weights); default:
        the first of ``[trajectory].methods``. Ignored for a ``[joint_path]`` problem.
    placement : {"uniform", "nonuniform", "optimized"}, optional
        Default: ``[trajectory].placement``. "optimized" starts from the better of the two
        others (returned in ``starts``) and lets IPOPT move the knots.
    solve : bool
        False: skip the NLP and interpolate inverse kinematics of the timed path at the knots
        (quick; the objective is still evaluated for cubic, improved and quintic).
    raise_on_failure : bool
        True (default): raise :class:`SolverError` when IPOPT fails. False: return the
        iterate IPOPT stopped at, with ``solver.success = False``, its status and message.
    reuse : sequence of ReferenceDesign
        For ``placement="optimized"``: designs of the fixed placements already made for this
        problem and method (e.g. the one in use), taken as starting points instead of being
        solved again.
    heartbeat_s : float or None
        While an IPOPT solve runs longer than this, s, a line on stderr every ``heartbeat_s``
        says it is still running (the optimized placement of a URDF arm can take minutes);
        default :data:`HEARTBEAT_S`; None: silent. A shorter solve prints nothing.

    Returns
    -------
    ReferenceDesign

    Raises
    ------
    InputError
        If a waypoint lies outside the workspace, a velocity or acceleration limit cannot be
        met between the path's fixed instants, or the combination is not supported.
    SolverError
        If IPOPT fails (and ``raise_on_failure``); the message names the constraint that
        cannot be met.
    """
    if spec.joint_path is not None:
        return _joint_path_design(spec.joint_path)
    path = spec.path
    assert path is not None
    method = spec.trajectory.methods[0] if method is None else method
    check_choice("method", method, SPLINE_METHODS)
    placement = spec.trajectory.placement if placement is None else placement
    check_choice("placement", placement, PLACEMENTS)
    if spec.robot.is_urdf and not solve:
        if placement == "optimized":
            raise InputError("placement = 'optimized' needs solve=True (IPOPT places the knots).")
        return _urdf_reference(spec, method, placement, solve)
    if not spec.robot.is_urdf:
        _check_path_reachable(spec)
    _check_solver_settings(spec)
    bounds = np.concatenate([[0.0], np.cumsum(path.durations_s)])
    if method == "rational":
        if solve or placement == "optimized":
            raise InputError(
                "method = 'rational' has no symbolic construction for the design NLP; expected "
                "solve=False with placement 'uniform' or 'nonuniform'."
            )
        layout = knot_layout(path, spec.trajectory.control_points, placement)
        x, q = _initial_points(spec, layout)
        return ReferenceDesign(
            method=method,
            placement=placement,
            knot_times=layout.t,
            joint_points=q,
            task_points=x,
            part_bounds_s=bounds,
            trajectory=interpolate_layout(layout.t, q, method, layout),
        )
    if placement == "optimized" and not solve:
        raise InputError("placement = 'optimized' needs solve=True (IPOPT places the knots).")

    def run(
        place: str, free: bool, start: ReferenceDesign | None = None
    ) -> ReferenceDesign:
        t_start = time.perf_counter()
        layout = knot_layout(path, spec.trajectory.control_points, place)
        model = _design_model(spec, method, tuple(int(k) for k in layout.rest_waypoint))
        if start is None:
            _, q0 = _initial_points(spec, layout)
            tau0, Q0 = layout.t, q0
        else:
            tau0, Q0 = start.knot_times.copy(), start.joint_points.copy()
        stats = None
        sigma = 1.0
        if solve:
            if start is None:
                _check_limits_feasible(spec, layout, Q0)
            probes0 = () if start is None or start.solver is None or not _START_PROBES else (
                start.solver.probes
            )
            tau0, Q0, sigma, stats = _solve_design(
                model, layout, tau0, Q0, free_knots=free, probes0=probes0,
                placement="optimized" if free else place, heartbeat_s=heartbeat_s,
            )
            if not stats.success and raise_on_failure:
                if stats.status == "NonIpopt_Exception_Thrown":
                    stats = dataclasses.replace(stats, message=(
                        "an exception outside IPOPT stopped it, most often an interrupt (Ctrl-C)"
                    ))
                raise SolverError(
                    f"{spec.source}: the reference design for method {method!r} failed: IPOPT "
                    f"returned {stats.status}; likely cause: {stats.message} (see "
                    "[design.limits] and [design].waypoint_tolerance_m).",
                    status=stats.status,
                )
        obj = model.objective(tau0, Q0, sigma)
        knots = sigma * tau0
        traj = interpolate_layout(knots, Q0, method, layout)
        obj = dataclasses.replace(
            obj,
            max_limit_ratio=_limit_ratio(spec, traj, model.arm),
            max_waypoint_error_m=_waypoint_error(spec, traj, model.arm, sigma),
        )
        tips = np.asarray(model.arm.tip.map(Q0.shape[0])(Q0.T)).T
        wall = time.perf_counter() - t_start
        return ReferenceDesign(
            method=method,
            placement=place if not free else "optimized",
            knot_times=knots,
            joint_points=Q0,
            task_points=tips,
            part_bounds_s=sigma * bounds,
            trajectory=traj,
            objective=obj,
            solver=stats,
            wall_s=wall,
        )

    if placement != "optimized":
        return run(placement, False)
    # Optimized: start from the better of the two fixed placements, so that IPOPT starts
    # feasible and can only improve on it.
    done = {
        r.placement: r
        for r in reuse
        if r.method == method and r.placement in ("uniform", "nonuniform") and r.solver is not None
    }
    nonuni = done.get("nonuniform") or run("nonuniform", False)
    uni = done.get("uniform") or run("uniform", False)
    best = nonuni
    if uni.objective is not None and nonuni.objective is not None:
        if uni.objective.total < nonuni.objective.total:
            best = uni
    usable = best.solver is None or best.solver.success
    if not usable:
        # Both fixed placements failed (only without raise_on_failure): report the better one.
        return dataclasses.replace(best, starts=(nonuni, uni))
    opt = run(best.placement, True, start=best)
    return dataclasses.replace(opt, starts=(nonuni, uni))


def reference_for(spec: ProblemSpec, method: str | None = None) -> Any:
    """A quick joint reference ``ref(t, nu)`` of a problem, without the design NLP.

    For a ``[path]`` problem: inverse kinematics of the timed path at the knots of
    ``[trajectory].placement`` ("optimized" falls back to "nonuniform"), interpolated by
    ``method``; see :func:`design_reference` for the designed one.
    """
    placement = spec.trajectory.placement
    if placement == "optimized":
        placement = "nonuniform"
    if spec.joint_path is None and not spec.robot.is_urdf:
        # design_reference(solve=False)'s trajectory without its design model (built for the
        # objective, the limit ratios and the tips, 0.3 s): the same knots and joint points
        method = spec.trajectory.methods[0] if method is None else method
        check_choice("method", method, SPLINE_METHODS)
        _check_path_reachable(spec)
        _check_solver_settings(spec)
        layout = knot_layout(spec.path, spec.trajectory.control_points, placement)
        _, q = _initial_points(spec, layout)
        return interpolate_layout(layout.t, q, method, layout)
    return design_reference(spec, method, placement=placement, solve=False).trajectory
