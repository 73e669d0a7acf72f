#!/usr/bin/env python
"""Hand-written numpy RK4 baseline (and accuracy oracle) for the ILC speed benchmark.

This script is deliberately independent of the ``rcopt`` package: it is what a
typical user writes by hand.  It is the *accuracy oracle* for the benchmark,
so it favours clarity over speed (a plain Python loop over 4000 RK4 steps per
trial, small numpy arrays, ``np.linalg.solve`` for the 2x2 systems).

Reference workload
------------------
* 2-link planar arm, point masses at the link ends.  True plant
  m1 = 5, m2 = 3 kg; the controller's nominal model m1 = 5.5, m2 = 2.7 kg;
  l1 = l2 = 1 m, g = 9.81 m/s^2.
* Plant: ``M(q) qdd + C(q, qd) qd + g(q) + 0.5 tanh(qd/0.01) + d(t) = tau``,
  ``d(t) = [2 sin(2 pi 0.5 t) + 1, 1.5 cos(2 pi 0.7 t)]`` (same every trial).
* Reference: quintic rest-to-rest move [0, 0] -> [1.0, -0.8] rad in 2 s, then
  back to [0, 0] in the next 2 s (T = 4 s), analytic q_r, qd_r, qdd_r.
* Feedback (computed torque on the nominal model), Kp = 100 I, Kd = 20 I:
  ``u_b = Mn(q) (qdd_r + Kd (qd_r - qd) + Kp (q_r - q)) + Cn qd + gn``.
* Disturbance observer, X = 20 I, L = X Mn(q)^-1, z(0) = 0:
  ``tau_hat = z + X qd``,
  ``zdot = -L z + L (Cn qd + gn - tau - X qd)``.
* ``tau = u_b + u_l - tau_hat``.  Reference, disturbance, feedback and
  observer are evaluated at the RK4 stage times from the stage state
  (continuous-time controller); only ``u_l`` is held (ZOH) over each step at
  its left sample's value.
* Learning (no Q-filter): ``u_l,1 = 0``,
  ``u_l,i+1(t_k) = u_l,i(t_k) + Mn(q_r(t_k)) (5 e_i(t_k+10) + 0.5 edot_i(t_k+10))``
  with ``e = q_r - q``, ``edot = qd_r - qd`` and the index k+10 clamped to
  the last sample (k = 0..4000).
* RK4, h = 1 ms, 4001 samples t_k = k h on [0, 4] s, x = [q, qd, z] (6
  states), x(0) = 0.  RMS of a trial = sqrt(mean_k |q_r(t_k) - q(t_k)|^2).

Usage::

    python benchmarks/ilc_numpy_rk4.py --trials 80

prints ONE JSON line with ``wall_s``, ``per_step_ns``, ``n_trials``,
``rms_per_trial`` (and a few descriptive extras).  ``run(n_trials)`` returns
the same dict (plus nothing that is not JSON-serialisable).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

# ----------------------------------------------------------------------------
# Workload constants
# ----------------------------------------------------------------------------
M1_TRUE, M2_TRUE = 5.0, 3.0
M1_NOM, M2_NOM = 5.5, 2.7
L1, L2 = 1.0, 1.0
GRAV = 9.81

FRICTION_GAIN = 0.5
FRICTION_VEL = 0.01

KP = 100.0
KD = 20.0
X_OBS = 20.0

LEARN_KP = 5.0
LEARN_KD = 0.5
LEAD = 10

H = 1e-3
N_STEPS = 4000
N_SAMPLES = N_STEPS + 1
T_FINAL = N_STEPS * H  # 4 s

Q_GOAL = np.array([1.0, -0.8])
T_MOVE = 2.0

DEFAULT_TRIALS = 80


# ----------------------------------------------------------------------------
# Model
# ----------------------------------------------------------------------------
def mass_matrix(q, m1, m2):
    c2 = math.cos(q[1])
    m12 = m2 * L2**2 + m2 * L1 * L2 * c2
    return np.array(
        [
            [(m1 + m2) * L1**2 + m2 * L2**2 + 2.0 * m2 * L1 * L2 * c2, m12],
            [m12, m2 * L2**2],
        ]
    )


def coriolis_matrix(q, qd, m1, m2):
    hh = m2 * L1 * L2 * math.sin(q[1])
    return hh * np.array([[-qd[1], -(qd[0] + qd[1])], [qd[0], 0.0]])


def gravity_vector(q, m1, m2):
    c1 = math.cos(q[0])
    c12 = math.cos(q[0] + q[1])
    return np.array(
        [
            (m1 + m2) * GRAV * L1 * c1 + m2 * GRAV * L2 * c12,
            m2 * GRAV * L2 * c12,
        ]
    )


def disturbance(t):
    return np.array(
        [
            2.0 * math.sin(2.0 * math.pi * 0.5 * t) + 1.0,
            1.5 * math.cos(2.0 * math.pi * 0.7 * t),
        ]
    )


def reference(t):
    """Analytic q_r, qd_r, qdd_r at time t (s)."""
    if t <= T_MOVE:
        u = t / T_MOVE
        sign = 1.0
        offset = 0.0
    else:
        u = (t - T_MOVE) / T_MOVE
        sign = -1.0
        offset = 1.0
    u = min(max(u, 0.0), 1.0)
    s = 10.0 * u**3 - 15.0 * u**4 + 6.0 * u**5
    ds = (30.0 * u**2 - 60.0 * u**3 + 30.0 * u**4) / T_MOVE
    dds = (60.0 * u - 180.0 * u**2 + 120.0 * u**3) / T_MOVE**2
    return (
        Q_GOAL * (offset + sign * s),
        Q_GOAL * (sign * ds),
        Q_GOAL * (sign * dds),
    )


def rhs(t, x, u_l):
    """Closed-loop right-hand side; u_l is the (held) learning torque."""
    q = x[0:2]
    qd = x[2:4]
    z = x[4:6]
    q_r, qd_r, qdd_r = reference(t)

    # controller (nominal model)
    Mn = mass_matrix(q, M1_NOM, M2_NOM)
    Cn = coriolis_matrix(q, qd, M1_NOM, M2_NOM)
    gn = gravity_vector(q, M1_NOM, M2_NOM)
    u_b = Mn @ (qdd_r + KD * (qd_r - qd) + KP * (q_r - q)) + Cn @ qd + gn
    tau_hat = z + X_OBS * qd
    tau = u_b + u_l - tau_hat
    # zdot = -L z + L (Cn qd + gn - tau - X qd),  L = X Mn^-1
    zdot = X_OBS * np.linalg.solve(Mn, Cn @ qd + gn - tau - X_OBS * qd - z)

    # true plant
    M = mass_matrix(q, M1_TRUE, M2_TRUE)
    C = coriolis_matrix(q, qd, M1_TRUE, M2_TRUE)
    g = gravity_vector(q, M1_TRUE, M2_TRUE)
    friction = FRICTION_GAIN * np.tanh(qd / FRICTION_VEL)
    qdd = np.linalg.solve(M, tau - C @ qd - g - friction - disturbance(t))

    return np.concatenate((qd, qdd, zdot))


# ----------------------------------------------------------------------------
# One trial and the ILC loop
# ----------------------------------------------------------------------------
def sample_times():
    return np.arange(N_SAMPLES) * H


def reference_samples():
    t = sample_times()
    q_r = np.empty((N_SAMPLES, 2))
    qd_r = np.empty((N_SAMPLES, 2))
    for k, tk in enumerate(t):
        q_r[k], qd_r[k], _ = reference(tk)
    return q_r, qd_r


def simulate_trial(u_l):
    """RK4 over one trial. u_l: (4001, 2), held over [t_k, t_k+1). Returns x (4001, 6)."""
    x = np.zeros((N_SAMPLES, 6))
    for k in range(N_STEPS):
        tk = k * H
        xk = x[k]
        uk = u_l[k]
        k1 = rhs(tk, xk, uk)
        k2 = rhs(tk + 0.5 * H, xk + 0.5 * H * k1, uk)
        k3 = rhs(tk + 0.5 * H, xk + 0.5 * H * k2, uk)
        k4 = rhs(tk + H, xk + H * k3, uk)
        x[k + 1] = xk + (H / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def learning_update(u_l, e, edot, q_r):
    """u_l,i+1(t_k) = u_l,i(t_k) + Mn(q_r(t_k)) (5 e(t_k+10) + 0.5 edot(t_k+10))."""
    idx = np.minimum(np.arange(N_SAMPLES) + LEAD, N_SAMPLES - 1)
    v = LEARN_KP * e[idx] + LEARN_KD * edot[idx]
    u_new = np.empty_like(u_l)
    for k in range(N_SAMPLES):
        u_new[k] = u_l[k] + mass_matrix(q_r[k], M1_NOM, M2_NOM) @ v[k]
    return u_new


def rms_error(e):
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def run(n_trials: int = DEFAULT_TRIALS) -> dict:
    """Run n_trials ILC trials; return the benchmark dict (JSON-serialisable)."""
    n_trials = int(n_trials)
    if n_trials < 1:
        raise ValueError("n_trials must be >= 1")
    q_r, qd_r = reference_samples()
    u_l = np.zeros((N_SAMPLES, 2))
    rms = []
    t0 = time.perf_counter()
    for _ in range(n_trials):
        x = simulate_trial(u_l)
        e = q_r - x[:, 0:2]
        edot = qd_r - x[:, 2:4]
        rms.append(rms_error(e))
        u_l = learning_update(u_l, e, edot, q_r)
    wall = time.perf_counter() - t0
    return {
        "baseline": "numpy_rk4",
        "wall_s": wall,
        "per_step_ns": wall / (n_trials * N_STEPS) * 1e9,
        "per_trial_s": wall / n_trials,
        "n_trials": n_trials,
        "n_steps_per_trial": N_STEPS,
        "rms_per_trial": rms,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=DEFAULT_TRIALS)
    args = ap.parse_args(argv)
    print(json.dumps(run(args.trials)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
