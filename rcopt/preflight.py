"""What each command would refuse about a problem, known before any long work.

:func:`load_problem <rcopt.problem.load_problem>` validates a file key by key. Some problems only
show once the pieces meet: a waypoint out of the arm's reach, a trial that is not a whole number
of samples, a robot with more joints than the certificate handles. :func:`preflight_problems`
collects them in one place, per command, and :func:`preflight` raises the first one for a
command; ``rcopt check`` and every other command call these, so that a file that ``check`` calls
valid is never refused later for a reason known at load time.

Each check runs the same code the command runs (the inverse kinematics and interpolation of the
reference without the NLP, the certificate's joint count, the generated controller's observer
step, the design's check of its velocity and acceleration limits before IPOPT), so the two cannot
drift apart. One check is preflight's own: the torque limit against the potential energy the
path must gain (:func:`_torque_energy`, a necessary condition from the power balance).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from rcopt.errors import InputError, RcoptError
from rcopt.problem import ProblemSpec

__all__ = [
    "COMMANDS",
    "CERTIFIED_JOINTS",
    "PreflightProblem",
    "preflight_problems",
    "preflight",
]

#: The commands that take a problem file, and what each needs.
COMMANDS = ("simulate", "verify", "codegen", "design")

#: Joint counts the certificate (``verify``, and the stability stage of ``design``) handles:
#: its cover of M^-1(q) uses M(q) = M0 + M1 cos(theta2), true of planar two-link arms only.
CERTIFIED_JOINTS = (2,)


def _whole_samples(spec: ProblemSpec) -> str | None:
    h = spec.simulation.sample_time_s
    T = spec.duration_s
    N = round(T / h)
    if abs(N * h - T) > 1e-9 * max(1.0, T):
        return (
            f"{spec.source}: trial duration {T:g} s is not a whole number of steps of "
            f"[simulation].sample_time_s = {h:g} s; expected T / h to be an integer."
        )
    return None


def _certified_joints(spec: ProblemSpec) -> str | None:
    if spec.robot.is_urdf:
        return None  # rcopt.box_certificate: n joints over the URDF's joint box
    if spec.n_joints not in CERTIFIED_JOINTS:
        return (
            f"{spec.source}: [robot] has {spec.n_joints} joints; expected 2: the certificate "
            "(rcopt verify, and the stability stage of rcopt design) covers M^-1(q) for planar "
            "two-link arms only."
        )
    return None


def _reference(spec: ProblemSpec) -> str | None:
    """The reference every command starts from: IK of the waypoints and knot points."""
    if spec.path is None:
        return None
    from rcopt.trajectory import design_reference

    placement = spec.trajectory.placement
    quick = "nonuniform" if placement == "optimized" else placement
    for method in spec.trajectory.methods:
        try:
            design_reference(spec, method, placement=quick, solve=False)
        except RcoptError as err:
            return str(err)
    return None


def _design_limits(spec: ProblemSpec) -> str | None:
    """The necessary conditions of ``[design.limits]`` that ``rcopt design`` checks before IPOPT
    (a joint's move between the path's fixed instants against its velocity and acceleration
    limits), on the knot layouts it starts from."""
    lim = spec.design.limits
    if spec.path is None or (lim.velocity_rad_s is None and lim.acceleration_rad_s2 is None):
        return None
    from rcopt.trajectory import _check_limits_feasible, _initial_points, knot_layout

    placement = spec.trajectory.placement
    for place in ("nonuniform", "uniform") if placement == "optimized" else (placement,):
        try:
            layout = knot_layout(spec.path, spec.trajectory.control_points, place)
            _, q0 = _initial_points(spec, layout)
        except RcoptError:
            return None  # an unreachable path: reported by the reference check
        try:
            _check_limits_feasible(spec, layout, q0)
        except RcoptError as err:
            return str(err)
    return None


def _torque_energy(spec: ProblemSpec) -> str | None:
    r"""A necessary condition of ``[design.limits].torque_Nm``: the torque can lift the arm.

    For the nominal model's inverse dynamics :math:`\tau = M\ddot q + C\dot q + g + f(\dot q)`
    (the torque the design bounds), the power balance gives
    :math:`\int_{t_a}^{t_b} \dot q^\top\tau\,dt = \Delta T + \Delta V + \int \dot q^\top f\,dt`,
    friction dissipates (:math:`\dot q^\top f \ge 0`), and from a rest at :math:`t_a`,
    :math:`\Delta T = T(t_b) \ge 0`. With :math:`|\tau_j| \le \tau_{\max,j}` and
    :math:`|\dot q_j| \le v_{\max,j}`,

    .. math::

        \sum_j \tau_{\max,j} v_{\max,j}\,(t_b - t_a) \;\ge\; V(q(t_b)) - V(q(t_a))

    for every rest :math:`t_a` (start, end, dwell ends) and every later instant the path fixes
    (those and, with ``waypoint_tolerance_m = 0``, the process waypoints), at the joint values
    the design starts from (the branch it keeps, as the velocity check uses); with
    ``[design].free_duration`` the durations may grow by ``time_scale_bounds[1]``. Needs
    velocity limits (otherwise the mean speed is not bounded) and a torque limit.
    """
    lim = spec.design.limits
    if spec.path is None or lim.torque_Nm is None or lim.velocity_rad_s is None:
        return None
    import numpy as np

    from rcopt.arms import model_arm
    from rcopt.path import ik_two_link
    from rcopt.trajectory import (
        _initial_points,
        _process_corner_times,
        _urdf_path_ik,
        knot_layout,
    )

    path = spec.path
    place = "nonuniform" if spec.trajectory.placement == "optimized" else (
        spec.trajectory.placement)
    try:
        layout = knot_layout(path, spec.trajectory.control_points, place)
        _, q0 = _initial_points(spec, layout)
        points = [(float(t), q0[i], True) for i, t in enumerate(layout.t) if layout.fixed_knot[i]]
        if spec.design.waypoint_tolerance_m == 0:
            tc, wc = _process_corner_times(path, skip_dwells=True)
            if tc.size:
                if spec.robot.is_urdf:
                    qc = _urdf_path_ik(spec, tuple(float(t) for t in layout.t)).at_times(tc)
                else:
                    l1, l2 = spec.robot.lengths
                    qc = ik_two_link(wc, l1, l2, elbow=path.elbow, label="process waypoint")
                points += [(float(t), q, False) for t, q in zip(tc, qc, strict=True)]
    except RcoptError:
        return None  # an unreachable path: reported by the reference check
    arm = model_arm(spec)
    V = [float(arm.energy(q, np.zeros(arm.n_joints))[1]) for _, q, _ in points]
    tau = np.broadcast_to(np.asarray(lim.torque_Nm, dtype=float), (arm.n_joints,))
    vel = np.broadcast_to(np.asarray(lim.velocity_rad_s, dtype=float), (arm.n_joints,))
    power = float(np.sum(tau * vel))  # W: the most power the limits allow
    stretch = spec.design.solver.time_scale_bounds[1] if spec.design.free_duration else 1.0
    worst = None
    for a, (ta, _, rest) in enumerate(points):
        if not rest:
            continue
        for b, (tb, _, _) in enumerate(points):
            dt = (tb - ta) * stretch
            if dt <= 1e-12:
                continue
            need = (V[b] - V[a]) / dt
            if need > power * (1 + 1e-6) and (worst is None or need > worst[0]):
                worst = (need, ta, tb, V[b] - V[a])
    if worst is None:
        return None
    need, ta, tb, dV = worst
    return (
        f"{spec.source}: [design.limits].torque_Nm = {list(lim.torque_Nm)}; from rest at "
        f"t = {ta:.4g} s to t = {tb:.4g} s (fixed by the path's waypoints, dwells and durations) "
        f"the arm's potential energy rises by {dV:.4g} J, which needs a mean power of "
        f"{need:.4g} W, but torque_Nm times velocity_rad_s allows at most {power:.4g} W; "
        f"expected torque limits at least {need / power:.3g} times larger (or longer "
        "[path].durations_s)."
    )


def _codegen_controller(spec: ProblemSpec) -> str | None:
    """The generated controller's own checks (the observer step's stability at h), on the
    reference ``rcopt codegen`` uses."""
    if _whole_samples(spec) is not None:
        return None  # reported by that check
    import numpy as np

    from rcopt.sampled_loop import controller_functions
    from rcopt.trajectory import reference_for

    h = spec.simulation.sample_time_s
    t = np.arange(round(spec.duration_s / h) + 1) * h
    try:
        q_r = np.asarray(reference_for(spec)(t, 0), dtype=float)
    except RcoptError:
        return None  # an unreachable path: reported by the reference check
    try:
        controller_functions(spec, reference_q=q_r)
    except RcoptError as err:
        return str(err)
    return None


def _design_settings(spec: ProblemSpec) -> str | None:
    tr = spec.trajectory
    if spec.path is not None and "rational" in tr.methods and tr.placement == "optimized":
        return (
            f"{spec.source}: [trajectory].methods includes 'rational' with placement "
            "'optimized': the rational spline has no symbolic construction for the design NLP; "
            "expected placement 'uniform' or 'nonuniform', or leave 'rational' out."
        )
    return None


@dataclass(frozen=True, kw_only=True)
class PreflightProblem:
    """One reason some commands would refuse a problem."""

    commands: tuple[str, ...]
    """The commands that refuse it (a subset of :data:`COMMANDS`)."""
    message: str
    """File, key, value and what was expected."""
    is_error: bool
    """True when the file itself is wrong (``rcopt check`` exits 2); False for a limit of some
    commands, such as the certificate's two joints (``rcopt check`` says which refuse it)."""


#: (check, the commands that refuse what it finds, is_error), in the order they are reported.
_CHECKS: tuple[tuple[Callable[[ProblemSpec], str | None], tuple[str, ...], bool], ...] = (
    (_whole_samples, COMMANDS, True),
    (_reference, ("simulate", "codegen", "design"), True),
    (_certified_joints, ("verify", "design"), False),
    (_codegen_controller, ("codegen",), False),
    (_design_settings, ("design",), False),
    (_design_limits, ("design",), True),
    (_torque_energy, ("design",), True),
)


def preflight_problems(spec: ProblemSpec) -> list[PreflightProblem]:
    """Every reason a command would refuse ``spec`` before its long work.

    Parameters
    ----------
    spec : ProblemSpec

    Returns
    -------
    list of PreflightProblem
        Empty when every command accepts the problem.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> preflight_problems(load_problem(problems_dir() / "painting.toml"))
    []
    """
    found = []
    for check, commands, is_error in _CHECKS:
        message = check(spec)
        if message is not None:
            found.append(PreflightProblem(commands=commands, message=message, is_error=is_error))
    return found


def preflight(spec: ProblemSpec, command: str) -> None:
    """Raise the first reason ``command`` would refuse ``spec``, before any long work.

    Parameters
    ----------
    spec : ProblemSpec
    command : {"simulate", "verify", "codegen", "design"}

    Raises
    ------
    InputError
        Naming the file, key, value and what was expected.
    """
    if command not in COMMANDS:
        raise InputError(f"command = {command!r}; expected one of {', '.join(COMMANDS)}.")
    for check, commands, _is_error in _CHECKS:
        if command in commands:  # only the checks of this command (verify designs no reference)
            message = check(spec)
            if message is not None:
                raise InputError(message)
