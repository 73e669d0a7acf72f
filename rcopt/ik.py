r"""Inverse kinematics of a spatial arm along a task path, as one NLP re-solved point by point.

A URDF arm's task path (``[path]`` with (x, y, z) waypoints and a tool orientation per part) is
turned into joint points by solving, at each point k of the path in order,

.. math::

    q_k = \arg\min_q \tfrac12 \lVert q - q_{k-1} \rVert^2
    \quad\text{s.t.}\quad p(q) = p_k, \quad
    \tfrac12 \operatorname{vee}(R_k^\top R(q) - R(q)^\top R_k) = 0, \quad
    q_{\min} \le q \le q_{\max},

with :math:`p, R` the tool's position and orientation (``tip``, ``tip_rotation``), the joint limits
of the URDF, and :math:`q_{k-1}` the previous point's solution (the start configuration for the
first). The NLP (:class:`PoseIk`) is built once, with the target pose and :math:`q_{k-1}` as
parameters, and re-solved warm-started from :math:`q_{k-1}`: the penalty on the joint change keeps
the configuration branch (shoulder, elbow, wrist) that the start configuration picks, and on a
redundant arm it resolves the redundancy by the least joint motion. Two Newton steps on the six
equality constraints polish IPOPT's answer to machine precision.

The orientation constraint vanishes at :math:`R = R_k` and at rotations by pi away from it; the
solution is therefore checked with the rotation angle between :math:`R(q_k)` and :math:`R_k`,
:math:`2 \arcsin(\lVert R - R_k \rVert_F / \sqrt 8)`, which is accurate for small angles.

Refused, with one line naming the point (an :class:`rcopt.errors.InputError`, exit code 2 from
the CLI):

- an unreachable point (no configuration within the joint limits has the pose; the message gives
  how close the arm gets, from a second, least-squares NLP). Where the first NLP stops at a local
  infeasibility, the point is solved again from that closest configuration, which Gauss-Newton
  steps first take onto the pose when it is reachable,
- a singular point, where the smallest singular value of the 6 x n tool Jacobian is below a
  threshold (``[path].min_singular_value``),
- a branch change between consecutive points: a joint step larger than the linearisation bound
  :math:`2 \lVert \Delta x \rVert / \sigma_{\min}` allows.

:func:`path_ik` applies this to the timed path of a problem file (:func:`rcopt.path.timed_path`),
with points every ``[path].ik_step_m`` along each move so that a singularity between waypoints
is found too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rcopt._validation import check_scalar, check_vector
from rcopt.errors import InputError
from rcopt.path import timed_path
from rcopt.problem import ProblemSpec

__all__ = ["IkResult", "PoseIk", "PathIk", "path_ik", "rpy_matrix", "rotation_angle"]

#: Names of the three parts of a path, in order.
PART_NAMES = ("approach", "process", "retract")


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles, ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Parameters
    ----------
    rpy : array_like, shape (3,)
        Roll, pitch, yaw, rad.

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Examples
    --------
    >>> np.round(rpy_matrix([0.0, np.pi / 2, 0.0]) @ [0.0, 0.0, 1.0], 12)  # z turned onto x
    array([1., 0., 0.])
    """
    r, p, y = check_vector("rpy", rpy, size=3)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rotation_angle(R: np.ndarray, R_d: np.ndarray) -> float:
    r"""Angle of the rotation between ``R`` and ``R_d``, rad.

    .. math::

        \theta = 2 \arcsin\left(\lVert R - R_d \rVert_F / \sqrt 8\right),

    exact for rotation matrices (:math:`\lVert R - R_d \rVert_F = 2\sqrt2 \sin(\theta/2)`)
    and, unlike the arccos of the trace, accurate for small angles.
    """
    d = float(np.linalg.norm(np.asarray(R, dtype=float) - np.asarray(R_d, dtype=float)))
    return 2.0 * float(np.arcsin(min(1.0, d / np.sqrt(8.0))))


@dataclass(frozen=True, kw_only=True)
class IkResult:
    """Joint points of a sequence of tool poses (:meth:`PoseIk.solve`)."""

    q: np.ndarray
    """Joint points, rad, shape (m, n_joints)."""
    position_error_m: np.ndarray
    """Distance of the tool from each target position, m, shape (m,)."""
    orientation_error_rad: np.ndarray
    """Angle between the tool's and each target orientation, rad, shape (m,)."""
    min_singular_value: np.ndarray
    """Smallest singular value of the 6 x n tool Jacobian at each point, shape (m,)."""
    success: bool
    """Every point solved, none singular, no branch change."""
    status: tuple[str, ...]
    """IPOPT's return_status per solve (a point solved again from its closest configuration
    has two)."""
    stats: dict[str, Any] = field(default_factory=dict)
    """``iterations`` (IPOPT iterations in all) and ``solves``."""


class PoseIk:
    """The inverse-kinematics NLP of one tool pose, built once and re-solved with parameters.

    Parameters
    ----------
    arm : rcopt.urdf.UrdfArm
        A spatial arm with ``tip``, ``tip_rotation`` and ``tool_jacobian`` (and ``limits``).
    lower, upper : array_like, shape (n_joints,), optional
        Joint limits, rad; default: the arm's ``limits`` (the URDF's).
    tol : float
        IPOPT's tolerance.
    max_iter : int
        IPOPT's iteration limit per point.

    Examples
    --------
    >>> from rcopt.problem import problems_dir
    >>> from rcopt.urdf import urdf_arm
    >>> arm = urdf_arm(problems_dir() / "robots" / "ur5.urdf")
    >>> ik = PoseIk(arm)
    >>> q_true = np.array([0.3, -1.2, 1.5, -1.0, 1.2, 0.4])
    >>> p, R = np.asarray(arm.tip(q_true)).ravel(), np.asarray(arm.tip_rotation(q_true))
    >>> res = ik.solve([p], [R], q_true + 0.05)
    >>> bool(np.allclose(res.q[0], q_true, atol=1e-9))
    True
    """

    def __init__(
        self,
        arm: Any,
        lower: Any = None,
        upper: Any = None,
        *,
        tol: float = 1e-12,
        max_iter: int = 200,
    ) -> None:
        n = arm.n_joints
        limits = getattr(arm, "limits", None)
        lo = np.asarray(limits.lower if lower is None else lower, dtype=float)
        hi = np.asarray(limits.upper if upper is None else upper, dtype=float)
        if lo.shape != (n,) or hi.shape != (n,) or np.any(lo > hi):
            raise InputError(
                f"joint limits lower = {lo.tolist()}, upper = {hi.tolist()}; expected {n} "
                "entries each with lower <= upper."
            )
        self.arm, self.n, self.lower, self.upper = arm, n, lo, hi
        self._iterations = 0
        q = ca.SX.sym("q", n)
        p_d = ca.SX.sym("p_d", 3)
        R_d = ca.SX.sym("R_d", 3, 3)
        q_prev = ca.SX.sym("q_prev", n)
        w_rot = ca.SX.sym("w_rot")
        p = arm.tip(q)
        R = arm.tip_rotation(q)
        S = ca.mtimes(R_d.T, R) - ca.mtimes(R.T, R_d)
        e_rot = 0.5 * ca.vertcat(S[2, 1], S[0, 2], S[1, 0])
        c = ca.vertcat(p - p_d, e_rot)
        # tr(R_d^T R) = 1 + 2 cos(angle): kept >= 0 (an angle below 120 degrees) so that the
        # rotations by pi, where e_rot vanishes too, are not solutions; inactive at R = R_d.
        trace = ca.trace(ca.mtimes(R_d.T, R))
        params = ca.vertcat(p_d, ca.reshape(R_d, 9, 1), q_prev)
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.constr_viol_tol": tol,
            "ipopt.max_iter": int(max_iter),
        }
        dq = q - q_prev
        self._solver = ca.nlpsol(
            "pose_ik",
            "ipopt",
            {"x": q, "f": 0.5 * ca.dot(dq, dq), "g": ca.vertcat(c, trace), "p": params},
            opts,
        )
        self._lbg = np.r_[np.zeros(6), 0.0]
        self._ubg = np.r_[np.zeros(6), np.inf]
        # Least squares: how close the arm gets to an unreachable pose, with |R - R_d|_F^2 =
        # 2 (3 - tr) weighted by w_rot (m^2 per unit) on the orientation and a small pull
        # towards q_prev so that the minimiser is unique.
        ls = ca.dot(p - p_d, p - p_d) + w_rot * 2 * (3 - trace) + 1e-8 * ca.dot(dq, dq)
        self._closest = ca.nlpsol(
            "pose_ik_closest",
            "ipopt",
            {"x": q, "f": ls, "p": ca.vertcat(params, w_rot)},
            {**opts, "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10},
        )
        self._residual = ca.Function(
            "pose_ik_residual",
            [q, p_d, R_d],
            [c, ca.jacobian(c, q)],
            ["q", "p_d", "R_d"],
            ["c", "dc_dq"],
        )

    def _polish(self, q: np.ndarray, p_d: np.ndarray, R_d: np.ndarray) -> np.ndarray:
        """Two minimum-norm Newton steps on the pose constraints (kept inside the limits)."""
        for _ in range(2):
            c, J = (np.asarray(v, dtype=float) for v in self._residual(q, p_d, R_d))
            step = np.linalg.lstsq(J, -c.ravel(), rcond=1e-10)[0]
            q = np.clip(q + step, self.lower, self.upper)
        return q

    def _solve_one(
        self, par: np.ndarray, x0: np.ndarray, p_d: np.ndarray, R_d: np.ndarray, status: list
    ) -> tuple[np.ndarray, float, float]:
        """One solve from ``x0``, polished: ``(q, position error, orientation error)``."""
        sol = self._solver(
            x0=x0, p=par, lbx=self.lower, ubx=self.upper, lbg=self._lbg, ubg=self._ubg
        )
        st = self._solver.stats()
        status.append(str(st["return_status"]))
        self._iterations += int(st.get("iter_count", 0))
        q = self._polish(np.asarray(sol["x"], dtype=float).ravel(), p_d, R_d)
        pos = np.asarray(self.arm.tip(q), dtype=float).ravel()
        R = np.asarray(self.arm.tip_rotation(q), dtype=float)
        return q, float(np.linalg.norm(pos - p_d)), rotation_angle(R, R_d)

    def closest(self, p_d: Any, R_d: Any, q_prev: Any) -> tuple[np.ndarray, float, float]:
        """The configuration closest to the pose within the limits.

        Returns ``(q, distance_m, angle_rad)``: the configuration, and how far its tool is from
        the position and the orientation asked.
        """
        p_d, R_d, q_prev = _pose_args(self.n, p_d, R_d, q_prev)
        par = np.concatenate([p_d, R_d.ravel(order="F"), q_prev, [0.01]])
        sol = self._closest(x0=q_prev, p=par, lbx=self.lower, ubx=self.upper)
        q_ls = np.asarray(sol["x"], dtype=float).ravel()
        # The least squares is weighted and pulled towards q_prev, so for a reachable pose it
        # stops micrometres or microradians short of it: Gauss-Newton steps close the gap.
        # Their result is kept only where it reaches the pose (1e-12 m and rad); otherwise the
        # least-squares configuration is the closest in its own metric.
        q_gn = self._gauss_newton(q_ls, p_d, R_d)
        out = []
        for q in (q_gn, q_ls):
            pos = np.asarray(self.arm.tip(q), dtype=float).ravel()
            R = np.asarray(self.arm.tip_rotation(q), dtype=float)
            out.append((q, float(np.linalg.norm(pos - p_d)), rotation_angle(R, R_d)))
        return out[0] if out[0][1] <= 1e-12 and out[0][2] <= 1e-12 else out[1]

    def _gauss_newton(
        self, q: np.ndarray, p_d: np.ndarray, R_d: np.ndarray, steps: int = 20
    ) -> np.ndarray:
        """Minimum-norm Gauss-Newton steps on the pose residual, kept inside the limits.

        Quadratic convergence where the Jacobian has full row rank; the steps stop where the
        residual stops falling, and the configuration with the smallest residual is returned.
        """
        best, best_r = q, np.inf
        for _ in range(steps):
            c, J = (np.asarray(v, dtype=float) for v in self._residual(q, p_d, R_d))
            r = float(np.linalg.norm(c))
            if r >= best_r:
                break
            best, best_r = q, r
            if r < 1e-15:
                break
            step = np.linalg.lstsq(J, -c.ravel(), rcond=1e-10)[0]
            q = np.clip(q + step, self.lower, self.upper)
        return best

    def solve(
        self,
        positions: Any,
        rotations: Any,
        q_start: Any,
        *,
        labels: Sequence[str] | None = None,
        min_singular_value: float = 0.0,
        position_tol_m: float = 1e-9,
        orientation_tol_rad: float = 1e-9,
        check_branch: bool = True,
    ) -> IkResult:
        """Solve the poses in order, each warm-started from the one before.

        Parameters
        ----------
        positions : array_like, shape (m, 3)
            Target tool positions, m.
        rotations : array_like, shape (m, 3, 3)
            Target tool orientations (rotation matrices, base frame).
        q_start : array_like, shape (n_joints,)
            Start configuration: the first pose is solved from it (it picks the branch).
        labels : sequence of str, optional
            What to call each pose in error messages (default ``"pose k"``).
        min_singular_value : float
            Refuse a pose whose tool Jacobian's smallest singular value is below this.
        position_tol_m, orientation_tol_rad : float
            Largest accepted pose error; a larger one counts as unreachable.
        check_branch : bool
            Refuse a joint step between consecutive poses above the linearisation bound.

        Returns
        -------
        IkResult

        Raises
        ------
        InputError
            If a pose is unreachable within the joint limits, singular, or the branch changes;
            the message names the pose.
        """
        P = np.asarray(positions, dtype=float)
        Rs = np.asarray(rotations, dtype=float)
        m = len(P)
        if P.ndim != 2 or P.shape[1] != 3 or Rs.shape != (m, 3, 3):
            raise InputError(
                f"positions has shape {P.shape} and rotations {Rs.shape}; expected (m, 3) and "
                "(m, 3, 3)."
            )
        names = [f"pose {k}" for k in range(m)] if labels is None else list(labels)
        q_prev = check_vector("q_start", q_start, size=self.n)
        lo_ok = np.all(q_prev >= self.lower - 1e-12) and np.all(q_prev <= self.upper + 1e-12)
        if not lo_ok:
            raise InputError(
                f"q_start = {np.round(q_prev, 6).tolist()} rad; expected a configuration within "
                f"the joint limits {self.lower.tolist()} .. {self.upper.tolist()}."
            )
        sigma_min = float(check_scalar("min_singular_value", min_singular_value, nonnegative=True))
        Q = np.zeros((m, self.n))
        pos_err, rot_err, sv = np.zeros(m), np.zeros(m), np.zeros(m)
        status: list[str] = []
        self._iterations = 0
        for k in range(m):
            par = np.concatenate([P[k], Rs[k].ravel(order="F"), q_prev])
            q, perr, rerr = self._solve_one(par, q_prev, P[k], Rs[k], status)
            if perr > position_tol_m or rerr > orientation_tol_rad:
                # IPOPT can stop at a local infeasibility from a start far from the pose:
                # start again from the closest configuration (least squares, then Gauss-Newton
                # steps to the pose itself where it is reachable).
                q_ls, dist, ang = self.closest(P[k], Rs[k], q_prev)
                reached = dist <= position_tol_m and ang <= orientation_tol_rad
                q, perr, rerr = self._solve_one(par, q_ls, P[k], Rs[k], status)
                if (perr > position_tol_m or rerr > orientation_tol_rad) and reached:
                    # The re-solve left the pose that the closest configuration reaches.
                    q, perr, rerr = q_ls, dist, ang
                if perr > position_tol_m or rerr > orientation_tol_rad:
                    raise InputError(
                        f"{names[k]}: not reachable by the arm within its joint limits with the "
                        f"tool orientation asked (IPOPT: {status[-1]}; the closest pose is "
                        f"{dist:.3g} m and {ang:.3g} rad away); expected a pose in the arm's "
                        f"workspace, within {position_tol_m:g} m and {orientation_tol_rad:g} "
                        "rad."
                    )
            pos_err[k], rot_err[k] = perr, rerr
            J = np.asarray(self.arm.tool_jacobian(q), dtype=float)
            sv[k] = np.linalg.svd(J, compute_uv=False)[-1] if self.n >= 6 else 0.0
            if sv[k] < sigma_min:
                raise InputError(
                    f"{names[k]}: the arm is singular there (smallest singular value of the "
                    f"tool Jacobian {sv[k]:.3g} < [path].min_singular_value = {sigma_min:g}, at "
                    f"q = {np.round(q, 3).tolist()} rad); expected a path that stays away from "
                    "singular configurations."
                )
            if check_branch and k > 0:
                dx = np.concatenate([P[k] - P[k - 1], [rotation_angle(Rs[k], Rs[k - 1])]])
                bound = 2.0 * np.linalg.norm(dx) / max(min(sv[k], sv[k - 1]), 1e-12) + 1e-6
                step = float(np.linalg.norm(q - Q[k - 1]))
                if step > bound:
                    raise InputError(
                        f"{names[k]}: the configuration jumps by {step:.3g} rad from "
                        f"{names[k - 1]} (more than the {bound:.3g} rad a tool step of "
                        f"{np.linalg.norm(dx):.3g} allows): the branch changed; expected a path "
                        "the arm follows in one configuration branch."
                    )
            Q[k] = q
            q_prev = q
        return IkResult(
            q=Q,
            position_error_m=pos_err,
            orientation_error_rad=rot_err,
            min_singular_value=sv,
            success=True,
            status=tuple(status),
            stats={"iterations": self._iterations, "solves": len(status)},
        )


def _pose_args(n: int, p_d: Any, R_d: Any, q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = check_vector("p_d", p_d, size=3)
    R = np.asarray(R_d, dtype=float)
    if R.shape != (3, 3):
        raise InputError(f"R_d has shape {R.shape}; expected a (3, 3) rotation matrix.")
    return p, R, check_vector("q", q, size=n)


@dataclass(frozen=True, kw_only=True)
class PathIk:
    """The joint points of a problem's 3-D task path (:func:`path_ik`)."""

    t: np.ndarray
    """Times of the points along the timed path, s, shape (m,)."""
    q: np.ndarray
    """Joint points, rad, shape (m, n_joints)."""
    positions: np.ndarray
    """Tool positions asked, m, shape (m, 3)."""
    rotations: np.ndarray
    """Tool orientations asked, shape (m, 3, 3)."""
    waypoint: np.ndarray
    """Index of the waypoint a point sits at, or -1 for a point between waypoints, shape (m,)."""
    ik: IkResult
    """The solve, with its pose errors and singular values."""

    def at_times(self, t: Any) -> np.ndarray:
        """The joint points solved at times ``t`` (each one of :attr:`t`), shape (m, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        j = np.clip(np.searchsorted(self.t, t), 0, self.t.size - 1)
        j_left = np.clip(j - 1, 0, self.t.size - 1)
        j = np.where(np.abs(self.t[j_left] - t) < np.abs(self.t[j] - t), j_left, j)
        if np.any(np.abs(self.t[j] - t) > 1e-9 * max(1.0, float(self.t[-1]))):
            raise InputError("at_times: a time that was not solved; pass it to path_ik(times=...).")
        return self.q[j]

    @property
    def waypoint_q(self) -> np.ndarray:
        """The joint points of the path's waypoints, in order, shape (n_waypoints, n_joints)."""
        idx = self.waypoint
        keep = np.flatnonzero(idx >= 0)
        first = keep[np.r_[True, np.diff(idx[keep]) != 0]]
        return self.q[first]


def path_rotations(spec: ProblemSpec) -> np.ndarray:
    """The tool orientation of each waypoint: its part's (a boundary waypoint takes the process
    part's), shape (n_waypoints, 3, 3)."""
    path = spec.path
    if path is None or path.orientation_rpy_rad is None:
        raise InputError(
            f"{spec.source}: [path].orientation_rpy_rad is missing; expected a 3-D path with "
            "the tool's orientation per part (a URDF arm)."
        )
    a, b = path.parts
    m = len(path.waypoints)
    owner = np.where(np.arange(m) < a, 0, np.where(np.arange(m) <= b, 1, 2))
    R_part = [rpy_matrix(o) for o in path.orientation_rpy_rad]
    return np.stack([R_part[int(p)] for p in owner])


def path_ik(spec: ProblemSpec, arm: Any, *, times: Any = None) -> PathIk:
    """Inverse kinematics of a problem's 3-D task path (see the module docstring).

    The points are the breakpoints of the timed path (:func:`rcopt.path.timed_path`: the
    waypoints, each dwell's ends), points every ``[path].ik_step_m`` or closer along each move,
    and ``times``; along a move the position is interpolated linearly and the orientation by
    slerp between the orientations of its two waypoints. They are solved in time order, each
    from the one before.

    Parameters
    ----------
    spec : ProblemSpec
        A problem with a URDF arm and a ``[path]``.
    arm : rcopt.urdf.UrdfArm
        The controller's model of the arm (:func:`rcopt.arms.model_arm`).
    times : array_like, optional
        More times in [0, T] to solve at (e.g. the knots of the reference), s.

    Returns
    -------
    PathIk

    Raises
    ------
    InputError
        Naming the file and the waypoint (or the move between two waypoints) that is
        unreachable, singular or changes the branch.
    """
    path = spec.path
    if path is None or not spec.robot.is_urdf:
        raise InputError(
            f"{spec.source}: path_ik needs a URDF arm ([robot].urdf) and a [path]; a planar "
            "arm's path is solved by rcopt.path.ik_two_link."
        )
    R_way = path_rotations(spec)
    tb, pb, idx = timed_path(path)
    T = float(tb[-1])
    # Times: the breakpoints, the dense points of each move, and the extra times.
    ts = [tb]
    for i in range(len(tb) - 1):
        if idx[i] != idx[i + 1]:
            count = int(np.ceil(np.linalg.norm(pb[i + 1] - pb[i]) / path.ik_step_m))
            ts.append(tb[i] + (tb[i + 1] - tb[i]) * np.arange(1, count) / count)
    if times is not None:
        extra = np.atleast_1d(np.asarray(times, dtype=float))
        if (
            extra.ndim != 1
            or np.any(~np.isfinite(extra))
            or np.any(extra < 0)
            or np.any(extra > T * (1 + 1e-12))
        ):
            raise InputError(f"times = {extra.tolist()}; expected times in [0, {T:g}] s.")
        ts.append(np.minimum(extra, T))
    t_all = np.sort(np.concatenate(ts))
    t_all = t_all[np.r_[True, np.diff(t_all) > 1e-12 * max(T, 1.0)]]

    def at(p: np.ndarray) -> str:
        return "(" + ", ".join(f"{c:.4g}" for c in p) + ") m"

    P, R, W, labels = [], [], [], []
    for t in t_all:
        i = int(np.clip(np.searchsorted(tb, t, side="right") - 1, 0, len(tb) - 2))
        k0, k1 = int(idx[i]), int(idx[i + 1])
        span = tb[i + 1] - tb[i]
        s = 0.0 if span <= 0 else float(np.clip((t - tb[i]) / span, 0.0, 1.0))
        near = 1e-12 * max(T, 1.0)
        if abs(t - tb[i]) <= near or k0 == k1:
            s, k1 = 0.0, k0
        elif abs(t - tb[i + 1]) <= near:
            s, k0 = 0.0, k1
        P.append(pb[i] + s * (pb[i + 1] - pb[i]) if k0 != k1 else pb[np.flatnonzero(idx == k0)[0]])
        if k0 == k1:
            R.append(R_way[k0])
            W.append(k0)
            part = PART_NAMES[_part_of(path.parts, k0)]
            labels.append(f"{spec.source}: [path] waypoint {k0} = {at(P[-1])} ({part} orientation)")
        else:
            from scipy.spatial.transform import Rotation, Slerp  # lazy: verify needs none

            turn = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R_way[k0], R_way[k1]])))
            R.append(turn([s]).as_matrix()[0])
            W.append(-1)
            labels.append(
                f"{spec.source}: [path] the move from waypoint {k0} to {k1}, at {at(P[-1])}"
            )
    limits = arm.limits
    q_start = (
        np.asarray(path.ik_start_rad, dtype=float)
        if path.ik_start_rad is not None
        else _middle(np.asarray(limits.lower), np.asarray(limits.upper))
    )
    res = PoseIk(arm).solve(
        np.asarray(P),
        np.asarray(R),
        q_start,
        labels=labels,
        min_singular_value=path.min_singular_value,
    )
    return PathIk(
        t=t_all,
        q=res.q,
        positions=np.asarray(P),
        rotations=np.asarray(R),
        waypoint=np.asarray(W, dtype=int),
        ik=res,
    )


def _part_of(parts: Sequence[int], k: int) -> int:
    a, b = parts
    return 0 if k < a else (1 if k <= b else 2)


def _middle(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The middle of the joint limits (0 for an unbounded side)."""
    mid = 0.5 * (np.where(np.isfinite(lo), lo, 0.0) + np.where(np.isfinite(hi), hi, 0.0))
    return np.where(np.isfinite(lo) & np.isfinite(hi), mid, 0.0)
