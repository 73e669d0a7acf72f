r"""One trial setup: everything a trial of a problem needs, built once.

A trial of a problem (formulation.md §2 and §3) runs over :math:`t \in [0, T]` with N = T / h
steps of the sample time h. The simulator (:func:`rcopt.simulation.simulate`), the sampled-data
loop of the C package and the certificate's ILC analysis all need the same things: N, h, the
sample grid :math:`t_k = k h` and the half-step grid :math:`t_j = j h / 2` of the RK4 stages,
the reference sampled on it, the scenario tables (disturbance, base motion:
:mod:`rcopt.scenario`), the learning law with its scaling table :math:`M_n(q_r(t_k))`, the
initial state, the rollout's parameter layout and the plant noise of trial i.
:func:`trial_setup` builds them once into a frozen :class:`TrialSetup`, so every consumer
describes the same horizon (with ``[design].free_duration`` the designed reference's duration,
not the file's).

Examples
--------
>>> from rcopt.problem import load_problem, problems_dir
>>> setup = trial_setup(load_problem(problems_dir() / "painting.toml"))
>>> setup.n_steps, setup.sample_time_s, setup.stages.shape
(6000, 0.001, (6000, 39))
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rcopt._validation import check_scalar
from rcopt.arms import model_arm, plant_arm
from rcopt.errors import InputError
from rcopt.ilc import AnticipatoryILC, delta_samples
from rcopt.observer import DisturbanceObserver, disturbance_observer
from rcopt.problem import ProblemSpec, require_q_filter_resolved
from rcopt.robot import RobotModel
from rcopt.scenario import (
    TrialConditions,
    TrialDraws,
    base_motion_expr,
    disturbance_expr,
    disturbance_table,
    noise_for_trial,
    noise_stream,
    sample_reference,
    tabulate,
    trial_draws,
)

__all__ = ["RolloutLayout", "TrialSetup", "trial_setup", "whole_steps"]


def whole_steps(duration_s: float, sample_time_s: float, *, source: str = "") -> int:
    """N = T / h, the number of steps of a trial, checked to be a whole number.

    Parameters
    ----------
    duration_s : float
        Trial duration T, s.
    sample_time_s : float
        Sample time (RK4 step) h, s.
    source : str
        The problem file, for the message.

    Returns
    -------
    int
        N.

    Raises
    ------
    InputError
        When T / h is not a whole number (to 1e-9 relative).

    Examples
    --------
    >>> whole_steps(4.0, 0.001)
    4000
    """
    T = check_scalar("duration_s", duration_s, positive=True)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    N = int(round(T / h))
    if N < 1 or abs(N * h - T) > 1e-9 * max(1.0, T):
        where = f"{source}: " if source else ""
        raise InputError(
            f"{where}trial duration {T} s is not a whole number of steps of "
            f"[simulation].sample_time_s = {h} s; expected T / h to be an integer."
        )
    return N


@dataclass(frozen=True, kw_only=True)
class RolloutLayout:
    """Sizes and column order of the compiled rollout's inputs and outputs.

    One column per step; per sample (rows of the tables):

    - ``held`` (2 n, + 2 n with ``sensing``): u_l, then the noise torque, N m [, then the
      position- and rate-sensor noise n_q (rad), n_dq (rad/s)], held over the step;
    - ``stage`` (m = 4 n, + 5 with a moving base): q_r, dq_r, ddq_r, the disturbance tau_d
      [, the base inputs of :data:`rcopt.dynamics.BASE_INPUTS`]; a step's stage row is the stage
      vector at t_k, t_k + h/2 and t_k + h (3 m);
    - ``params`` (3 n): Kp, Kd, the observer gain;
    - ``signals`` (6 n, + 2 n with ``sensing``): e = q_r - q, de, tau, tau_hat, the lumped
      tau_d, u_b [, the measured q_m, dq_m of :func:`rcopt.scenario.measured_expr`];
    - ``sums`` (5 n): sum e^2, max |e|, sum tau^2, sum (tau_d - tau_hat)^2, max |tau_d - tau_hat|.
    """

    n: int
    """Number of joints."""
    n_obs: int
    """Number of observer states."""
    moving_base: bool
    """Whether the stage vector carries the base inputs."""
    sensing: bool = False
    """Whether the controller sees measured signals that differ from the true ones (sensor
    noise, encoder quantisation): ``held`` then carries the sensor noise and ``signals`` the
    measured q_m, dq_m."""

    #: The names of the signal blocks, n rows each, in order (without ``sensing``).
    SIGNALS = ("e", "de", "tau", "tau_hat", "tau_d", "u_b")
    #: The signal blocks added with ``sensing``.
    SENSED = ("q_m", "dq_m")

    @property
    def signal_names(self) -> tuple[str, ...]:
        """The signal blocks of this layout, in order."""
        return self.SIGNALS + (self.SENSED if self.sensing else ())
    #: The names of the stage blocks, in order (``base`` has 5 rows, only with a moving base).
    STAGE = ("q_r", "dq_r", "ddq_r", "tau_d", "base")

    @property
    def nx(self) -> int:
        """State size: q, dq, z."""
        return 2 * self.n + self.n_obs

    @property
    def stage(self) -> int:
        """Stage vector size m."""
        return 4 * self.n + (5 if self.moving_base else 0)

    @property
    def held(self) -> int:
        """Held inputs per sample: u_l, noise torque [, n_q, n_dq]."""
        return (4 if self.sensing else 2) * self.n

    @property
    def n_params(self) -> int:
        """Kp, Kd, observer gain."""
        return 3 * self.n

    @property
    def n_signals(self) -> int:
        """Signals per sample, see :attr:`signal_names`."""
        return len(self.signal_names) * self.n

    @property
    def n_sums(self) -> int:
        """Running metrics of a trial."""
        return 5 * self.n

    def signal(self, name: str) -> slice:
        """The rows of the signal block ``name`` (one of :attr:`signal_names`)."""
        j = self.signal_names.index(name)
        return slice(j * self.n, (j + 1) * self.n)

    def params(self, Kp: Any, Kd: Any, gain: Any) -> np.ndarray:
        """The params vector, shape (3 n,): Kp (1/s^2), Kd (1/s), observer gain."""
        parts = [np.asarray(a, dtype=float).reshape(self.n) for a in (Kp, Kd, gain)]
        return np.concatenate(parts)

    def stage_vector(self, q_r: Any, dq_r: Any, ddq_r: Any, tau_d: Any, base: Any = None) -> Any:
        """Stage vectors in :attr:`STAGE` order: numpy rows (hstack) or a CasADi column."""
        if self.moving_base != (base is not None):
            raise InputError(
                f"base is {'missing' if base is None else 'given'}; expected "
                f"{'the 5 base inputs' if self.moving_base else 'none'} for this layout."
            )
        parts = [q_r, dq_r, ddq_r, tau_d] + ([base] if base is not None else [])
        if any(isinstance(p, ca.SX | ca.MX | ca.DM) for p in parts):
            return ca.vertcat(*parts)
        return np.hstack([np.asarray(p, dtype=float) for p in parts])

    def stage_table(self, stage_half: np.ndarray) -> np.ndarray:
        """Stage rows of the N steps from the stage vectors on the half grid.

        Parameters
        ----------
        stage_half : numpy.ndarray, shape (2 N + 1, m)

        Returns
        -------
        numpy.ndarray, shape (N, 3 m)
            Row k: the stage vector at t_k, t_k + h/2, t_k + h.
        """
        N2 = stage_half.shape[0] - 1
        return np.hstack([stage_half[0:N2:2], stage_half[1:N2:2], stage_half[2::2]])


@dataclass(frozen=True, kw_only=True)
class TrialSetup:
    """What a trial of a problem needs, built once by :func:`trial_setup`.

    Arrays are read-only; shapes use N steps, N + 1 samples, n joints.
    """

    spec: ProblemSpec = field(repr=False)
    """The problem."""
    n_joints: int
    """n."""
    n_steps: int
    """N = T / h."""
    sample_time_s: float
    """h, s."""
    duration_s: float
    """T = N h, s (the designed duration with ``[design].free_duration``)."""
    t: np.ndarray = field(repr=False)
    """Sample times t_k = k h, shape (N + 1,), s."""
    t_half: np.ndarray = field(repr=False)
    """Half-step grid t_j = j h / 2, shape (2 N + 1,), s."""
    reference_half: tuple[np.ndarray, np.ndarray, np.ndarray] = field(repr=False)
    """q_r, dq_r, ddq_r on the half grid, each (2 N + 1, n)."""
    q_r: np.ndarray = field(repr=False)
    """Reference at the samples, (N + 1, n), rad."""
    dq_r: np.ndarray = field(repr=False)
    """Reference rate at the samples, (N + 1, n), rad/s."""
    ddq_r: np.ndarray = field(repr=False)
    """Reference acceleration at the samples, (N + 1, n), rad/s^2."""
    disturbance_half: np.ndarray = field(repr=False)
    """tau_d(t_j) of ``[plant.disturbance]`` on the half grid, (2 N + 1, n), N m."""
    base_half: np.ndarray | None = field(repr=False)
    """Base inputs on the half grid, (2 N + 1, 5), or None for a fixed base."""
    stages: np.ndarray = field(repr=False)
    """The rollout's stage table, (N, 3 m) (:meth:`RolloutLayout.stage_table`)."""
    plant: RobotModel = field(repr=False)
    """The true arm of ``[plant]`` (:func:`rcopt.arms.plant_arm`)."""
    model: RobotModel = field(repr=False)
    """The nominal model of ``[robot]``."""
    observer_form: str
    """``"A"``, ``"B"`` or ``"none"`` (:attr:`rcopt.problem.ObserverSpec.effective_form`)."""
    observer: DisturbanceObserver = field(repr=False)
    """The observer on the nominal model."""
    layout: RolloutLayout
    """The rollout's column layout."""
    params: np.ndarray = field(repr=False)
    """Kp, Kd, observer gain in :meth:`RolloutLayout.params` order, (3 n,)."""
    x0: np.ndarray = field(repr=False)
    """Initial state (q_r(0), dq_r(0), z0) with tau_hat(0) = 0, (nx,)."""
    M_ref: np.ndarray | None = field(repr=False)
    """M_n(q_r(t_k)), (N + 1, n, n), kg m^2, for the scaled learning law; else None."""
    law: AnticipatoryILC = field(repr=False)
    """The learning law of ``[ilc]`` on this grid."""
    torque_limit: np.ndarray | None = field(repr=False)
    """``[controller].torque_limit``, N m, or None."""
    noise_std: np.ndarray = field(repr=False)
    """``[plant].noise_torque_std``, (n,), N m."""
    seed: int | None
    """``[plant].seed``."""
    conditions: TrialConditions = field(repr=False)
    """The levels of what does not repeat (sensors, disturbance variation, initial state)."""
    disturbance_basis: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    r"""When the disturbance varies from trial to trial: its sinusoid with the phase shifted by
    0 and by pi/2 on the half grid, :math:`a_j\sin\theta_j(t)` and :math:`a_j\cos\theta_j(t)`,
    each (2 N + 1, n), N m (:func:`rcopt.scenario.disturbance_table`); else None."""

    @property
    def z0(self) -> np.ndarray:
        """Observer part of :attr:`x0`, (n_z,)."""
        return self.x0[2 * self.n_joints :]

    def noise(self, i: int) -> np.ndarray | None:
        """The plant noise of trial ``i`` (1-based), (N + 1, n), N m, or None without noise
        (:func:`rcopt.scenario.noise_for_trial`)."""
        return noise_for_trial(self.seed, i, (self.n_steps + 1, self.n_joints), self.noise_std)

    def noise_stream(self) -> Iterator[np.ndarray | None]:
        """The noise of trials 1, 2, ... in order (:func:`rcopt.scenario.noise_stream`)."""
        return noise_stream(self.seed, (self.n_steps + 1, self.n_joints), self.noise_std)

    def draws(self) -> Iterator[TrialDraws]:
        """Everything that does not repeat, for trials 1, 2, ... in order
        (:func:`rcopt.scenario.trial_draws`; its torque noise is :meth:`noise_stream`'s)."""
        return trial_draws(self.conditions, self.n_steps + 1)

    def draws_for_trial(self, i: int) -> TrialDraws:
        """The draws of trial ``i`` (1-based) of :meth:`draws`."""
        trial = int(check_scalar("i", i, integer=True, positive=True))
        stream = self.draws()
        for _ in range(trial - 1):
            next(stream)
        return next(stream)

    def stages_for(self, draws: TrialDraws) -> np.ndarray:
        """The stage table of a trial, (N, 3 m): :attr:`stages` with the trial's disturbance
        (amplitude and phase of its draws); :attr:`stages` itself when they do not vary."""
        if draws.amplitude_scale is None or self.disturbance_basis is None:
            return self.stages
        # a s sin(theta + delta) = s (a sin(theta) cos(delta) + a cos(theta) sin(delta)): the
        # trial's tau_d from the two tables of disturbance_expr built once, not per trial.
        a_sin, a_cos = self.disturbance_basis
        s, d = draws.amplitude_scale, draws.phase_shift_rad
        offset = self.disturbance_half - a_sin
        tau_d = offset + s * (a_sin * np.cos(d) + a_cos * np.sin(d))
        n, m, N = self.n_joints, self.layout.stage, self.n_steps
        out = np.array(self.stages)
        # the tau_d block of the stage vectors at t_k, t_k + h/2, t_k + h (stage_table's rows)
        for b, rows in enumerate((slice(0, 2 * N, 2), slice(1, 2 * N, 2), slice(2, None, 2))):
            out[:, b * m + 3 * n : b * m + 4 * n] = tau_d[rows]
        return out

    def x0_for(self, draws: TrialDraws) -> np.ndarray:
        r"""The initial state of a trial, (nx,): :attr:`x0` moved by the trial's initial-state
        error, :math:`q(0) = q_r(0) + \delta q_i`, :math:`\dot q(0) = \dot q_r(0) + \delta\dot
        q_i`, and the observer state that makes :math:`\hat\tau_d(0) = 0` there; :attr:`x0`
        itself without an initial-state error."""
        if draws.q0_error is None:
            return self.x0
        n = self.n_joints
        q0 = self.q_r[0] + draws.q0_error
        dq0 = self.dq_r[0] + draws.dq0_error
        gain = self.params[2 * n :]
        return np.concatenate([q0, dq0, self.observer.initial_state(q0, dq0, gain)])


def _frozen(a: Any) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=float)
    arr.setflags(write=False)
    return arr


def trial_setup(
    spec: ProblemSpec,
    reference: Callable[..., np.ndarray] | tuple[Any, Any, Any] | None = None,
    duration_s: float | None = None,
) -> TrialSetup:
    r"""Build the :class:`TrialSetup` of a problem, a reference and a trial duration.

    Parameters
    ----------
    spec : ProblemSpec
        The problem (:func:`rcopt.problem.load_problem`).
    reference : callable or tuple, optional
        ``ref(t, nu)`` (a :class:`rcopt.splines.Trajectory`, say) or (q_r, dq_r, ddq_r) sampled
        on the half-step grid (:func:`rcopt.scenario.sample_reference`). Default:
        :func:`rcopt.trajectory.reference_for`.
    duration_s : float, optional
        Trial duration T, s; default ``spec.duration_s``. A reference designed with
        ``[design].free_duration`` passes its own
        (:attr:`rcopt.trajectory.ReferenceDesign.duration_s`).

    Returns
    -------
    TrialSetup

    Raises
    ------
    InputError
        When T is not a whole number of steps, or the reference does not fit the grid.

    Notes
    -----
    Every trial starts from the same state: the plant at the reference's initial point and
    rate, :math:`q(0) = q_r(0)`, :math:`\dot q(0) = \dot q_r(0)`, and the observer state that
    makes :math:`\hat\tau_d(0) = 0` (:attr:`TrialSetup.x0`), unless ``[plant]`` sets an
    initial-state error (:meth:`TrialSetup.x0_for`). What does not repeat from trial to trial
    (noise, sensors, the disturbance's variation, the initial-state error) is drawn by
    :meth:`TrialSetup.draws` and enters the one compiled rollout as its inputs (held columns,
    stage table, initial state). The scaled learning law uses the table
    :math:`M_n(q_r(t_k))` (Eq. 18 in [1], formulation.md §3).
    """
    require_q_filter_resolved(spec, "rcopt.trial.trial_setup")
    n = spec.n_joints
    h = spec.simulation.sample_time_s
    T = spec.duration_s if duration_s is None else check_scalar(
        "duration_s", duration_s, positive=True
    )
    N = whole_steps(T, h, source=spec.source)
    if reference is None:
        from rcopt.trajectory import reference_for

        reference = reference_for(spec)
    plant = plant_arm(spec)
    model = model_arm(spec)
    form = spec.observer.effective_form
    observer = disturbance_observer(model, form)

    t = np.arange(N + 1) * h
    t_half = np.arange(2 * N + 1) * (0.5 * h)
    q_r, dq_r, ddq_r = sample_reference(reference, t_half, n)
    base = tabulate(base_motion_expr, spec, t_half)
    tau_d = tabulate(disturbance_expr, spec, t_half)
    conditions = TrialConditions.from_spec(spec)
    layout = RolloutLayout(n=n, n_obs=observer.n_states, moving_base=base is not None,
                           sensing=conditions.sensing)
    stages = layout.stage_table(layout.stage_vector(q_r, dq_r, ddq_r, tau_d, base))
    gain = np.asarray(spec.observer.gain, dtype=float)
    params = layout.params(spec.controller.Kp, spec.controller.Kd, gain)
    q_r_s, dq_r_s, ddq_r_s = q_r[::2], dq_r[::2], ddq_r[::2]
    x0 = np.concatenate([q_r_s[0], dq_r_s[0], observer.initial_state(q_r_s[0], dq_r_s[0], gain)])

    M_ref = None
    if spec.ilc.form == "scaled":
        Mmap = model.M.map(N + 1, "serial")
        # casadi stacks the N + 1 matrices (n x n) side by side: block k is M_n(q_r(t_k)).
        M_ref = _frozen(np.asarray(Mmap(q_r_s.T)).reshape(n, N + 1, n).transpose(1, 0, 2))
    law = AnticipatoryILC(
        form=spec.ilc.form,
        kp=spec.ilc.kp,
        kd=spec.ilc.kd,
        delta=delta_samples(spec.ilc.Delta_s, h),
        sample_time_s=h,
        cutoff_hz=spec.ilc.q_filter_cutoff_hz,
        M_ref=M_ref,
    )
    limit = spec.controller.torque_limit
    return TrialSetup(
        spec=spec,
        n_joints=n,
        n_steps=N,
        sample_time_s=h,
        duration_s=T,
        t=_frozen(t),
        t_half=_frozen(t_half),
        reference_half=(_frozen(q_r), _frozen(dq_r), _frozen(ddq_r)),
        q_r=_frozen(q_r_s),
        dq_r=_frozen(dq_r_s),
        ddq_r=_frozen(ddq_r_s),
        disturbance_half=_frozen(tau_d),
        base_half=None if base is None else _frozen(base),
        stages=_frozen(stages),
        plant=plant,
        model=model,
        observer_form=form,
        observer=observer,
        layout=layout,
        params=_frozen(params),
        x0=_frozen(x0),
        M_ref=M_ref,
        law=law,
        torque_limit=None if limit is None else _frozen(limit),
        noise_std=_frozen(spec.plant.noise_torque_std),
        seed=spec.plant.seed,
        conditions=conditions,
        disturbance_basis=_disturbance_basis(spec, t_half, tau_d, conditions),
    )


def _disturbance_basis(
    spec: ProblemSpec, t_half: np.ndarray, tau_d: np.ndarray, conditions: TrialConditions
) -> tuple[np.ndarray, np.ndarray] | None:
    """a sin(theta(t)) and a cos(theta(t)) on the half grid, for a varying disturbance."""
    if not conditions.varying_disturbance:
        return None
    n = spec.n_joints
    ones = np.ones(n)
    a_sin = tau_d - disturbance_table(spec, t_half, 0 * ones, 0 * ones)  # remove the offset
    a_cos = disturbance_table(spec, t_half, ones, 0.5 * np.pi * ones) - (tau_d - a_sin)
    return _frozen(a_sin), _frozen(a_cos)
