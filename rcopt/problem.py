"""Problem files: TOML -> frozen, validated spec dataclasses.

A problem file describes one task end to end: the controller's nominal robot model, the true
plant it runs against, the base motion, the task path, and the settings of the controller,
observer, learning law, simulation and reference design. :func:`load_problem` parses it with
:mod:`tomllib` and validates every key; an error names the file, the key path, the value
received and what was expected::

    rcopt/problems/painting.toml: [ilc].Delta_s = -0.01; expected a number >= 0 in s.

Unknown keys (typos) are errors too. Every field below carries its unit and meaning in its
docstring and in ``metadata``; docs/problem-format.md is the reference for users, and a test
keeps it in step with this module.

Per-joint values accept a list with one entry per joint, or one number for all joints.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from rcopt.dynamics import ArmParameters
from rcopt.errors import InputError, ProblemFileError
from rcopt.friction import JointFriction
from rcopt.urdf import JointLimits, urdf_joint_limits

__all__ = [
    "TaskSpec",
    "require_q_filter_resolved",
    "FrictionSpec",
    "RobotSpec",
    "DisturbanceSpec",
    "SensorSpec",
    "PlantSpec",
    "BaseSpec",
    "PathSpec",
    "JointPathSpec",
    "TrajectorySpec",
    "ControllerSpec",
    "ObserverSpec",
    "IlcSpec",
    "SimulationSpec",
    "DesignWeightsSpec",
    "DesignLimitsSpec",
    "DesignSpec",
    "UncertaintySpec",
    "UNCERTAINTY_RANGES",
    "ProblemSpec",
    "load_problem",
    "problems_dir",
    "list_problems",
    "resolve_task",
    "summarize",
    "SPLINE_METHODS",
    "PLACEMENTS",
    "LAWS",
    "GRADIENT_STEP_RULES",
    "GRADIENT_PRECONDITIONERS",
    "GRADIENT_ADJOINTS",
]

#: Reference-spline methods a problem may ask for.
SPLINE_METHODS = ("cubic", "improved", "quintic", "rational")
#: Control-point placement modes of the reference design.
PLACEMENTS = ("uniform", "nonuniform", "optimized")
#: Learning laws a problem may ask for (``[ilc].law``).
LAWS = ("pd", "gradient", "norm-optimal")
#: ``[ilc].step_rule``, ``preconditioner`` and ``adjoint_around`` of the gradient law.
GRADIENT_STEP_RULES = ("norm", "line-search", "conjugate")
GRADIENT_PRECONDITIONERS = ("none", "model-inverse")
GRADIENT_ADJOINTS = ("each-trial", "first-trial")

# --------------------------------------------------------------------------------------------
# Field declarations. ``kind`` drives the parser; ``unit`` and the docstring feed the docs.
#   float, float+, float0+      a number (any, > 0, >= 0)
#   int+                        a whole number > 0
#   str, bool
#   choice                      one of ``choices``
#   joint, joint+, joint0+      per-joint vector (number broadcast to all joints)
#   points                      list of [x, y] (planar arm) or [x, y, z] (URDF arm) points
#   orientations                one [roll, pitch, yaw] or one per part (3 of them)
#   gravity                     a number (planar arm, along -y) or [gx, gy, gz] (URDF arm)
#   matrix_joint                list of per-joint vectors, shape (m, n_joints)
#   vector+ / vector0+          a list of numbers of free length (> 0 / >= 0)
#   int_list                    a list of whole numbers
#   choice_list                 a list of entries of ``choices``
#   section                     a nested table parsed into ``cls``
# --------------------------------------------------------------------------------------------


def _f(kind: str, unit: str, doc: str, default: Any = dataclasses.MISSING, **extra: Any) -> Any:
    meta = {"kind": kind, "unit": unit, "doc": doc, **extra}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    if isinstance(default, list | dict):
        raise TypeError("mutable default")  # pragma: no cover - developer error
    return field(default=default, metadata=meta)


@dataclass(frozen=True, kw_only=True)
class TaskSpec:
    """``[task]``: what the task is."""

    name: str = _f("str", "-", "Short name of the task, used in output folder names.")
    description: str = _f("str", "-", "One line saying what the task is (shown by `rcopt tasks`).")


@dataclass(frozen=True, kw_only=True)
class FrictionSpec:
    """``[robot.friction]`` / ``[plant.friction]``: joint friction (Eq. 7 and Table 3 of [1])."""

    coulomb_torque: tuple[float, ...] = _f(
        "joint0+", "N m", "Coulomb friction torque T_C (alpha_i of Eq. 7).", 0.0
    )
    viscous_coefficient: tuple[float, ...] = _f(
        "joint0+", "N m s/rad", "Viscous friction coefficient b.", 0.0
    )
    breakaway_torque: tuple[float, ...] | None = _f(
        "joint0+",
        "N m",
        "Breakaway torque T_brk >= T_C of the Stribeck model (Table 3); omit for plain Coulomb "
        "plus viscous friction.",
        None,
    )
    breakaway_velocity: tuple[float, ...] = _f(
        "joint+", "rad/s", "Breakaway velocity omega_brk of the Stribeck model (Table 3).", 0.01
    )
    smoothing_velocity: tuple[float, ...] | None = _f(
        "joint+",
        "rad/s",
        "Width of the tanh that replaces sign() in the Coulomb term; default omega_brk/10 with "
        "a breakaway torque, omega_brk without.",
        None,
    )

    def joints(self) -> tuple[JointFriction, ...]:
        """The per-joint :class:`rcopt.friction.JointFriction` objects."""
        n = len(self.coulomb_torque)
        return tuple(
            JointFriction(
                coulomb_torque=self.coulomb_torque[j],
                viscous_coefficient=self.viscous_coefficient[j],
                breakaway_torque=None
                if self.breakaway_torque is None
                else self.breakaway_torque[j],
                breakaway_velocity=self.breakaway_velocity[j],
                smoothing_velocity=(
                    None if self.smoothing_velocity is None else self.smoothing_velocity[j]
                ),
            )
            for j in range(n)
        )


@dataclass(frozen=True, kw_only=True)
class RobotSpec:
    """``[robot]``: the controller's nominal model of the arm (Table 1 of [1]).

    Either a planar arm (``masses``, ``lengths``, ...) or an arm read from a URDF file (``urdf``,
    with ``base_link``, ``tip_link``, a gravity vector and the base's ``pitch_axis``).
    """

    masses: tuple[float, ...] | None = _f(
        "vector+", "kg", "Planar arm: link masses m_i; their count is n_joints.", None
    )
    lengths: tuple[float, ...] | None = _f(
        "joint+", "m", "Planar arm: link lengths l_i, joint to joint.", None
    )
    com: tuple[float, ...] | None = _f(
        "joint0+",
        "m",
        "Distance lc_i of each link's centre of mass from its joint; default: lengths (point "
        "masses at the link ends, Eq. 3).",
        None,
    )
    inertias: tuple[float, ...] = _f(
        "joint0+", "kg m^2", "Centroidal moments of inertia I_i (formulation.md §1b).", 0.0
    )
    gravity: float | tuple[float, ...] = _f(
        "gravity",
        "m/s^2",
        "Gravitational acceleration: planar arm, a number g acting along -y; URDF arm, the "
        "vector [gx, gy, gz] in the base link's frame (default [0, 0, -9.81]).",
        9.81,
    )
    urdf: str | None = _f(
        "str",
        "-",
        'URDF file of the arm, relative to the problem file (e.g. "robots/ur5.urdf"); the '
        "joints between base_link and tip_link are n_joints, with the URDF's limits.",
        None,
    )
    base_link: str | None = _f(
        "str", "-", "URDF arm: the link the arm stands on (default: the URDF's root).", None
    )
    tip_link: str | None = _f(
        "str",
        "-",
        "URDF arm: the link whose origin is the tool tip (default: the end of the longest chain).",
        None,
    )
    pitch_axis: tuple[float, ...] | None = _f(
        "vector",
        "-",
        "URDF arm: axis of the base pitch of [base] in the base link's frame (default [0, 1, 0]).",
        None,
        length=3,
    )
    friction: FrictionSpec | None = _f(
        "section", "-", "Friction the controller models (omit for none).", None, cls=FrictionSpec
    )
    urdf_path: Path | None = field(default=None, metadata={"kind": "internal"})
    """The URDF file resolved against the problem file's folder (None for a planar arm)."""
    joint_limits: JointLimits | None = field(default=None, metadata={"kind": "internal"})
    """The URDF's joints and their limits (None for a planar arm)."""

    @property
    def is_urdf(self) -> bool:
        """True for an arm read from a URDF file, False for a planar arm."""
        return self.urdf is not None

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        if self.joint_limits is not None:
            return len(self.joint_limits.names)
        assert self.masses is not None
        return len(self.masses)

    @property
    def task_dimension(self) -> int:
        """Dimension of a tool-tip position: 2 for a planar arm, 3 for a URDF arm."""
        return 3 if self.is_urdf else 2

    def parameters(self) -> ArmParameters:
        """The :class:`rcopt.dynamics.ArmParameters` of this model (a planar arm only)."""
        if self.is_urdf:
            raise InputError(
                f"[robot].urdf = {self.urdf!r}: a URDF arm has no planar ArmParameters; expected "
                "a planar arm here (build a URDF arm with rcopt.arms.model_arm)."
            )
        assert self.masses is not None and self.lengths is not None
        assert isinstance(self.gravity, float)
        return ArmParameters(
            masses=self.masses,
            lengths=self.lengths,
            com=self.lengths if self.com is None else self.com,
            inertias=self.inertias,
            gravity=self.gravity,
            friction=None if self.friction is None else self.friction.joints(),
        )


@dataclass(frozen=True, kw_only=True)
class DisturbanceSpec:
    """``[plant.disturbance]``: repeating disturbance torque, the same every trial.

    tau_d,j(t) = offset_j + amplitude_j sin(2 pi frequency_hz_j t + phase_rad_j), entering as
    M qdd + C qd + g + f = tau + tau_d (formulation.md §1, note 8).
    """

    offset: tuple[float, ...] = _f("joint", "N m", "Constant part of tau_d.", 0.0)
    amplitude: tuple[float, ...] = _f("joint", "N m", "Amplitude of the sinusoid.", 0.0)
    frequency_hz: tuple[float, ...] = _f("joint0+", "Hz", "Frequency of the sinusoid.", 0.0)
    phase_rad: tuple[float, ...] = _f("joint", "rad", "Phase of the sinusoid.", 0.0)
    amplitude_rel_std: tuple[float, ...] = _f(
        "joint0+",
        "-",
        "Relative standard deviation of the amplitude from trial to trial: trial i uses "
        "amplitude_j (1 + amplitude_rel_std_j xi_ij), xi_ij standard normal, drawn from seed.",
        0.0,
    )
    phase_std_rad: tuple[float, ...] = _f(
        "joint0+",
        "rad",
        "Standard deviation of the phase from trial to trial: trial i uses "
        "phase_rad_j + phase_std_rad_j eta_ij, eta_ij standard normal, drawn from seed.",
        0.0,
    )


@dataclass(frozen=True, kw_only=True)
class SensorSpec:
    """``[plant.sensors]``: what the controller measures of the joint positions and rates.

    The controller, the observer and the learning law see the measured signals
    q_m = Q(q + n_q) and dq_m = dq + n_dq, with Q the encoder quantisation (rounding to a
    multiple of the resolution) and n_q, n_dq white noise held over each sample, new every
    trial (drawn from ``[plant].seed``). The errors the simulator reports are the true ones.
    """

    q_noise_std: tuple[float, ...] = _f(
        "joint0+", "rad", "Standard deviation of the white noise on the measured positions.", 0.0
    )
    dq_noise_std: tuple[float, ...] = _f(
        "joint0+", "rad/s", "Standard deviation of the white noise on the measured rates.", 0.0
    )
    q_resolution: tuple[float, ...] = _f(
        "joint0+",
        "rad",
        "Encoder resolution: the measured position is rounded to a multiple of it (0: none).",
        0.0,
    )


@dataclass(frozen=True, kw_only=True)
class PlantSpec:
    """``[plant]``: the true arm the controller runs against. Omitted keys equal ``[robot]``."""

    masses: tuple[float, ...] | None = _f("joint+", "kg", "Planar arm: true link masses.", None)
    lengths: tuple[float, ...] | None = _f("joint+", "m", "Planar arm: true link lengths.", None)
    com: tuple[float, ...] | None = _f("joint0+", "m", "True centre-of-mass distances.", None)
    inertias: tuple[float, ...] | None = _f("joint0+", "kg m^2", "True centroidal inertias.", None)
    friction: FrictionSpec | None = _f(
        "section", "-", "True joint friction (default: the robot's).", None, cls=FrictionSpec
    )
    disturbance: DisturbanceSpec | None = _f(
        "section", "-", "Repeating disturbance torque (default: none).", None, cls=DisturbanceSpec
    )
    noise_torque_std: tuple[float, ...] = _f(
        "joint0+",
        "N m",
        "Standard deviation of a non-repeating white torque noise, new every trial "
        "(held over each sample).",
        0.0,
    )
    sensors: SensorSpec | None = _f(
        "section", "-", "Measurement noise and quantisation (default: perfect sensors).", None,
        cls=SensorSpec, always=True,
    )
    initial_q_std: tuple[float, ...] = _f(
        "joint0+",
        "rad",
        "Standard deviation of the initial-position error, new every trial: trial i starts at "
        "q_r(0) + initial_q_std zeta_i, zeta_i standard normal, drawn from seed.",
        0.0,
    )
    initial_dq_std: tuple[float, ...] = _f(
        "joint0+",
        "rad/s",
        "Standard deviation of the initial-rate error, new every trial (as initial_q_std).",
        0.0,
    )
    seed: int = _f(
        "int0+", "-", "Seed of every non-repeating draw (noise, sensors, disturbance "
        "variation, initial state; rcopt.scenario.trial_draws).", 0
    )
    mass_scale: tuple[float, ...] | None = _f(
        "joint+",
        "-",
        "URDF arm: factor on the mass of the links each joint moves (mass, first moment and "
        "inertia together), e.g. 1.1 for 10 % heavier than the URDF; default 1.",
        None,
    )
    payload_kg: float = _f(
        "float0+", "kg", "URDF arm: a point mass fixed to the tool (tip_link), kg.", 0.0
    )
    payload_offset_m: tuple[float, ...] = _f(
        "vector",
        "m",
        "URDF arm: position of the payload in the tip_link frame.",
        (0.0, 0.0, 0.0),
        length=3,
    )

    def resolved(self, robot: RobotSpec) -> dict[str, tuple[float, ...]]:
        """The true masses, lengths, com and inertias, falling back on ``robot`` (planar)."""
        assert robot.masses is not None and robot.lengths is not None
        lengths = robot.lengths if self.lengths is None else self.lengths
        if self.com is not None:
            com = self.com
        elif robot.com is not None and self.lengths is None:
            com = robot.com
        else:
            com = lengths  # point masses at the (true) link ends
        return {
            "masses": robot.masses if self.masses is None else self.masses,
            "lengths": lengths,
            "com": com,
            "inertias": robot.inertias if self.inertias is None else self.inertias,
        }

    def parameters(self, robot: RobotSpec) -> ArmParameters:
        """The true :class:`rcopt.dynamics.ArmParameters`, falling back on ``robot`` (planar)."""
        if robot.is_urdf:
            raise InputError(
                f"[robot].urdf = {robot.urdf!r}: a URDF arm has no planar ArmParameters; "
                "expected a planar arm here (build a URDF plant with rcopt.arms.plant_arm)."
            )
        friction = self.friction if self.friction is not None else robot.friction
        return ArmParameters(
            **self.resolved(robot),
            gravity=robot.gravity,
            friction=None if friction is None else friction.joints(),
        )


@dataclass(frozen=True, kw_only=True)
class BaseSpec:
    """``[base]``: base vibration acting on the plant (formulation.md §1c).

    theta0(t) = pitch_amplitude_rad sin(2 pi pitch_frequency_hz t) and
    z_b''(t) = heave_amplitude_m_s2 sin(2 pi heave_frequency_hz t).
    """

    pitch_amplitude_rad: float = _f("float0+", "rad", "Amplitude of the base pitch theta0.", 0.0)
    pitch_frequency_hz: float = _f("float0+", "Hz", "Frequency of the base pitch.", 0.0)
    heave_amplitude_m_s2: float = _f(
        "float0+", "m/s^2", "Amplitude of the base's vertical acceleration z_b''.", 0.0
    )
    heave_frequency_hz: float = _f("float0+", "Hz", "Frequency of the vertical vibration.", 0.0)


@dataclass(frozen=True, kw_only=True)
class PathSpec:
    """``[path]``: the task path in task space, split into the three parts of [1], Section 5."""

    waypoints: tuple[tuple[float, ...], ...] = _f(
        "points",
        "m",
        "Task-space waypoints of the tool tip, in order: (x, y) for a planar arm, (x, y, z) in "
        "the base link's frame for a URDF arm.",
    )
    parts: tuple[int, ...] = _f(
        "int_list",
        "-",
        "Two waypoint indices (0-based) where the process part starts and ends: approach is "
        "waypoints[0..parts[0]], process waypoints[parts[0]..parts[1]], retract the rest.",
        length=2,
    )
    durations_s: tuple[float, ...] = _f(
        "vector+", "s", "Time spent in approach, process and retract.", length=3
    )
    orientation_rpy_rad: tuple[tuple[float, ...], ...] | None = _f(
        "orientations",
        "rad",
        "URDF arm (required): the tool's orientation, fixed per part, as URDF roll-pitch-yaw "
        "angles of tip_link in the base frame (R = Rz(yaw) Ry(pitch) Rx(roll)): one "
        "[roll, pitch, yaw] for all parts or three (approach, process, retract). A boundary "
        "waypoint takes the process part's.",
        None,
    )
    ik_start_rad: tuple[float, ...] | None = _f(
        "joint",
        "rad",
        "URDF arm: start configuration of the inverse kinematics; it picks the configuration "
        "branch (shoulder, elbow, wrist), kept along the path. Default: the middle of the "
        "joint limits.",
        None,
    )
    ik_step_m: float = _f(
        "float+",
        "m",
        "URDF arm: largest tool step between inverse-kinematics points along a move (the "
        "singularity and branch checks run at each).",
        0.02,
    )
    min_singular_value: float = _f(
        "float+",
        "-",
        "URDF arm: least smallest singular value of the 6 x n tool Jacobian (linear rows m/rad, "
        "angular rows rad/rad) along the path; below it the path counts as singular.",
        0.01,
    )
    elbow: str = _f(
        "choice",
        "-",
        "Planar two-link arm: inverse-kinematics branch: 'up' puts the elbow above the line from "
        "the base to the tool tip (theta2 < 0), 'down' below it (theta2 > 0).",
        "down",
        choices=("up", "down"),
    )
    dwell_s: tuple[float, ...] | None = _f(
        "vector0+",
        "s",
        "Time the tool rests at each waypoint (one entry per waypoint; a dwell at a part "
        "boundary counts in the process part), taken from its part's duration; omit for none.",
        None,
    )


@dataclass(frozen=True, kw_only=True)
class JointPathSpec:
    """``[joint_path]``: a reference given directly in joint space (instead of ``[path]``)."""

    waypoints_rad: tuple[tuple[float, ...], ...] = _f(
        "matrix_joint", "rad", "Joint-space waypoints, one row per waypoint."
    )
    segment_durations_s: tuple[float, ...] = _f(
        "vector+", "s", "Duration of each move between consecutive waypoints."
    )
    profile: str = _f(
        "choice",
        "-",
        "Shape of each move: 'rest_to_rest' is the quintic s = 10u^3 - 15u^4 + 6u^5, starting "
        "and ending at rest.",
        "rest_to_rest",
        choices=("rest_to_rest",),
    )


@dataclass(frozen=True, kw_only=True)
class TrajectorySpec:
    """``[trajectory]``: which reference splines to build and how to place their control points."""

    methods: tuple[str, ...] = _f(
        "choice_list",
        "-",
        "Spline methods to design and compare.",
        ("cubic", "improved", "quintic"),
        choices=SPLINE_METHODS,
    )
    placement: str = _f(
        "choice",
        "-",
        "Control-point placement over the three parts.",
        "nonuniform",
        choices=PLACEMENTS,
    )
    control_points: tuple[int, ...] = _f(
        "int_list",
        "-",
        "Number of control points in approach, process and retract.",
        (4, 12, 4),
        length=3,
        minimum=1,
    )
    importance: tuple[float, ...] = _f(
        "vector+",
        "-",
        "Importance weight of approach, process and retract (nonuniform "
        "placement and the path-error weight).",
        (1.0, 4.0, 1.0),
        length=3,
    )


@dataclass(frozen=True, kw_only=True)
class ControllerSpec:
    """``[controller]``: computed-torque feedback on the nominal model (formulation.md §2)."""

    Kp: tuple[float, ...] = _f("joint+", "1/s^2", "Position gain of e'' + Kd e' + Kp e = 0.")
    Kd: tuple[float, ...] = _f("joint+", "1/s", "Velocity gain.")
    torque_limit: tuple[float, ...] | None = _f(
        "joint+", "N m", "Actuator saturation |tau_j| <= limit (omit for none).", None
    )


@dataclass(frozen=True, kw_only=True)
class ObserverSpec:
    """``[observer]``: nonlinear disturbance observer (formulation.md §2)."""

    enabled: bool = _f("bool", "-", "Use the observer (false: tau_hat = 0).", True)
    form: str = _f(
        "choice",
        "-",
        "'A': the paper's Eq. 9 repaired, d/dt tau_hat = K (tau_d - tau_hat); 'B': Chen et al. "
        "(2000), tau_hat = z + Y qd with L = Y M^-1(q).",
        "A",
        choices=("A", "B"),
    )
    gain: tuple[float, ...] = _f(
        "joint+",
        "1/s (A), kg m^2/s (B)",
        "Form A: the diagonal of K. Form B: the diagonal of Y = X^-1 in formulation.md's notation "
        "(L = Y M^-1, p = Y qd). Required when the observer is enabled; zeros when it is off.",
        None,
    )

    @property
    def effective_form(self) -> str:
        """The observer that runs: ``form`` when enabled, else ``"none"`` (tau_hat = 0)."""
        return self.form if self.enabled else "none"


@dataclass(frozen=True, kw_only=True)
class IlcSpec:
    """``[ilc]``: the learning law: the paper's anticipatory PD-type law (formulation.md §3)
    or a model-based law of :mod:`rcopt.learning` (docs/learning.md)."""

    law: str = _f(
        "choice",
        "-",
        "The learning law: 'pd' the paper's anticipatory law (form, kp, kd, Delta_s, "
        "q_filter_cutoff_hz); 'gradient' steepest descent on the exact adjoint of the model's "
        "closed loop (step_fraction, norm_iterations, step_rule, preconditioner, "
        "preconditioner_weight, adjoint_around, max_step); 'norm-optimal' the Amann-Owens "
        "update on the model's linearisation around the first trial (linearised once, at the "
        "first update; later updates reuse its Riccati gains), by a Riccati sweep "
        "(weight_error, weight_input_change, weight_input, relaxation). See docs/learning.md.",
        "pd",
        choices=LAWS,
    )

    form: str = _f(
        "choice",
        "-",
        "'scaled': u_l = M(q_r) w with w updated by the gains (kp in 1/s^2, kd in 1/s); "
        "'torque': u_l updated directly (kp in N m/rad, kd in N m s/rad).",
        "scaled",
        choices=("scaled", "torque"),
    )
    kp: tuple[float, ...] = _f("joint0+", "1/s^2 or N m/rad", "Learning gain on e(t + Delta).")
    kd: tuple[float, ...] = _f("joint0+", "1/s or N m s/rad", "Learning gain on e'(t + Delta).")
    Delta_s: float = _f("float0+", "s", "Anticipation time shift Delta.", 0.001)
    q_filter_cutoff_hz: float | None = _f(
        "cutoff", "Hz",
        "Cutoff of the zero-phase low-pass Q-filter (omit for none), or \"design\": the "
        "cutoff designed from the convergence analysis and the noise of two trials without "
        "learning (docs/learning.md, \"Designing the Q-filter\"; form = 'scaled' only).",
        None,
    )
    q_filter_design: str | None = field(default=None, metadata={"kind": "internal"})
    """``"requested"`` when the file sets ``q_filter_cutoff_hz = "design"`` (the cutoff is None
    until :func:`rcopt.q_filter.resolve_q_filter` designs it), then the designed cutoff's
    reason; None when the file gives a number or no filter."""
    iterations: int = _f("int+", "-", "Number of trials to run.", 80)
    divergence_factor: float = _f(
        "float+",
        "-",
        "Stop when a trial's RMS error exceeds this multiple of the first trial's.",
        100.0,
    )
    converged_ratio: float = _f(
        "float+",
        "-",
        "The learning counts as converged (rcopt design's and simulate's verdict and exit code) "
        "when the last "
        "trial's RMS error is at most this fraction of the first trial's; below 1.",
        0.1,
    )
    weight_error: tuple[float, ...] = _f(
        "joint+",
        "1/rad^2",
        "law = 'norm-optimal': weight Q_e on the error, per joint.",
        1.0,
    )
    weight_input_change: tuple[float, ...] = _f(
        "joint0+",
        "1/(N m)^2",
        "law = 'norm-optimal': weight R on the change of the learning input from trial to "
        "trial, per joint (larger: slower, less noise passed on); weight_input_change + "
        "weight_input > 0.",
        1e-12,
    )
    weight_input: tuple[float, ...] = _f(
        "joint0+",
        "1/(N m)^2",
        "law = 'norm-optimal': weight S on the learning input itself, per joint (0: converge "
        "to e = 0 on the model; > 0: to a balance of error and input).",
        0.0,
    )
    step_fraction: float = _f(
        "float+",
        "-",
        "law = 'gradient': phi = beta ||G||^2, the step as a fraction of the model's bound "
        "(monotone on the model for 0 < phi < 2).",
        1.0,
    )
    relaxation: float = _f(
        "float+",
        "-",
        "law = 'norm-optimal': step fraction g in (0, 1], u_l += g du (1: the full step). A "
        "gain g < 1 per trial averages what does not repeat: a lower error floor under noise, "
        "a slower convergence (docs/learning.md).",
        1.0,
    )
    relaxation_final: float | None = _f(
        "float+",
        "-",
        "law = 'norm-optimal': a relaxation schedule's final step fraction g_f in (0, 1]: "
        "relaxation for the first relaxation_trials updates, g_f after them (omit for a "
        "constant fraction). With relaxation = 1: the full step learns the repeating error in "
        "a few trials, the small g_f then averages what does not repeat.",
        None,
    )
    relaxation_trials: int | None = _f(
        "int+",
        "-",
        "law = 'norm-optimal': T, the updates at relaxation (step schedule) or of its "
        "geometric decay to relaxation_final; required with relaxation_final.",
        None,
    )
    relaxation_schedule: str = _f(
        "choice",
        "-",
        "law = 'norm-optimal': 'step': g = relaxation for updates 1..T, relaxation_final "
        "after; 'geometric': g falls from relaxation to relaxation_final by a constant ratio "
        "over T updates, then stays.",
        "step",
        choices=("step", "geometric"),
    )
    norm_iterations: int = _f(
        "int+",
        "-",
        "law = 'gradient': most power-method iterations (one trial-map JVP and VJP each) for "
        "the estimate of ||G||_2 that sets the step.",
        30,
    )
    step_rule: str = _f(
        "choice",
        "-",
        "law = 'gradient': the step size. 'norm': beta = step_fraction / ||G||^2, ||G|| the "
        "power-method estimate at the first update, fixed after it (the model's bound); "
        "'line-search': steepest descent with step_fraction times the exact step on the model's "
        "linearisation around each trial; 'conjugate': Polak-Ribiere+ conjugate directions with "
        "that exact step (docs/learning.md).",
        "norm",
        choices=GRADIENT_STEP_RULES,
    )
    preconditioner: str = _f(
        "choice",
        "-",
        "law = 'gradient': 'none' (steepest descent in the Euclidean norm) or 'model-inverse': "
        "the direction H^-1 G^T e with H = G_1^T G_1 + R of the model's linearisation G_1 around "
        "the first trial (R = preconditioner_weight; one Riccati sweep); needs step_rule "
        "'line-search' or 'conjugate'.",
        "none",
        choices=GRADIENT_PRECONDITIONERS,
    )
    preconditioner_weight: tuple[float, ...] = _f(
        "joint+",
        "1/(N m)^2",
        "law = 'gradient', preconditioner = 'model-inverse': R of H = G_1^T G_1 + R per joint, "
        "relative to a unit weight on the error (1/rad^2); smaller: closer to the model's "
        "inverse.",
        1e-10,
    )
    adjoint_around: str = _f(
        "choice",
        "-",
        "law = 'gradient': 'each-trial': G^T e by CasADi's reverse sweep through the model's "
        "trial around the trial just run (the exact adjoint); 'first-trial': by the stored "
        "linearisation around the first trial (cheaper than a trial; needs preconditioner = "
        "'model-inverse').",
        "each-trial",
        choices=GRADIENT_ADJOINTS,
    )
    max_step: float | str | None = _f(
        "positive_or_auto",
        "(N m)^2/rad^2 or -",
        "law = 'gradient', step_rule = 'line-search': cut each step to beta <= max_step, which "
        "makes the plant condition provable for every step (the condition is proven for "
        "every step in (0, max_step] at once; docs/learning.md). A number: in (N m)^2/rad^2 "
        "per unit error along G^T e, or a step fraction (-) with preconditioner = "
        "'model-inverse'; 'auto': the largest step the plant condition proves, found once "
        "before the trials (a few seconds); omit: no cut (the plant condition is then not "
        "analysed).",
        None,
    )


@dataclass(frozen=True, kw_only=True)
class SimulationSpec:
    """``[simulation]``: the closed-loop trial rollout."""

    sample_time_s: float = _f(
        "float+", "s", "RK4 step h, also the controller's and learning law's sample time.", 0.001
    )


@dataclass(frozen=True, kw_only=True)
class DesignWeightsSpec:
    """``[design.weights]``: objective weights of the reference design NLP."""

    path_error: float = _f("float0+", "1/m^2", "Weight of the process part's path error.", 1.0)
    jerk: float = _f("float0+", "s^5/rad^2", "Weight of the integrated squared jerk.", 1e-4)
    duration: float = _f("float0+", "1/s", "Weight of the total duration (when free).", 0.0)


@dataclass(frozen=True, kw_only=True)
class DesignLimitsSpec:
    """``[design.limits]``: limits the designed reference must respect (omit a key: no limit)."""

    position_min_rad: tuple[float, ...] | None = _f("joint", "rad", "Lower joint limits.", None)
    position_max_rad: tuple[float, ...] | None = _f("joint", "rad", "Upper joint limits.", None)
    velocity_rad_s: tuple[float, ...] | None = _f("joint+", "rad/s", "|qd_j| limits.", None)
    acceleration_rad_s2: tuple[float, ...] | None = _f("joint+", "rad/s^2", "|qdd_j| limits.", None)
    torque_Nm: tuple[float, ...] | None = _f(
        "joint+", "N m", "|tau_j| limits on the nominal inverse dynamics with gravity.", None
    )


@dataclass(frozen=True, kw_only=True)
class DesignSolverSettings:
    """``[design.solver]``: settings of the reference-design NLP and its solver (IPOPT).

    The defaults are the values the design has always used; change them only to trade time
    for accuracy (or to rescue a hard problem).
    """

    max_iter: int = _f("int+", "-", "IPOPT's iteration limit (ipopt.max_iter).", 500)
    tol: float = _f("float+", "-", "IPOPT's convergence tolerance (ipopt.tol).", 1e-8)
    acceptable_tol: float = _f(
        "float+", "-", "IPOPT's acceptable tolerance (ipopt.acceptable_tol).", 1e-6
    )
    samples_per_segment: int = _f(
        "int+",
        "-",
        "Sample points per spline segment for the path error and the limits in the NLP.",
        6,
    )
    min_knot_spacing_fraction: float = _f(
        "float+",
        "-",
        "Optimized placement: least knot spacing, as a fraction of the part's nominal "
        "segment length (below 1).",
        0.2,
    )
    time_scale_bounds: tuple[float, ...] = _f(
        "vector+",
        "-",
        "Free duration: bounds [lower, upper] of the time scale sigma (trial = sigma T), "
        "lower <= 1 <= upper.",
        (0.5, 2.0),
        length=2,
    )
    limit_rounds: int = _f(
        "int0+",
        "-",
        "Re-solves with the violated velocity/acceleration/torque limits tightened when the "
        "dense check exceeds a limit between the NLP's sample points.",
        3,
    )


@dataclass(frozen=True, kw_only=True)
class DesignSpec:
    """``[design]``: the control-point placement NLP (IPOPT)."""

    free_duration: bool = _f("bool", "-", "Let IPOPT change the total duration.", False)
    waypoint_tolerance_m: float = _f(
        "float0+", "m", "Allowed distance from the process waypoints (0: met exactly).", 0.0
    )
    weights: DesignWeightsSpec = _f(
        "section", "-", "Objective weights.", None, cls=DesignWeightsSpec, always=True
    )
    limits: DesignLimitsSpec = _f(
        "section", "-", "Limits of the reference.", None, cls=DesignLimitsSpec, always=True
    )
    solver: DesignSolverSettings = _f(
        "section", "-", "Design NLP settings.", None, cls=DesignSolverSettings, always=True
    )


@dataclass(frozen=True, kw_only=True)
class UncertaintySpec:
    """``[uncertainty]``: the set of plants a certificate over a set covers.

    A member of the set is the ``[plant]`` arm (its lengths and centres of mass) with link masses
    ``s_i [robot].masses_i``, centroidal inertias ``t_i [robot].inertias_i`` (``s_i``, ``t_i``
    anywhere in their ranges, independently) and a tool payload: a point mass at the tip of the
    last link. Scale factors are relative to the controller's model ``[robot]``, so
    ``mass_scale_max = 1.2`` reads "up to 20 % heavier than modelled". Every key defaults to the
    model itself (factor 1, no payload). The sampled study (``rcopt sweep``, docs/sweep.md) adds
    ranges of friction, the repeating disturbance, the base vibration, the centres of mass and
    the torque and sensor noise, each defaulting to the file's value.
    """

    mass_scale_min: tuple[float, ...] = _f(
        "joint+", "-", "Smallest factor on each [robot] link mass.", 1.0
    )
    mass_scale_max: tuple[float, ...] = _f(
        "joint+", "-", "Largest factor on each [robot] link mass.", 1.0
    )
    inertia_scale_min: tuple[float, ...] = _f(
        "joint+", "-", "Smallest factor on each [robot] centroidal inertia.", 1.0
    )
    inertia_scale_max: tuple[float, ...] = _f(
        "joint+", "-", "Largest factor on each [robot] centroidal inertia.", 1.0
    )
    payload_min_kg: float = _f(
        "float0+", "kg", "Smallest tool payload (point mass at the tip of the last link).", 0.0
    )
    payload_max_kg: float = _f("float0+", "kg", "Largest tool payload.", 0.0)
    # Ranges of the sampled study (rcopt sweep, docs/sweep.md). Omitted: the file's value.
    friction_scale_min: tuple[float, ...] = _f(
        "joint0+", "-", "Smallest factor on every [plant.friction] coefficient of a joint "
        "(Coulomb, breakaway and viscous together, so the Stribeck shape is kept).", 1.0
    )
    friction_scale_max: tuple[float, ...] = _f(
        "joint0+", "-", "Largest factor on the [plant.friction] coefficients of a joint.", 1.0
    )
    disturbance_amplitude_min: tuple[float, ...] | None = _f(
        "joint0+", "N m", "Smallest amplitude of [plant.disturbance] (its frequency and offset "
        "are the file's).", None
    )
    disturbance_amplitude_max: tuple[float, ...] | None = _f(
        "joint0+", "N m", "Largest amplitude of [plant.disturbance].", None
    )
    disturbance_phase_min_rad: tuple[float, ...] | None = _f(
        "joint", "rad", "Smallest phase of [plant.disturbance].", None
    )
    disturbance_phase_max_rad: tuple[float, ...] | None = _f(
        "joint", "rad", "Largest phase of [plant.disturbance].", None
    )
    pitch_amplitude_min_rad: float | None = _f(
        "float0+", "rad", "Smallest base pitch amplitude ([base]).", None
    )
    pitch_amplitude_max_rad: float | None = _f(
        "float0+", "rad", "Largest base pitch amplitude.", None
    )
    pitch_frequency_min_hz: float | None = _f(
        "float0+", "Hz", "Smallest base pitch frequency.", None
    )
    pitch_frequency_max_hz: float | None = _f(
        "float0+", "Hz", "Largest base pitch frequency.", None
    )
    heave_amplitude_min_m_s2: float | None = _f(
        "float0+", "m/s^2", "Smallest amplitude of the base's vertical acceleration.", None
    )
    heave_amplitude_max_m_s2: float | None = _f(
        "float0+", "m/s^2", "Largest amplitude of the base's vertical acceleration.", None
    )
    heave_frequency_min_hz: float | None = _f(
        "float0+", "Hz", "Smallest frequency of the vertical vibration.", None
    )
    heave_frequency_max_hz: float | None = _f(
        "float0+", "Hz", "Largest frequency of the vertical vibration.", None
    )
    noise_torque_std_min: tuple[float, ...] | None = _f(
        "joint0+", "N m", "Smallest standard deviation of the plant's non-repeating torque "
        "noise ([plant].noise_torque_std, the simulator's only noise).", None
    )
    noise_torque_std_max: tuple[float, ...] | None = _f(
        "joint0+", "N m", "Largest standard deviation of the torque noise.", None
    )
    com_offset_min_m: tuple[float, ...] | None = _f(
        "joint", "m", "Smallest shift of each link's centre of mass along the link from "
        "[plant].com (negative: towards the joint); the shifted distance must stay >= 0.", None
    )
    com_offset_max_m: tuple[float, ...] | None = _f(
        "joint", "m", "Largest shift of each link's centre of mass along the link.", None
    )
    q_noise_std_min: tuple[float, ...] | None = _f(
        "joint0+", "rad", "Smallest standard deviation of the position-sensor noise "
        "([plant.sensors].q_noise_std; its q_resolution is the file's).", None
    )
    q_noise_std_max: tuple[float, ...] | None = _f(
        "joint0+", "rad", "Largest standard deviation of the position-sensor noise.", None
    )
    dq_noise_std_min: tuple[float, ...] | None = _f(
        "joint0+", "rad/s", "Smallest standard deviation of the rate-sensor noise "
        "([plant.sensors].dq_noise_std).", None
    )
    dq_noise_std_max: tuple[float, ...] | None = _f(
        "joint0+", "rad/s", "Largest standard deviation of the rate-sensor noise.", None
    )
    distribution: str = _f(
        "choice", "-", "How the study samples each range: 'uniform', or 'normal': a normal "
        "centred on the range, truncated to it, with normal_sigmas standard deviations from "
        "the centre to either bound.", "uniform", choices=("uniform", "normal")
    )
    normal_sigmas: float = _f(
        "float+", "-", "Standard deviations from the centre of a range to its bounds "
        "(distribution = 'normal').", 2.0
    )
    seed: int = _f("int0+", "-", "Seed of the study's scrambled Sobol sequence.", 0)


#: Ranges of ``[uncertainty]`` as (min key, max key); the first five have defaults, the rest
#: default to None (the file's value) and must be given in pairs.
UNCERTAINTY_RANGES = (
    ("mass_scale_min", "mass_scale_max"),
    ("inertia_scale_min", "inertia_scale_max"),
    ("payload_min_kg", "payload_max_kg"),
    ("friction_scale_min", "friction_scale_max"),
    ("disturbance_amplitude_min", "disturbance_amplitude_max"),
    ("disturbance_phase_min_rad", "disturbance_phase_max_rad"),
    ("pitch_amplitude_min_rad", "pitch_amplitude_max_rad"),
    ("pitch_frequency_min_hz", "pitch_frequency_max_hz"),
    ("heave_amplitude_min_m_s2", "heave_amplitude_max_m_s2"),
    ("heave_frequency_min_hz", "heave_frequency_max_hz"),
    ("noise_torque_std_min", "noise_torque_std_max"),
    ("com_offset_min_m", "com_offset_max_m"),
    ("q_noise_std_min", "q_noise_std_max"),
    ("dq_noise_std_min", "dq_noise_std_max"),
)


def _check_uncertainty(ctx: _Ctx, spec: ProblemSpec) -> None:
    """Each range of ``[uncertainty]`` is given in full and has min <= max; a shifted centre of
    mass stays on the joint's side (``[plant].com + com_offset_min_m >= 0``, planar arms)."""
    u = spec.uncertainty
    if u is None:
        return
    for kmin, kmax in UNCERTAINTY_RANGES:
        lo, hi = getattr(u, kmin), getattr(u, kmax)
        if (lo is None) != (hi is None):
            given, missing = (kmin, kmax) if hi is None else (kmax, kmin)
            raise ctx.fail(
                _key("uncertainty", given), list(np.atleast_1d(lo if hi is None else hi)),
                f"{missing} too (a range needs both bounds)",
            )
        if lo is None:
            continue
        for j, (a, b) in enumerate(zip(np.atleast_1d(lo), np.atleast_1d(hi), strict=True)):
            if a > b:
                joint = f" (joint {j + 1}: {b} < {a})" if np.ndim(lo) else ""
                raise ctx.fail(
                    _key("uncertainty", kmax),
                    list(hi) if np.ndim(hi) else hi,
                    f"values >= {kmin} = {list(lo) if np.ndim(lo) else lo}{joint}",
                )
    if u.com_offset_min_m is not None:
        if spec.robot.is_urdf:
            raise ctx.fail(
                _key("uncertainty", "com_offset_min_m"), list(u.com_offset_min_m),
                "no centre-of-mass range for a URDF arm ([robot].urdf; the offsets shift the "
                "centres of mass of planar links)",
            )
        com = spec.plant.resolved(spec.robot)["com"]
        for j, (c, lo) in enumerate(zip(com, u.com_offset_min_m, strict=True)):
            if c + lo < 0:
                raise ctx.fail(
                    _key("uncertainty", "com_offset_min_m"), list(u.com_offset_min_m),
                    f"offsets >= -[plant].com (joint {j + 1}: the centre of mass {c:g} m "
                    f"{lo:+g} m = {c + lo:g} m lies behind the joint)",
                )


def rk4_real_axis_limit() -> float:
    """Largest ``x > 0`` with classical RK4 stable on ``[-x, 0]``: ``|R(-x)| <= 1``.

    ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` is RK4's stability function; ``R(-x) = 1`` at the
    real root of ``z^3/24 + z^2/6 + z/2 + 1`` (about -2.785). A pole ``-k`` integrated with step
    ``h`` is stable iff ``k h`` is at most this limit.
    """
    roots = np.roots([1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0])
    real = roots[np.abs(roots.imag) < 1e-12].real
    return float(-real.min())


def rk4_amplification(z: complex | np.ndarray) -> np.ndarray:
    """``|R(z)|``, RK4's amplification of a mode ``exp(lambda t)`` over one step (``z = lambda h``).

    ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``; the mode is integrated stably iff ``|R| <= 1``.

    Examples
    --------
    >>> float(rk4_amplification(-1.0)) < 1, float(rk4_amplification(-3.0)) > 1
    (True, True)
    """
    z = np.asarray(z, dtype=complex)
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def _check_feedback_step(ctx: _Ctx, spec: ProblemSpec) -> None:
    """The nominal error dynamics e'' + Kd e' + Kp e = 0 must be stable under RK4 at step h.

    With the model equal to the plant, computed torque leaves exactly these dynamics per joint
    (formulation.md §2); their poles ``lambda`` outside RK4's stability region (``|R(lambda h)|
    > 1``) make the simulated trial blow up within a few hundred steps, whatever the learning law.
    """
    h = spec.simulation.sample_time_s
    for j, (kp, kd) in enumerate(zip(spec.controller.Kp, spec.controller.Kd, strict=True)):
        poles = np.roots([1.0, kd, kp])
        growth = float(np.max(rk4_amplification(poles * h)))
        if growth > 1.0 + 1e-12:
            real = kd**2 >= 4 * kp  # over-damped: Kd sets the fast pole; else Kp the frequency
            shown = ", ".join(
                f"{p.real:.4g}" if real else f"{p.real:.4g}{p.imag:+.4g}j"
                for p in np.asarray(poles, dtype=complex)
            )
            key = "Kd" if real else "Kp"
            raise ctx.fail(
                f"[controller].{key}",
                list(getattr(spec.controller, key)),
                f"feedback gains whose error dynamics e'' + Kd e' + Kp e = 0 RK4 integrates "
                f"stably at [simulation].sample_time_s = {h:g} s (joint {j + 1}: Kp = {kp:g} "
                f"1/s^2, Kd = {kd:g} 1/s give the poles {shown} 1/s, which RK4 amplifies by "
                f"{growth:.4g} > 1 per step; lower Kp and Kd, or the step)",
            )


@dataclass(frozen=True, kw_only=True)
class VerifySpec:
    """``[verify]``: settings of the stability certificate (rcopt verify, design's stability)."""

    grid_step_deg: float = _f(
        "float+", "deg", "Largest spacing of the theta2 grid the LMIs are imposed on.", 5.0
    )
    decay_margin: float = _f(
        "float+", "-", "Margin m of the decay LMI (<= -m I; the re-check asks m / 10).", 1e-6
    )
    gain_margin: float = _f(
        "float+", "-", "Margin m of the gain LMI (<= -m I; the re-check asks m / 10).", 1e-7
    )
    max_condition: float = _f(
        "float+", "-", "Largest condition number of P in the decay LMI (>= 1).", 1e4
    )


@dataclass(frozen=True, kw_only=True)
class ProblemSpec:
    """A whole problem file. Build it with :func:`load_problem`."""

    source: Path = field(metadata={"kind": "internal"})
    """The file it was read from."""
    task: TaskSpec = _f("section", "-", "What the task is.", cls=TaskSpec, required=True)
    robot: RobotSpec = _f("section", "-", "Nominal model.", cls=RobotSpec, required=True)
    plant: PlantSpec = _f("section", "-", "True plant.", None, cls=PlantSpec, always=True)
    base: BaseSpec = _f("section", "-", "Base vibration.", None, cls=BaseSpec, always=True)
    path: PathSpec | None = _f("section", "-", "Task-space path.", None, cls=PathSpec)
    joint_path: JointPathSpec | None = _f(
        "section", "-", "Joint-space reference.", None, cls=JointPathSpec
    )
    trajectory: TrajectorySpec = _f(
        "section", "-", "Reference splines.", None, cls=TrajectorySpec, always=True
    )
    controller: ControllerSpec = _f("section", "-", "Feedback.", cls=ControllerSpec, required=True)
    observer: ObserverSpec = _f(
        "section", "-", "Disturbance observer.", cls=ObserverSpec, required=True
    )
    ilc: IlcSpec = _f("section", "-", "Learning law.", cls=IlcSpec, required=True)
    simulation: SimulationSpec = _f(
        "section", "-", "Trial rollout.", None, cls=SimulationSpec, always=True
    )
    design: DesignSpec = _f("section", "-", "Reference design.", None, cls=DesignSpec, always=True)
    uncertainty: UncertaintySpec | None = _f(
        "section", "-", "Set of plants.", None, cls=UncertaintySpec
    )
    verify: VerifySpec = _f(
        "section", "-", "Stability certificate.", None, cls=VerifySpec, always=True
    )

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return self.robot.n_joints

    @property
    def duration_s(self) -> float:
        """Duration T of one trial, s."""
        if self.path is not None:
            return float(sum(self.path.durations_s))
        assert self.joint_path is not None
        return float(sum(self.joint_path.segment_durations_s))


# --------------------------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------------------------


class _Ctx:
    def __init__(self, source: Path, n_joints: int | None, dim: int = 2) -> None:
        self.source = source
        self.n = n_joints
        self.dim = dim  # of a tool-tip position: 2 (planar arm) or 3 (URDF arm)

    def missing_section(self, name: str, cls: type) -> ProblemFileError:
        what = (cls.__doc__ or "").strip().splitlines()[0]
        what = what.split(":", 1)[1].strip().rstrip(".") if ":" in what else what
        return ProblemFileError(
            f"{self.source}: [{name}] is missing; expected a [{name}] section ({what})."
        )

    def fail(self, key: str, value: Any, expected: str) -> ProblemFileError:
        text = _as_written(value)
        if len(text) > 80:
            text = text[:77] + "..."
        return ProblemFileError(f"{self.source}: {key} = {text}; expected {expected}.")


def _as_written(value: Any) -> str:
    """A value in an error message as TOML spells it where Python's repr differs (booleans
    ``true``/``false``, also inside lists; ``gravity = True`` read as a Python value)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_as_written(v) for v in value) + "]"
    return repr(value)


def _key(section: str, name: str) -> str:
    return f"[{section}].{name}"


def _did_you_mean(name: str, known: Any, *, brackets: bool = False) -> str:
    """``" did you mean Kd?"`` for the known name closest to a misspelt ``name``, or ``""``."""
    import difflib

    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    if not close:
        lowered = {k.lower(): k for k in known}
        close = [lowered[name.lower()]] if name.lower() in lowered else []
    if not close:
        return ""
    return f" did you mean [{close[0]}]?" if brackets else f" did you mean {close[0]}?"


def _required_key(doc: str, unit: str) -> str:
    """What a missing required key is, from its field's doc and unit, for "expected ...":
    ``"this key (position gain of e'' + Kd e' + Kp e = 0, in 1/s^2; docs/problem-format.md)"``."""
    first, _, rest = doc.rstrip(".").partition(" ")
    if len(first) > 2 and first[0].isupper() and first[1:].replace("-", "").islower():
        first = first.lower()  # "Position gain" -> "position gain"; "Kp", "IPOPT" kept
    unit_txt = "" if unit in ("-", "") else f", in {unit}"
    return f"this key ({' '.join(filter(None, (first, rest)))}{unit_txt}; docs/problem-format.md)"


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _number(ctx: _Ctx, key: str, x: Any, sign: str, what: str | None = None) -> float:
    """``x`` as a finite float with the sign asked (``""``, ``"+"`` > 0, ``"0+"`` >= 0).

    ``what`` is the whole expectation of the message ("2 positive numbers in N m ..."): it
    already says the sign, so nothing is appended to it; by default it is the sign's words.
    """
    what = _SIGN_WORDS[sign] if what is None else what
    if not _is_number(x) or not math.isfinite(float(x)):
        raise ctx.fail(key, x, what)
    v = float(x)
    if (sign == "+" and not v > 0) or (sign == "0+" and not v >= 0):
        raise ctx.fail(key, x, what)
    return v


_SIGN_WORDS = {"": "a number", "+": "a positive number", "0+": "a number >= 0"}
_SIGN_PLURAL = {"": "numbers", "+": "positive numbers", "0+": "numbers >= 0"}


def _parse_value(ctx: _Ctx, key: str, raw: Any, meta: dict[str, Any], unit: str) -> Any:
    kind: str = meta["kind"]
    unit_txt = "" if unit in ("-", "") else f" in {unit}"
    if kind == "cutoff":  # a positive number, or "design" (resolved after loading)
        if raw == "design":
            return raw
        return _number(ctx, key, raw, "+", f"a positive number{unit_txt} or \"design\"")
    if kind.startswith("float"):
        sign = kind[len("float") :]
        return _number(ctx, key, raw, sign, _SIGN_WORDS[sign] + unit_txt)
    if kind in ("int+", "int0+"):
        if not isinstance(raw, int) or isinstance(raw, bool):
            raise ctx.fail(key, raw, "a whole number")
        if kind == "int+" and raw < 1:
            raise ctx.fail(key, raw, "a whole number >= 1")
        if kind == "int0+" and raw < 0:
            raise ctx.fail(key, raw, "a whole number >= 0")
        return int(raw)
    if kind == "positive_or_auto":
        if raw == "auto":
            return raw
        return _number(ctx, key, raw, "+", "a positive number (beta in (N m)^2/rad^2, a step "
                       "fraction with preconditioner = 'model-inverse') or 'auto'")
    if kind == "str":
        if not isinstance(raw, str) or not raw.strip():
            raise ctx.fail(key, raw, "a non-empty string")
        return raw
    if kind == "bool":
        if not isinstance(raw, bool):
            raise ctx.fail(key, raw, "true or false")
        return raw
    if kind == "choice":
        choices = meta["choices"]
        if raw not in choices:
            raise ctx.fail(key, raw, "one of " + ", ".join(repr(c) for c in choices))
        return raw
    if kind == "choice_list":
        choices = meta["choices"]
        if not isinstance(raw, list) or not raw:
            raise ctx.fail(key, raw, "a non-empty list of " + ", ".join(repr(c) for c in choices))
        for i, item in enumerate(raw):
            if item not in choices:
                hint = _did_you_mean(item, choices).strip() if isinstance(item, str) else ""
                listed = ", ".join(repr(c) for c in choices)
                raise ctx.fail(f"{key}[{i}]", item,
                               f"one of {listed}" + (f" ({hint})" if hint else ""))
        if len(set(raw)) != len(raw):
            raise ctx.fail(key, raw, "a list without repeated entries")
        return tuple(raw)
    if kind.startswith("joint"):
        sign = kind[len("joint") :]
        n = ctx.n
        assert n is not None
        words = _SIGN_PLURAL[sign]
        expected = f"{n} {words}{unit_txt} (one per joint) or one number for all joints"
        if _is_number(raw):
            return tuple([_number(ctx, key, raw, sign, expected)] * n)
        if not isinstance(raw, list) or len(raw) != n:
            raise ctx.fail(key, raw, expected)
        entry = f"{_SIGN_WORDS[sign]}{unit_txt} (one per joint)"
        return tuple(_number(ctx, f"{key}[{i}]", x, sign, entry) for i, x in enumerate(raw))
    if kind.startswith("vector"):
        sign = kind[len("vector") :]
        length = meta.get("length")
        count = f"{length} " if length else "a list of "
        words = _SIGN_PLURAL[sign]
        expected = f"{count}{words}{unit_txt}"
        if not isinstance(raw, list) or not raw or (length and len(raw) != length):
            raise ctx.fail(key, raw, expected)
        entry = f"{_SIGN_WORDS[sign]}{unit_txt}"
        return tuple(_number(ctx, f"{key}[{i}]", x, sign, entry) for i, x in enumerate(raw))
    if kind == "int_list":
        length = meta.get("length")
        minimum = meta.get("minimum", 0)
        expected = f"{length} whole numbers >= {minimum}"
        if not isinstance(raw, list) or (length and len(raw) != length):
            raise ctx.fail(key, raw, expected)
        for i, x in enumerate(raw):
            if not isinstance(x, int) or isinstance(x, bool) or x < minimum:
                raise ctx.fail(f"{key}[{i}]", x, f"a whole number >= {minimum}")
        return tuple(int(x) for x in raw)
    if kind == "points":
        if ctx.dim == 2:
            point, what = "[x, y] pair", "a planar arm"
        else:
            point, what = "[x, y, z] point", "a URDF arm"
        if not isinstance(raw, list) or len(raw) < 2:
            raise ctx.fail(key, raw, f"a list of at least 2 {point}s in m")
        pts = []
        for i, p in enumerate(raw):
            ok = isinstance(p, list) and len(p) == ctx.dim
            if not ok or not all(_is_number(c) and math.isfinite(c) for c in p):
                raise ctx.fail(f"{key}[{i}]", p,
                               f"an {point} of numbers in m (the tool tip of {what})")
            pts.append(tuple(float(c) for c in p))
        return tuple(pts)
    if kind == "orientations":
        expected = (
            "one [roll, pitch, yaw] in rad for all parts, or three of them (approach, process, "
            "retract)"
        )

        def triple(x: Any) -> bool:
            return (
                isinstance(x, list)
                and len(x) == 3
                and all(_is_number(c) and math.isfinite(c) for c in x)
            )

        if triple(raw):
            return tuple([tuple(float(c) for c in raw)] * 3)
        if isinstance(raw, list) and len(raw) == 3 and all(triple(r) for r in raw):
            return tuple(tuple(float(c) for c in r) for r in raw)
        if isinstance(raw, list) and len(raw) == 3 and all(isinstance(r, list) for r in raw):
            i = next(i for i, r in enumerate(raw) if not triple(r))  # three parts, one bad
            raise ctx.fail(f"{key}[{i}]", raw[i], "a [roll, pitch, yaw] of 3 numbers in rad")
        raise ctx.fail(key, raw, expected)
    if kind == "gravity":
        if ctx.dim == 2:
            return _number(ctx, key, raw, "", f"a number in {unit} (planar arm: g along -y)")
        expected = f"[gx, gy, gz] in {unit} in the base link's frame (a URDF arm)"
        if (
            not isinstance(raw, list)
            or len(raw) != 3
            or not all(_is_number(c) and math.isfinite(c) for c in raw)
        ):
            raise ctx.fail(key, raw, expected)
        return tuple(float(c) for c in raw)
    if kind == "matrix_joint":
        n = ctx.n
        expected = f"a list of at least 2 rows of {n} numbers in rad (one per joint)"
        if not isinstance(raw, list) or len(raw) < 2:
            raise ctx.fail(key, raw, expected)
        rows = []
        for i, r in enumerate(raw):
            ok = isinstance(r, list) and len(r) == n
            if not ok or not all(_is_number(c) and math.isfinite(c) for c in r):
                raise ctx.fail(f"{key}[{i}]", r, f"a row of {n} numbers in rad (one per joint)")
            rows.append(tuple(float(c) for c in r))
        return tuple(rows)
    raise AssertionError(f"unknown field kind {kind}")  # pragma: no cover


def _parse_section(ctx: _Ctx, cls: type, table: Any, name: str) -> Any:
    if not isinstance(table, dict):
        raise ctx.fail(f"[{name}]", table, "a table (section)")
    known = {f.name: f for f in dataclasses.fields(cls) if f.metadata.get("kind") != "internal"}
    for k in table:
        if k not in known:
            hint = ", ".join(sorted(known))
            raise ctx.fail(
                _key(name, k),
                table[k],
                f"a known key of [{name}] (unknown key, a typo?{_did_you_mean(k, known)}): {hint}",
            )
    values: dict[str, Any] = {}
    for fname, f in known.items():
        meta = f.metadata
        key = _key(name, fname)
        if meta["kind"] == "section":
            sub = f"{name}.{fname}"
            if fname in table:
                values[fname] = _parse_section(ctx, meta["cls"], table[fname], sub)
            elif meta.get("always"):
                values[fname] = _parse_section(ctx, meta["cls"], {}, sub)
            elif meta.get("required"):
                raise ctx.missing_section(sub, meta["cls"])
            continue
        if fname not in table:
            if f.default is dataclasses.MISSING:
                raise ProblemFileError(
                    f"{ctx.source}: {key} is missing; expected "
                    f"{_required_key(meta['doc'], meta['unit'])}."
                )
            default = f.default
            if default is not None and meta["kind"].startswith("joint"):
                default = tuple([float(default)] * (ctx.n or 0))
            values[fname] = default
            continue
        values[fname] = _parse_value(ctx, key, table[fname], meta, meta["unit"])
    return cls(**values)


def _check_planar_inertia(ctx: _Ctx, spec: ProblemSpec) -> None:
    """Every link of the planar model and plant has inertia about its joint."""
    assert spec.robot.masses is not None and spec.robot.lengths is not None
    true = spec.plant.resolved(spec.robot)
    for label, masses, com, inertias in (
        ("robot", spec.robot.masses, spec.robot.com or spec.robot.lengths, spec.robot.inertias),
        ("plant", true["masses"], true["com"], true["inertias"]),
    ):
        for j in range(len(masses)):
            if masses[j] * com[j] ** 2 + inertias[j] <= 0:
                raise ctx.fail(
                    _key(label, "com"),
                    list(com),
                    f"link {j + 1} to have inertia about its joint (m lc^2 + I > 0)",
                )


def _check_consistency(ctx: _Ctx, spec: ProblemSpec) -> None:
    """Cross-key checks that no single key can express."""
    for label, fr in (
        ("robot.friction", spec.robot.friction),
        ("plant.friction", spec.plant.friction),
    ):
        if fr is not None and fr.breakaway_torque is not None:
            for j, (brk, c) in enumerate(zip(fr.breakaway_torque, fr.coulomb_torque, strict=True)):
                if brk < c:
                    raise ctx.fail(
                        _key(label, "breakaway_torque"),
                        list(fr.breakaway_torque),
                        f"breakaway torque >= coulomb_torque for every joint (joint {j + 1}: "
                        f"{brk} < {c})",
                    )
    if not spec.robot.is_urdf:
        _check_planar_inertia(ctx, spec)
    if (spec.path is None) == (spec.joint_path is None):
        raise ProblemFileError(
            f"{ctx.source}: [path] and [joint_path] = "
            f"{'both given' if spec.path else 'both missing'}; expected exactly one of them "
            "(a task-space path or a joint-space reference)."
        )
    if spec.path is not None:
        a, b = spec.path.parts
        m = len(spec.path.waypoints)
        if not 0 < a < b < m - 1:
            raise ctx.fail(
                "[path].parts",
                [a, b],
                f"two indices 0 < start < end < {m - 1} (the last waypoint index), so that "
                "each of the three parts has at least one move",
            )
        dwell = spec.path.dwell_s
        if dwell is not None:
            if len(dwell) != m:
                raise ctx.fail(
                    "[path].dwell_s", list(dwell), f"{m} dwell times (one per waypoint) in s"
                )
            own = (range(0, a), range(a, b + 1), range(b + 1, m))
            names = ("approach", "process", "retract")
            for p, (name, idx) in enumerate(zip(names, own, strict=True)):
                total = sum(dwell[k] for k in idx)
                if total >= spec.path.durations_s[p]:
                    raise ctx.fail(
                        "[path].dwell_s",
                        list(dwell),
                        f"dwells in the {name} part ({total:g} s) shorter than its duration "
                        f"{spec.path.durations_s[p]:g} s, leaving time to move",
                    )
    if spec.joint_path is not None:
        m = len(spec.joint_path.waypoints_rad)
        if len(spec.joint_path.segment_durations_s) != m - 1:
            raise ctx.fail(
                "[joint_path].segment_durations_s",
                list(spec.joint_path.segment_durations_s),
                f"{m - 1} durations (one per move between the {m} waypoints)",
            )
    _check_uncertainty(ctx, spec)
    h = spec.simulation.sample_time_s
    if spec.observer.enabled and spec.observer.form == "A":
        # The simulator integrates the observer pole -K with RK4 at step h (rcopt.simulation).
        limit = rk4_real_axis_limit()
        worst = max(spec.observer.gain)
        if worst * h > limit:
            raise ctx.fail(
                "[observer].gain",
                list(spec.observer.gain),
                f"gains with K h <= {limit:.4f}, the real-axis stability limit of RK4 at "
                f"[simulation].sample_time_s = {h:g} s, i.e. K <= {limit / h:.1f} 1/s "
                f"(got K h = {worst * h:.4g})",
            )
    _check_feedback_step(ctx, spec)
    steps = spec.duration_s / h
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ctx.fail(
            "[simulation].sample_time_s",
            h,
            f"a step that divides the trial's duration {spec.duration_s:g} s into whole steps",
        )
    shift = spec.ilc.Delta_s / h
    if abs(shift - round(shift)) > 1e-9 * max(1.0, shift):
        raise ctx.fail(
            "[ilc].Delta_s",
            spec.ilc.Delta_s,
            f"a whole number of samples of [simulation].sample_time_s = {h:g} s",
        )
    if spec.duration_s < 10 * h:
        raise ctx.fail(
            "[simulation].sample_time_s",
            h,
            f"a step much shorter than the trial's duration {spec.duration_s} s",
        )
    if spec.ilc.Delta_s > 0.5 * spec.duration_s:
        raise ctx.fail(
            "[ilc].Delta_s",
            spec.ilc.Delta_s,
            f"a time shift below half the trial ({spec.duration_s} s)",
        )
    if spec.ilc.q_filter_design == "requested" and spec.ilc.form != "scaled":
        raise ctx.fail(
            "[ilc].q_filter_cutoff_hz",
            "design",
            "a number in Hz with [ilc].form = 'torque' (\"design\" designs from the scaled "
            "law's decoupled map; set form = 'scaled' or give the cutoff)",
        )
    if spec.ilc.q_filter_cutoff_hz is not None and spec.ilc.q_filter_cutoff_hz >= 0.5 / h:
        raise ctx.fail(
            "[ilc].q_filter_cutoff_hz",
            spec.ilc.q_filter_cutoff_hz,
            f"a cutoff below the Nyquist frequency {0.5 / h:g} Hz",
        )
    if spec.ilc.step_fraction >= 2:
        raise ctx.fail(
            "[ilc].step_fraction",
            spec.ilc.step_fraction,
            "a fraction below 2 (beta ||G||^2 < 2 is the gradient law's monotone-convergence "
            "bound on the model)",
        )
    if spec.ilc.preconditioner != "none" and spec.ilc.step_rule == "norm":
        raise ctx.fail(
            "[ilc].preconditioner",
            spec.ilc.preconditioner,
            "'none' with step_rule = 'norm', or step_rule = 'line-search' or 'conjugate' (the "
            "step along a preconditioned direction is the exact one on the model)",
        )
    if spec.ilc.max_step is not None and spec.ilc.step_rule != "line-search":
        raise ctx.fail(
            "[ilc].max_step",
            spec.ilc.max_step,
            f"no max_step with step_rule = {spec.ilc.step_rule!r}, or step_rule = "
            "'line-search' (the 'norm' step is fixed; a 'conjugate' direction carries the "
            "previous ones, which the step bound does not cover)",
        )
    if spec.ilc.adjoint_around == "first-trial" and spec.ilc.preconditioner == "none":
        raise ctx.fail(
            "[ilc].adjoint_around",
            spec.ilc.adjoint_around,
            "'each-trial' with preconditioner = 'none' ('first-trial' uses the linearisation "
            "the 'model-inverse' preconditioner stores)",
        )
    if spec.ilc.relaxation > 1:
        raise ctx.fail(
            "[ilc].relaxation",
            spec.ilc.relaxation,
            "a step fraction in (0, 1] (the norm-optimal law's monotone range on the model)",
        )
    _check_relaxation_schedule(spec.ilc, ctx)
    if any(r + s <= 0 for r, s in zip(spec.ilc.weight_input_change, spec.ilc.weight_input,
                                      strict=True)):
        raise ctx.fail(
            "[ilc].weight_input_change",
            list(spec.ilc.weight_input_change),
            "weights with weight_input_change + weight_input > 0 for every joint (the "
            "norm-optimal step must be unique)",
        )
    if spec.ilc.converged_ratio >= 1:
        raise ctx.fail(
            "[ilc].converged_ratio",
            spec.ilc.converged_ratio,
            "a fraction below 1 of the first trial's RMS error",
        )
    if spec.base.pitch_amplitude_rad > 0 and spec.base.pitch_frequency_hz == 0:
        raise ctx.fail(
            "[base].pitch_frequency_hz", 0.0, "a frequency > 0 when pitch_amplitude_rad > 0"
        )
    if spec.base.heave_amplitude_m_s2 > 0 and spec.base.heave_frequency_hz == 0:
        raise ctx.fail(
            "[base].heave_frequency_hz", 0.0, "a frequency > 0 when heave_amplitude_m_s2 > 0"
        )
    lim = spec.design.limits
    if lim.position_min_rad is not None and lim.position_max_rad is not None:
        if any(lo >= hi for lo, hi in zip(lim.position_min_rad, lim.position_max_rad, strict=True)):
            raise ctx.fail(
                "[design.limits].position_max_rad",
                list(lim.position_max_rad),
                f"values above position_min_rad = {list(lim.position_min_rad)}",
            )


#: Keys that only a planar arm has, and keys that only a URDF arm has, by section.
_PLANAR_ONLY = {
    "robot": ("masses", "lengths", "com", "inertias"),
    "plant": ("masses", "lengths", "com", "inertias"),
    "path": ("elbow",),
}
_URDF_ONLY = {
    "robot": ("base_link", "tip_link", "pitch_axis"),
    "plant": ("mass_scale", "payload_kg", "payload_offset_m"),
    "path": ("orientation_rpy_rad", "ik_start_rad", "ik_step_m", "min_singular_value"),
}


def _check_relaxation_schedule(il: IlcSpec, ctx: _Ctx) -> None:
    """``[ilc]`` relaxation_final, relaxation_trials, relaxation_schedule: a whole schedule or
    none (a key of it alone would silently not act)."""
    if il.relaxation_final is not None and il.relaxation_final > 1:
        raise ctx.fail(
            "[ilc].relaxation_final",
            il.relaxation_final,
            "a step fraction in (0, 1] (the norm-optimal law's monotone range on the model)",
        )
    if il.relaxation_final is not None and il.relaxation_trials is None:
        raise ctx.fail(
            "[ilc].relaxation_trials",
            None,
            f"a number of updates >= 1 with [ilc].relaxation_final = {il.relaxation_final:g} "
            "(how many updates the schedule takes to reach it)",
        )
    if il.relaxation_final is None and il.relaxation_trials is not None:
        raise ctx.fail(
            "[ilc].relaxation_trials",
            il.relaxation_trials,
            "no relaxation_trials without [ilc].relaxation_final (the fraction the schedule "
            "ends at); omit both for a constant [ilc].relaxation",
        )
    if il.relaxation_final is None and il.relaxation_schedule != "step":
        raise ctx.fail(
            "[ilc].relaxation_schedule",
            il.relaxation_schedule,
            "a schedule only with [ilc].relaxation_final and relaxation_trials; omit it for a "
            "constant [ilc].relaxation",
        )


def _read_urdf(ctx: _Ctx, robot: dict[str, Any]) -> tuple[Path, JointLimits]:
    """The URDF file of ``[robot].urdf`` (relative to the problem file) and its joints."""
    raw = robot["urdf"]
    if not isinstance(raw, str) or not raw.strip():
        raise ctx.fail("[robot].urdf", raw, "the path of a URDF file, relative to the problem file")
    path = Path(raw) if Path(raw).is_absolute() else ctx.source.parent / raw
    if not path.is_file():
        shipped = problems_dir() / raw  # a copied task: its URDF stayed beside the original
        raise ctx.fail(
            "[robot].urdf",
            raw,
            "a URDF file relative to the problem file's folder ("
            + (f"{path} is a folder" if path.is_dir() else f"no file {path}") + "); "
            + (f"copy {shipped} to {path} too, or give its absolute path: urdf = "
               f'"{shipped.as_posix()}"' if not Path(raw).is_absolute() and shipped.is_file()
               else "give an absolute path, or copy the URDF beside the problem file"),
        )
    links = {}
    for key in ("base_link", "tip_link"):
        if key in robot:
            links[key] = _parse_value(ctx, f"[robot].{key}", robot[key], {"kind": "str"}, "-")
    try:
        limits = urdf_joint_limits(path, links.get("base_link"), links.get("tip_link"))
    except InputError as err:
        if isinstance(getattr(err, "key", None), str):  # rcopt.urdf.UrdfLinkError: name the key
            raise ctx.fail(f"[robot].{err.key}", err.value, err.expected) from err
        raise ProblemFileError(
            f"{ctx.source}: [robot].urdf = {raw!r}; expected a serial arm URDF "
            f"(with base_link / tip_link as given): {err}"
        ) from err
    return path, limits


def _check_urdf_keys(ctx: _Ctx, data: dict[str, Any]) -> None:
    """A URDF arm takes none of the planar arm's keys (the URDF holds them)."""
    for section, keys in _PLANAR_ONLY.items():
        table = data.get(section)
        for key in keys:
            if isinstance(table, dict) and key in table:
                raise ctx.fail(
                    _key(section, key),
                    table[key],
                    f"no {key} with [robot].urdf (a planar arm's key; the URDF gives the "
                    "links)" + ("" if section != "plant" else ", use mass_scale or payload_kg"),
                )
    if not isinstance(data.get("path"), dict):
        return
    if "orientation_rpy_rad" not in data["path"]:
        raise ProblemFileError(
            f"{ctx.source}: [path].orientation_rpy_rad is missing; expected the tool's "
            "orientation per part (roll, pitch, yaw in rad) for a URDF arm."
        )


def _check_planar_keys(ctx: _Ctx, data: dict[str, Any]) -> None:
    """A planar arm takes none of the URDF arm's keys."""
    for section, keys in _URDF_ONLY.items():
        table = data.get(section)
        for key in keys:
            if isinstance(table, dict) and key in table:
                raise ctx.fail(
                    _key(section, key),
                    table[key],
                    f"no {key} for a planar arm (a URDF arm's key; give [robot].urdf)",
                )


def load_problem(path: str | Path) -> ProblemSpec:
    """Read and validate a problem file.

    Parameters
    ----------
    path : str or pathlib.Path
        A TOML file (see docs/problem-format.md).

    Returns
    -------
    ProblemSpec
        The frozen, validated specification.

    Raises
    ------
    ProblemFileError
        If the file cannot be read, is not valid TOML, or any key is missing, unknown, of the
        wrong type or out of range. The message names the file, key, value and expectation.

    Examples
    --------
    >>> spec = load_problem(problems_dir() / "painting.toml")
    >>> spec.robot.masses
    (5.0, 3.0)
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise ProblemFileError(f"{source}: no such file; expected a TOML problem file.") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ProblemFileError(f"{source}: cannot be read ({err}); expected a TOML file.") from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ProblemFileError(f"{source}: not valid TOML: {err}.") from err

    ctx = _Ctx(source, None)
    top = {f.name: f for f in dataclasses.fields(ProblemSpec) if f.metadata["kind"] != "internal"}
    for k in data:
        if k not in top:
            listed = ", ".join(f"[{t}]" for t in top)
            hint = _did_you_mean(k, top, brackets=True)
            if isinstance(data[k], dict):  # a table: no value to show
                raise ProblemFileError(
                    f"{source}: [{k}] is an unknown section (a typo?{hint}); expected one of "
                    f"{listed}."
                )
            raise ctx.fail(
                k, data[k], f"a section, one of {listed} (a key above the first section "
                f"header, or a typo?{hint})",
            )
    robot = data.get("robot")
    if robot is None:
        raise ctx.missing_section("robot", RobotSpec)
    if not isinstance(robot, dict):
        raise ctx.fail("[robot]", robot, "a table (section)")
    limits: JointLimits | None = None
    urdf_path: Path | None = None
    if "urdf" in robot:
        urdf_path, limits = _read_urdf(ctx, robot)
        ctx.n, ctx.dim = len(limits.names), 3
    else:
        masses = robot.get("masses")
        if masses is None:
            raise ProblemFileError(
                f"{source}: [robot].masses is missing; expected the link masses in kg, one per "
                "joint (a planar arm), or urdf = a URDF file."
            )
        ctx.n = len(_parse_value(ctx, "[robot].masses", masses, {"kind": "vector+"}, "kg"))
        if "lengths" not in robot:
            raise ProblemFileError(
                f"{source}: [robot].lengths is missing; expected "
                f"{_required_key('Link lengths l_i, joint to joint.', 'm')}."
            )
    if limits is not None:
        _check_urdf_keys(ctx, data)
    else:
        _check_planar_keys(ctx, data)
    values: dict[str, Any] = {"source": source}
    for name, f in top.items():
        meta = f.metadata
        if name in data:
            values[name] = _parse_section(ctx, meta["cls"], data[name], name)
        elif meta.get("always"):
            values[name] = _parse_section(ctx, meta["cls"], {}, name)
        elif meta.get("required"):
            raise ctx.missing_section(name, meta["cls"])
        else:
            values[name] = None
    obs = values["observer"]
    if obs.gain is None:
        if obs.enabled:
            raise ProblemFileError(
                f"{source}: [observer].gain is missing; expected the observer gain per joint "
                "(1/s for form A, kg m^2/s for form B), or enabled = false."
            )
        values["observer"] = dataclasses.replace(obs, gain=tuple([0.0] * ctx.n))
    if limits is not None:
        extra: dict[str, Any] = {"urdf_path": urdf_path, "joint_limits": limits}
        if "gravity" not in robot:
            extra["gravity"] = (0.0, 0.0, -9.81)
        values["robot"] = dataclasses.replace(values["robot"], **extra)
    il = values.get("ilc")
    if il is not None and il.q_filter_cutoff_hz == "design":
        values["ilc"] = dataclasses.replace(il, q_filter_cutoff_hz=None,
                                            q_filter_design="requested")
    spec = ProblemSpec(**values)
    _check_consistency(ctx, spec)
    return spec


def problems_dir() -> Path:
    """The folder of the problem files that ship with rcopt.

    They are package data (``rcopt/problems/`` in the source tree), found with
    :mod:`importlib.resources`, so a plain ``pip install`` has them as well as a checkout.

    Returns
    -------
    pathlib.Path
        The folder holding ``painting.toml``, ``welding.toml``, ...

    Examples
    --------
    >>> (problems_dir() / "painting.toml").is_file()
    True
    """
    return Path(os.fspath(resources.files("rcopt").joinpath("problems")))


def list_problems() -> list[tuple[str, Path]]:
    """Names and paths of the shipped problem files, sorted by name.

    Examples
    --------
    >>> "painting" in [name for name, _ in list_problems()]
    True
    """
    d = problems_dir()
    return sorted((p.stem, p) for p in d.glob("*.toml"))


def resolve_task(task: str | Path) -> Path:
    """Turn a shipped task name or a file path into the path of a problem file.

    A value naming an existing file, ending in ``.toml`` or holding a path separator is a path;
    anything else is the name of a file under :func:`problems_dir`.

    Parameters
    ----------
    task : str or pathlib.Path
        ``"painting"``, ``"welding"``, ... (see :func:`list_problems`) or a path.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ProblemFileError
        If ``task`` is neither a path nor the name of a shipped problem file; the message lists
        the shipped names and suggests passing a path.

    Examples
    --------
    >>> resolve_task("painting").name
    'painting.toml'
    """
    p = Path(task)
    text = str(task)
    if p.suffix == ".toml" or p.exists() or "/" in text or os.sep in text:
        shipped = problems_dir() / p.name
        if not p.exists() and p.parent == Path(".") and p.suffix == ".toml" and shipped.is_file():
            # "painting.toml" typed for the shipped task: it is not in the current folder
            raise ProblemFileError(
                f"{text!r}: no such file in the current folder; expected a path to a TOML "
                f"problem file, or a shipped task's name: {p.stem!r} is {shipped}."
            )
        return p
    candidate = problems_dir() / f"{text}.toml"
    if not candidate.is_file():
        shipped_names = [name for name, _ in list_problems()]
        names = ", ".join(shipped_names) or "none"
        hint = _did_you_mean(text, shipped_names).strip()
        raise ProblemFileError(
            f"{text!r}: no shipped problem file of that name{f' ({hint})' if hint else ''}; "
            f"expected one of the shipped tasks ({names}) or the path to a TOML problem file "
            f"(for a file in the current folder, write ./{text}.toml)."
        )
    return candidate


def field_table(cls: type) -> list[tuple[str, str, str, Any]]:
    """(key, unit, meaning, default) rows of a spec class, for documentation and its test."""
    rows = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if meta.get("kind") in (None, "internal", "section"):
            continue
        default = "required" if f.default is dataclasses.MISSING else f.default
        rows.append((f.name, meta["unit"], meta["doc"], default))
    return rows


def section_classes() -> dict[str, type]:
    """Every section of a problem file and its spec class, nested sections dotted."""
    out: dict[str, type] = {}

    def walk(prefix: str, cls: type) -> None:
        for f in dataclasses.fields(cls):
            if f.metadata.get("kind") == "section":
                name = f"{prefix}.{f.name}" if prefix else f.name
                out[name] = f.metadata["cls"]
                walk(name, f.metadata["cls"])

    walk("", ProblemSpec)
    return out


def as_array(values: tuple[float, ...] | None) -> np.ndarray | None:
    """A per-joint tuple as a float array (None stays None)."""
    return None if values is None else np.asarray(values, dtype=float)


def _fmt(values: tuple[float, ...] | None, unit: str = "") -> str:
    if values is None:
        return "none"
    body = ", ".join(f"{v:g}" for v in values)
    return f"[{body}]" + (f" {unit}" if unit else "")


def _summarize_planar(spec: ProblemSpec) -> list[str]:
    """The robot and plant lines of a planar arm's summary."""
    r, p = spec.robot, spec.plant
    true = p.parameters(r)
    assert isinstance(r.gravity, float)
    lines = [
        f"robot       {r.n_joints} joints; masses {_fmt(r.masses, 'kg')}, lengths "
        f"{_fmt(r.lengths, 'm')}, com {_fmt(r.com or r.lengths, 'm')}, inertias "
        f"{_fmt(r.inertias, 'kg m^2')}, g = {r.gravity:g} m/s^2",
        f"            modelled friction: {'none' if r.friction is None else 'yes'}",
    ]
    diffs = [
        name
        for name in ("masses", "lengths", "com", "inertias")
        if getattr(true, name) != getattr(r.parameters(), name)
    ]
    plant = (
        f"true {', '.join(f'{d} {_fmt(getattr(true, d))}' for d in diffs)}"
        if diffs
        else ("same parameters as the model")
    )
    lines.append(f"plant       {plant}")
    if true.friction is not None:
        kinds = [
            "Stribeck" if jf.breakaway_torque is not None else "Coulomb+viscous"
            for jf in true.friction
        ]
        lines.append(f"            friction: {', '.join(kinds)} (per joint)")
    return lines


def _summarize_urdf(spec: ProblemSpec) -> list[str]:
    """The robot and plant lines of a URDF arm's summary."""
    r, p = spec.robot, spec.plant
    assert r.joint_limits is not None and isinstance(r.gravity, tuple)
    g = ", ".join(f"{x:g}" for x in r.gravity)
    lines = [
        f"robot       {r.n_joints} joints from {r.urdf} ({r.base_link or 'root'} -> "
        f"{r.tip_link or 'tip'}): {', '.join(r.joint_limits.names)}; g = [{g}] m/s^2",
        f"            modelled friction: {'none' if r.friction is None else 'yes'}",
    ]
    diffs = []
    if p.mass_scale is not None and any(s != 1.0 for s in p.mass_scale):
        diffs.append(f"link masses x {_fmt(p.mass_scale)}")
    if p.payload_kg > 0:
        diffs.append(
            f"payload {p.payload_kg:g} kg at {_fmt(p.payload_offset_m, 'm')} in the tool frame"
        )
    lines.append(f"plant       {'true ' + ', '.join(diffs) if diffs else 'same as the model'}")
    friction = p.friction if p.friction is not None else r.friction
    if friction is not None:
        kinds = [
            "Stribeck" if jf.breakaway_torque is not None else "Coulomb+viscous"
            for jf in friction.joints()
        ]
        lines.append(f"            friction: {', '.join(kinds)} (per joint)")
    return lines


def summarize(spec: ProblemSpec) -> str:
    """A human-readable, multi-line summary of a validated problem (``rcopt check``)."""
    r, p = spec.robot, spec.plant
    h = spec.simulation.sample_time_s
    n_samples = int(round(spec.duration_s / h)) + 1
    lines = [
        f"{spec.source}: valid",
        f"task        {spec.task.name}: {spec.task.description}",
        *(_summarize_urdf(spec) if r.is_urdf else _summarize_planar(spec)),
    ]
    if p.disturbance is not None:
        d = p.disturbance
        lines.append(
            f"            tau_d = {_fmt(d.offset)} + {_fmt(d.amplitude)} sin(2 pi "
            f"{_fmt(d.frequency_hz)} Hz t + {_fmt(d.phase_rad)}) N m"
        )
    if any(p.noise_torque_std):
        lines.append(f"            torque noise std {_fmt(p.noise_torque_std, 'N m')}")
    if p.disturbance is not None and any(
        p.disturbance.amplitude_rel_std + p.disturbance.phase_std_rad
    ):
        lines.append(
            f"            tau_d varies per trial: amplitude rel. std "
            f"{_fmt(p.disturbance.amplitude_rel_std)}, phase std "
            f"{_fmt(p.disturbance.phase_std_rad, 'rad')}"
        )
    s_ = p.sensors
    if s_ is not None and any(s_.q_noise_std + s_.dq_noise_std + s_.q_resolution):
        lines.append(
            f"            sensors: q noise std {_fmt(s_.q_noise_std, 'rad')}, dq noise std "
            f"{_fmt(s_.dq_noise_std, 'rad/s')}, encoder resolution {_fmt(s_.q_resolution, 'rad')}"
        )
    if any(p.initial_q_std + p.initial_dq_std):
        lines.append(
            f"            initial-state error std {_fmt(p.initial_q_std, 'rad')}, "
            f"{_fmt(p.initial_dq_std, 'rad/s')}"
        )
    b = spec.base
    lines.append(
        f"base        pitch {b.pitch_amplitude_rad:g} rad at {b.pitch_frequency_hz:g} Hz, "
        f"heave {b.heave_amplitude_m_s2:g} m/s^2 at {b.heave_frequency_hz:g} Hz"
    )
    if spec.path is not None:
        a, e = spec.path.parts
        m = len(spec.path.waypoints)
        lines.append(
            f"path        {m} task-space waypoints; approach 0-{a}, process {a}-{e}, retract "
            f"{e}-{m - 1}; durations {_fmt(spec.path.durations_s, 's')}; "
            + (
                "tool orientation (rpy) "
                + " / ".join(_fmt(o, "rad") for o in spec.path.orientation_rpy_rad)
                if spec.path.orientation_rpy_rad is not None
                else f"elbow {spec.path.elbow}"
            )
        )
    else:
        jp = spec.joint_path
        assert jp is not None
        lines.append(
            f"joint path  {len(jp.waypoints_rad)} joint-space waypoints, {jp.profile} moves of "
            f"{_fmt(jp.segment_durations_s, 's')}"
        )
    t = spec.trajectory
    lines.append(
        f"trajectory  methods {', '.join(t.methods)}; placement {t.placement}; control points "
        f"{list(t.control_points)}; importance {_fmt(t.importance)}"
    )
    c = spec.controller
    lines.append(
        f"controller  computed torque, Kp {_fmt(c.Kp, '1/s^2')}, Kd {_fmt(c.Kd, '1/s')}, "
        f"torque limit {_fmt(c.torque_limit, 'N m')}"
    )
    o = spec.observer
    lines.append(
        f"observer    {'form ' + o.form + ', gain ' + _fmt(o.gain) if o.enabled else 'off'}"
    )
    il = spec.ilc
    delta = int(round(il.Delta_s / h))
    qf = "none" if il.q_filter_cutoff_hz is None else f"{il.q_filter_cutoff_hz:g} Hz"
    lines.append(
        f"ilc         {il.form} form, kp {_fmt(il.kp)}, kd {_fmt(il.kd)}, Delta {il.Delta_s:g} s "
        f"({delta} sample{'s' if delta != 1 else ''}), Q-filter {qf}, {il.iterations} trials"
    )
    if il.law == "norm-optimal":
        lines.append(
            f"            law norm-optimal: weights error {_fmt(il.weight_error, '1/rad^2')}, "
            f"input change {_fmt(il.weight_input_change)}, input {_fmt(il.weight_input)} 1/(N m)^2"
            + ("" if il.relaxation == 1 and il.relaxation_final is None
               else f", step fraction {il.relaxation:g}")
            + ("" if il.relaxation_final is None
               else f" ({il.relaxation_schedule} schedule to {il.relaxation_final:g} over "
                    f"{il.relaxation_trials} updates)")
        )
    elif il.law == "gradient":
        lines.append(
            f"            law gradient: step fraction {il.step_fraction:g} of the model's bound, "
            f"at most {il.norm_iterations} power iterations"
            if il.step_rule == "norm" else
            f"            law gradient: step rule {il.step_rule}, {il.step_fraction:g} x the "
            f"exact step, preconditioner {il.preconditioner}"
            + (f" (R {_fmt(il.preconditioner_weight)} 1/(N m)^2)"
               if il.preconditioner != "none" else "")
            + f", adjoint around {il.adjoint_around.replace('-', ' ')}"
            + ("" if il.max_step is None else ", each step cut to " + (
                "the largest bound the plant condition proves (max_step = 'auto')"
                if il.max_step == "auto" else f"beta <= {il.max_step:g}"))
        )
    lines.append(
        f"simulation  RK4, h = {h:g} s, T = {spec.duration_s:g} s, {n_samples} samples per trial"
    )
    lim = spec.design.limits
    lines.append(
        f"design      velocity {_fmt(lim.velocity_rad_s, 'rad/s')}, acceleration "
        f"{_fmt(lim.acceleration_rad_s2, 'rad/s^2')}, torque {_fmt(lim.torque_Nm, 'N m')}"
    )
    lines += _summarize_uncertainty(spec)
    return "\n".join(lines)


def _summarize_uncertainty(spec: ProblemSpec) -> list[str]:
    """The ``[uncertainty]`` ranges that differ from the file's own value, one per line
    (``--scope set`` certificates and ``rcopt sweep`` cover them)."""
    u = spec.uncertainty
    if u is None:
        return []
    ranges = []
    for lo_key, hi_key in UNCERTAINTY_RANGES:
        lo, hi = getattr(u, lo_key), getattr(u, hi_key)
        if lo is None or (lo == hi and lo_key in _UNCERTAINTY_IDENTITY
                          and lo == _UNCERTAINTY_IDENTITY[lo_key](spec)):
            continue
        name = lo_key.replace("_min", "")
        unit = _UNCERTAINTY_UNITS.get(lo_key, "")
        name = name.removesuffix("_" + unit.replace("/", "_").replace("^", "").lower()
                                 .replace(" ", "_")) if unit else name
        ranges.append(
            f"{name} {_fmt_end(lo)} to {_fmt_end(hi)}{' ' + unit if unit else ''}")
    head = f"uncertainty {u.distribution} sampling, seed {u.seed}"
    if not ranges:
        return [f"{head}; every range is the file's own value"]
    return [f"{head}; " + ranges[0], *(f"            {r}" for r in ranges[1:])]


def _fmt_end(v: Any) -> str:
    """One end of an ``[uncertainty]`` range: a number or a per-joint vector."""
    return f"{v:g}" if isinstance(v, float | int) else _fmt(v)


#: Ranges whose default is not "the file's value" but a fixed identity (factor 1, no payload).
_UNCERTAINTY_IDENTITY = {
    "mass_scale_min": lambda spec: (1.0,) * spec.robot.n_joints,
    "inertia_scale_min": lambda spec: (1.0,) * spec.robot.n_joints,
    "payload_min_kg": lambda spec: 0.0,
    "friction_scale_min": lambda spec: (1.0,) * spec.robot.n_joints,
}
_UNCERTAINTY_UNITS = {
    "payload_min_kg": "kg", "disturbance_amplitude_min": "N m",
    "disturbance_phase_min_rad": "rad", "pitch_amplitude_min_rad": "rad",
    "pitch_frequency_min_hz": "Hz", "heave_amplitude_min_m_s2": "m/s^2",
    "heave_frequency_min_hz": "Hz", "noise_torque_std_min": "N m", "com_offset_min_m": "m",
    "q_noise_std_min": "rad", "dq_noise_std_min": "rad/s",
}


def require_q_filter_resolved(spec: ProblemSpec, what: str) -> None:
    """Refuse a problem whose ``[ilc].q_filter_cutoff_hz = "design"`` is not resolved yet.

    The cutoff is designed once, from a simulation, by :func:`rcopt.q_filter.resolve_q_filter`
    (every CLI command and :func:`rcopt.pipeline.design` call it); ``what`` (say
    ``"rcopt.simulation.simulate"``) would otherwise run without the filter the file asks for.

    Raises
    ------
    InputError
        Naming the file, the key, and what to call first.
    """
    if spec.ilc.q_filter_design == "requested":
        raise InputError(
            f"{spec.source}: [ilc].q_filter_cutoff_hz = \"design\" is not resolved; expected "
            f"spec = rcopt.q_filter.resolve_q_filter(spec) before {what} (it designs the "
            "cutoff once; without it the law would run with no Q-filter)")
