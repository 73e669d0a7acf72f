"""The casadi Functions only the C package carries (the deployed loop's own Functions,
controller step and plant, are in :mod:`rcopt.sampled_loop`, whose oracle they also serve).

Examples
--------
>>> from rcopt.problem import load_problem, problems_dir
>>> from rcopt.codegen._functions import simulation_step_function
>>> step, params = simulation_step_function(load_problem(problems_dir() / "painting.toml"))
>>> step.name(), step.name_in(), params.shape
('rcopt_sim_rk4', ['t', 'x', 'u_l', 'noise', 'ref'], (6,))
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from rcopt.arms import model_arm, plant_arm
from rcopt.observer import disturbance_observer
from rcopt.problem import ProblemSpec
from rcopt.scenario import base_motion_expr, disturbance_expr
from rcopt.simulation import ClosedLoopRollout


def simulation_step_function(spec: ProblemSpec) -> tuple[ca.Function, np.ndarray]:
    """rcopt.simulation's own RK4 step, for the example's continuous-time check.

    Wraps :attr:`rcopt.simulation.ClosedLoopRollout.step` (the feedback and the observer
    evaluated at the RK4 stage times, u_l held) with the gains compiled in and the disturbance
    and base motion computed from t.

    Returns
    -------
    casadi.Function ``rcopt_sim_rk4(t, x, u_l, noise, ref) -> x_next``
        x = (q, dq, z), shape (2 n + n_z,); ``ref`` shape (9 n,): q_r, dq_r, ddq_r at t,
        t + h/2 and t + h.
    numpy.ndarray
        The gains vector (Kp, Kd, observer gain) used, shape (3 n,).
    """
    n = spec.n_joints
    h = spec.simulation.sample_time_s
    moving = base_motion_expr(spec, ca.SX.sym("t")) is not None
    rollout = ClosedLoopRollout(
        plant_arm(spec),
        model_arm(spec),
        observer_form=spec.observer.effective_form,
        n_steps=1, sample_time_s=h, torque_limit=spec.controller.torque_limit,
        moving_base=moving, backend="vm",
    )
    lay = rollout.layout
    params = lay.params(spec.controller.Kp, spec.controller.Kd, spec.observer.gain)
    nx = lay.nx
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", nx)
    u_l = ca.SX.sym("u_l", n)
    noise = ca.SX.sym("noise", n)
    ref = ca.SX.sym("ref", 9 * n)
    stages = []
    for j, c in enumerate((0.0, 0.5 * h, h)):
        r = ref[3 * n * j : 3 * n * (j + 1)]
        tau_d, base = disturbance_expr(spec, t + c), base_motion_expr(spec, t + c)
        stages.append(lay.stage_vector(r[:n], r[n : 2 * n], r[2 * n :], tau_d, base))
    x_next, _, _ = rollout.step(x, ca.DM.zeros(lay.n_sums), ca.vertcat(u_l, noise),
                                ca.vertcat(*stages), ca.DM(params))
    fn = ca.Function("rcopt_sim_rk4", [t, x, u_l, noise, ref], [ca.densify(x_next)],
                     ["t", "x", "u_l", "noise", "ref"], ["x_next"], {"cse": True})
    return fn, params



def observer_estimate_function(spec: ProblemSpec) -> ca.Function:
    r"""The observer's estimate at one sample, for the target to log:
    ``rcopt_obs_estimate(q, dq, z) -> tau_hat``.

    :math:`\hat\tau_d = z + p(q, \dot q)` (:attr:`rcopt.observer.DisturbanceObserver.output`)
    with the file's gain compiled in, the value the controller step uses at that sample; zeros
    without an observer. A model-based learning law updated on a host needs it per sample
    (:attr:`rcopt.learning.TrialData.tau_hat`).

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> fn = observer_estimate_function(load_problem(problems_dir() / "painting.toml"))
    >>> fn.name(), fn.name_in(), fn.name_out()
    ('rcopt_obs_estimate', ['q', 'dq', 'z'], ['tau_hat'])
    """
    n = spec.n_joints
    obs = disturbance_observer(model_arm(spec), spec.observer.effective_form)
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    z = ca.SX.sym("z", obs.n_states)
    tau_hat = (obs.output(q, dq, z, ca.DM(np.asarray(spec.observer.gain, dtype=float)))
               if obs.n_states else ca.SX.zeros(n))
    return ca.Function("rcopt_obs_estimate", [q, dq, z], [ca.densify(tau_hat)],
                       ["q", "dq", "z"], ["tau_hat"], {"cse": True})
