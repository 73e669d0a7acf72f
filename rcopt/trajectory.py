"""Reference design: from a task's path to a joint-space reference trajectory.

A task-space path (``[path]`` in the problem file) is split into the three parts of [1],
Section 5 (approach, process, retract). Each part receives its control points (knots of the
reference spline), the tool-tip positions at those knots are taken along the path at constant
speed within the part, inverse kinematics turns them into joint waypoints, and a spline method
of :mod:`rcopt.splines` interpolates them with the arm at rest at start and end.

Placement modes:

- ``"uniform"``: all knots equally spaced in time over the whole trial (the conventional scheme
  of [1], Figures 5-6); their number is the sum of ``[trajectory].control_points``.
- ``"nonuniform"``: ``control_points[p]`` equal segments within part p, so a part's density
  follows the task's importance (Figures 3-4 of [1]).

A joint-space reference (``[joint_path]``) is used as given: a chain of rest-to-rest quintic
moves :math:`s(u) = 10u^3 - 15u^4 + 6u^5`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from rcopt._validation import check_choice, check_scalar, check_vector
from rcopt.errors import InputError
from rcopt.problem import PLACEMENTS, SPLINE_METHODS, JointPathSpec, PathSpec, ProblemSpec

__all__ = [
    "Reference",
    "RestToRest",
    "ReferenceDesign",
    "ik_two_link",
    "knot_times",
    "sample_path",
    "design_reference",
    "reference_for",
]


class Reference(Protocol):
    """A joint reference: ``ref(t, nu)`` is the ``nu``-th time derivative, shape (len(t), n)."""

    def __call__(self, t: Any, nu: int = 0) -> np.ndarray: ...  # pragma: no cover


@dataclass(frozen=True)
class RestToRest:
    """A chain of rest-to-rest quintic moves through joint waypoints.

    Between waypoints :math:`y_k` and :math:`y_{k+1}`, over duration :math:`d_k`,

    .. math::

        q(t) = y_k + (y_{k+1} - y_k)\\, s(u), \\quad s(u) = 10u^3 - 15u^4 + 6u^5,
        \\quad u = (t - t_k)/d_k,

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


def ik_two_link(
    points: Any, l1: float, l2: float, *, elbow: str = "down", label: str = "waypoint"
) -> np.ndarray:
    """Analytic inverse kinematics of a two-link planar arm.

    .. math::

        c_2 = \\frac{x^2 + y^2 - l_1^2 - l_2^2}{2 l_1 l_2}, \\quad
        \\theta_2 = \\pm \\arccos c_2, \\quad
        \\theta_1 = \\operatorname{atan2}(y, x) - \\operatorname{atan2}(l_2 \\sin\\theta_2,
        l_1 + l_2 \\cos\\theta_2).

    ``elbow = "down"`` takes :math:`\\theta_2 < 0` (elbow below the line base-tip for a tip in
    front of the base), ``"up"`` the other branch.

    Parameters
    ----------
    points : array_like, shape (m, 2)
        Tool-tip positions (x, y), m.
    l1, l2 : float
        Link lengths, m.
    elbow : {"down", "up"}
        The branch.
    label : str
        What to call a point in error messages.

    Returns
    -------
    numpy.ndarray, shape (m, 2)
        Joint angles (theta1, theta2), rad, unwrapped along the path.

    Raises
    ------
    InputError
        If a point lies outside the annulus |l1 - l2| <= r <= l1 + l2 the arm can reach.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"points has shape {p.shape}; expected (m, 2) tool-tip positions in m.")
    check_choice("elbow", elbow, ("down", "up"))
    r2 = np.sum(p**2, axis=1)
    c2 = (r2 - l1**2 - l2**2) / (2 * l1 * l2)
    bad = np.flatnonzero((c2 > 1 + 1e-12) | (c2 < -1 - 1e-12))
    if bad.size:
        k = int(bad[0])
        r = float(np.sqrt(r2[k]))
        raise InputError(
            f"{label} {k} = ({p[k, 0]:g}, {p[k, 1]:g}) m is at distance {r:.4g} m from the base; "
            f"expected a point the arm can reach, {abs(l1 - l2):g} m <= r <= {l1 + l2:g} m."
        )
    c2 = np.clip(c2, -1.0, 1.0)
    sign = -1.0 if elbow == "down" else 1.0
    th2 = sign * np.arccos(c2)
    th1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(l2 * np.sin(th2), l1 + l2 * np.cos(th2))
    q = np.column_stack([th1, th2])
    return np.unwrap(q, axis=0)


def knot_times(
    durations: Sequence[float], control_points: Sequence[int], placement: str
) -> tuple[np.ndarray, np.ndarray]:
    """Knot times of the reference for a placement mode.

    Parameters
    ----------
    durations : sequence of 3 floats
        Durations of approach, process and retract, s.
    control_points : sequence of 3 ints
        Number of spline segments in each part (``"nonuniform"``); their sum is the number of
        segments for ``"uniform"``.
    placement : {"uniform", "nonuniform"}
        How to place them (``"optimized"`` is decided by the design NLP, not here).

    Returns
    -------
    t : numpy.ndarray, shape (n_knots,)
        Knot times, s, from 0 to the total duration.
    part : numpy.ndarray of int, shape (n_knots - 1,)
        Part index (0, 1, 2) of each segment, by its midpoint.
    """
    d = check_vector("durations", durations, size=3, positive=True)
    n = [int(check_scalar("control_points", c, integer=True)) for c in control_points]
    if len(n) != 3 or min(n) < 1:
        raise InputError(f"control_points = {list(control_points)}; expected 3 whole numbers >= 1.")
    check_choice("placement", placement, ("uniform", "nonuniform"))
    bounds = np.concatenate([[0.0], np.cumsum(d)])
    if placement == "uniform":
        t = np.linspace(0.0, bounds[-1], sum(n) + 1)
    else:
        pieces = [np.linspace(bounds[p], bounds[p + 1], n[p] + 1)[:-1] for p in range(3)]
        t = np.concatenate(pieces + [[bounds[-1]]])
    mid = 0.5 * (t[1:] + t[:-1])
    part = np.clip(np.searchsorted(bounds, mid, side="right") - 1, 0, 2)
    return t, part


def _polyline_at(points: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Points at the given fractions (0..1) of a polyline's arc length."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return np.repeat(points[:1], len(fraction), axis=0)
    target = np.clip(fraction, 0.0, 1.0) * s[-1]
    return np.column_stack([np.interp(target, s, points[:, j]) for j in range(points.shape[1])])


def sample_path(path: PathSpec, t: np.ndarray) -> np.ndarray:
    """Tool-tip positions at times ``t`` along ``path``, at constant speed within each part.

    Parameters
    ----------
    path : PathSpec
        The task-space path with its parts and their durations.
    t : array_like, shape (m,)
        Times in [0, T], s.

    Returns
    -------
    numpy.ndarray, shape (m, 2)
        Positions (x, y), m.
    """
    w = np.asarray(path.waypoints, dtype=float)
    a, b = path.parts
    parts = [w[: a + 1], w[a : b + 1], w[b:]]
    bounds = np.concatenate([[0.0], np.cumsum(path.durations_s)])
    t = np.asarray(t, dtype=float)
    out = np.empty((t.size, 2))
    which = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, 2)
    for p in range(3):
        sel = which == p
        frac = (t[sel] - bounds[p]) / (bounds[p + 1] - bounds[p])
        out[sel] = _polyline_at(parts[p], frac)
    return out


@dataclass(frozen=True)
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
    task_points : numpy.ndarray or None, shape (n_knots, 2)
        Tool-tip waypoints at the knots, m (None for a joint path).
    part_bounds_s : numpy.ndarray, shape (4,) or None
        Start of approach, process, retract and the end, s.
    trajectory : Reference
        The reference itself, ``trajectory(t, nu)``.
    """

    method: str
    placement: str
    knot_times: np.ndarray
    joint_points: np.ndarray
    task_points: np.ndarray | None
    part_bounds_s: np.ndarray | None
    trajectory: Any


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


def design_reference(
    spec: ProblemSpec, method: str | None = None, *, placement: str | None = None
) -> ReferenceDesign:
    """Build the joint reference of a problem for one spline method and placement.

    Parameters
    ----------
    spec : ProblemSpec
        The problem.
    method : str, optional
        One of ``"cubic"``, ``"improved"``, ``"quintic"``, ``"rational"``; default: the first of
        ``[trajectory].methods``. Ignored for a ``[joint_path]`` problem.
    placement : {"uniform", "nonuniform"}, optional
        Default: ``[trajectory].placement``.

    Returns
    -------
    ReferenceDesign
    """
    if spec.joint_path is not None:
        return _joint_path_design(spec.joint_path)
    path = spec.path
    assert path is not None
    method = spec.trajectory.methods[0] if method is None else method
    check_choice("method", method, SPLINE_METHODS)
    placement = spec.trajectory.placement if placement is None else placement
    check_choice("placement", placement, PLACEMENTS)
    if placement == "optimized":
        raise InputError(
            "placement = 'optimized' is decided by the design NLP; expected 'uniform' or "
            "'nonuniform' here."
        )
    if spec.n_joints != 2:
        raise InputError(
            f"[path] with {spec.n_joints} joints: the task-space path needs inverse kinematics, "
            "which rcopt provides analytically for two links; expected a two-link robot or a "
            "[joint_path]."
        )
    # Every part's corner waypoints must be reachable, not only the sampled points.
    l1, l2 = spec.robot.lengths
    ik_two_link(
        np.asarray(path.waypoints),
        l1,
        l2,
        elbow=path.elbow,
        label=f"{spec.source}: [path].waypoints",
    )
    t, _ = knot_times(path.durations_s, spec.trajectory.control_points, placement)
    x = sample_path(path, t)
    q = ik_two_link(x, l1, l2, elbow=path.elbow, label="knot point")
    from rcopt.splines import interpolate  # noqa: PLC0415  (splines land beside this module)

    traj = interpolate(t, q, method=method)
    bounds = np.concatenate([[0.0], np.cumsum(path.durations_s)])
    return ReferenceDesign(
        method=method,
        placement=placement,
        knot_times=t,
        joint_points=q,
        task_points=x,
        part_bounds_s=bounds,
        trajectory=traj,
    )


def reference_for(spec: ProblemSpec, method: str | None = None) -> Any:
    """The joint reference ``ref(t, nu)`` of a problem (see :func:`design_reference`)."""
    return design_reference(spec, method).trajectory
