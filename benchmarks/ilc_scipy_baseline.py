#!/usr/bin/env python
"""scipy solve_ivp baseline for the ILC speed benchmark ("the way a typical user writes it").

Independent of the ``rcopt`` package.  Same workload as
``benchmarks/ilc_numpy_rk4.py`` (see its docstring for the full statement):
2-link planar arm (true m1 = 5, m2 = 3; nominal 5.5, 2.7; l1 = l2 = 1 m),
tanh friction, time-periodic disturbance, computed-torque feedback on the
nominal model, disturbance observer, and the ILC update
``u_l += Mn(q_r(t_k)) (5 e(t_k+10) + 0.5 edot(t_k+10))`` on the 4001-sample
grid t_k = k * 1 ms, 4 s per trial.

How it integrates
-----------------
* One ``solve_ivp`` call per trial over [0, 4] s, ``method="RK45"``,
  ``rtol=1e-6``, ``atol=1e-8``, with a numpy right-hand side.
* ``u_l`` is a zero-order-hold lookup inside the right-hand side: the value
  at sample ``floor(t / h)``, clamped to [0, 4000].  All other signals
  (reference, disturbance, feedback, observer) are continuous in t.
* q, qd at the 4001 sample times come from ``t_eval`` (dense output
  interpolation of the accepted RK45 steps); they feed the learning update
  and the RMS exactly as in the RK4 oracle.

``max_step`` choice (measured on this workload)
-----------------------------------------------
The ZOH makes the right-hand side discontinuous at every sample instant
(4000 jumps per trial from trial 2 on).  RK45 does not know where the jumps
are and, in a single solve_ivp call, cannot be made to stop exactly on them
(the Dormand-Prince FSAL stage at c = 1 would pick up the *next* held value
even if the steps were aligned with the grid).  So every accepted step that
straddles a jump carries an O(step * jump) error that the embedded error
estimate only partly sees.  Measured against the h = 1 ms RK4 oracle
(which is itself within ~2e-10 rad of a per-interval DOP853 rtol 1e-12
solution, i.e. exact for this purpose), with the *same* u_l of trial 2:

    setting                               max|dq|  max|dz|  nfev    s/trial
    rtol 1e-6, atol 1e-8,  max_step inf   9.8e-8   3.6e-5   1.9e3   0.28
    rtol 1e-6, atol 1e-8,  max_step h     6.7e-8   1.5e-5   2.4e4   3.6
    rtol 1e-8, atol 1e-10, max_step inf   5.2e-8   1.0e-5   1.7e4   2.4
    rtol 1e-9, atol 1e-11, max_step inf   7.7e-8   9.2e-6   6.1e4   8.6

(trial 1, u_l = 0, has no jumps: max|dq| = 5e-8 with max_step inf, 1e-9
with max_step = h.)  Forcing ``max_step = h`` therefore costs 10x the
right-hand-side evaluations and does *not* improve accuracy once u_l is
nonzero: the ZOH-straddling error is ~1e-7 rad in q either way, and it shrinks
only slowly with rtol.  We keep the solve_ivp default ``max_step = inf``
(what a typical user writes); ``--max-step 1e-3`` is available.  The
resulting rms_per_trial agrees with the RK4 oracle to a few 1e-6 relative
on trials 1-3 (see tests/test_benchmark_baselines.py); note that a relative
error of the RMS is an *absolute* state error (~1e-7 rad, i.e. rtol-level
on |q| ~ 1 rad) divided by an RMS of ~2e-3 rad, so ~1e-4 relative is what
rtol = 1e-6 can promise.  Measured over 80 trials (defaults): relative RMS
difference to RK4 +1.9e-6, -4.3e-6, +5.3e-6 (trials 1-3), <= 3.4e-5 on
trials 1-5, up to 7.5e-4 by trials 60-80 (where the RMS has fallen to
~1.5e-4 rad); the absolute RMS difference stays <= 2.3e-7 rad throughout.
With max_step = h the 5-trial relative differences are 2.5e-8, 4.3e-6,
8.6e-6, 4.1e-5, 3.2e-5, i.e. no better from trial 2 on.

Usage::

    python benchmarks/ilc_scipy_baseline.py --trials 3

prints ONE JSON line with ``wall_s``, ``per_step_ns`` (wall time /
(n_trials * 4000 sample steps)), ``per_trial_s``, ``n_trials``,
``rms_per_trial``, and solver statistics (``nfev_per_trial``).  The default
is 80 trials, which is slow (~0.3 s for trial 1, ~1 s per trial later, as
nfev grows from 1.5e3 to 6.6e3 while u_l gets more jumps; ~66 s in all on a
2-core test machine); use ``--trials 3`` or 5 for a quick look, and note
that extrapolating ``per_trial_s`` from the first few trials underestimates
the 80-trial time by ~2x.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

# ----------------------------------------------------------------------------
# Workload constants (identical to ilc_numpy_rk4.py)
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
T_FINAL = N_STEPS * H

Q_GOAL = np.array([1.0, -0.8])
T_MOVE = 2.0

RTOL = 1e-6
ATOL = 1e-8
DEFAULT_MAX_STEP = math.inf  # solve_ivp default; see module docstring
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
    if t <= T_MOVE:
        u, sign, offset = t / T_MOVE, 1.0, 0.0
    else:
        u, sign, offset = (t - T_MOVE) / T_MOVE, -1.0, 1.0
    u = min(max(u, 0.0), 1.0)
    s = 10.0 * u**3 - 15.0 * u**4 + 6.0 * u**5
    ds = (30.0 * u**2 - 60.0 * u**3 + 30.0 * u**4) / T_MOVE
    dds = (60.0 * u - 180.0 * u**2 + 120.0 * u**3) / T_MOVE**2
    return Q_GOAL * (offset + sign * s), Q_GOAL * (sign * ds), Q_GOAL * (sign * dds)


def zoh_index(t):
    """Sample index held at time t: floor(t / h), clamped to [0, N_SAMPLES - 1].

    The 1e-9 guard only makes t = k*h (up to round-off) map to k rather than
    k - 1; it is irrelevant for the ODE solution (a measure-zero set).
    """
    k = int(math.floor(t / H + 1e-9))
    return min(max(k, 0), N_SAMPLES - 1)


def make_rhs(u_l):
    def rhs(t, x):
        q = x[0:2]
        qd = x[2:4]
        z = x[4:6]
        q_r, qd_r, qdd_r = reference(t)
        ul = u_l[zoh_index(t)]

        Mn = mass_matrix(q, M1_NOM, M2_NOM)
        Cn = coriolis_matrix(q, qd, M1_NOM, M2_NOM)
        gn = gravity_vector(q, M1_NOM, M2_NOM)
        u_b = Mn @ (qdd_r + KD * (qd_r - qd) + KP * (q_r - q)) + Cn @ qd + gn
        tau_hat = z + X_OBS * qd
        tau = u_b + ul - tau_hat
        zdot = X_OBS * np.linalg.solve(Mn, Cn @ qd + gn - tau - X_OBS * qd - z)

        M = mass_matrix(q, M1_TRUE, M2_TRUE)
        C = coriolis_matrix(q, qd, M1_TRUE, M2_TRUE)
        g = gravity_vector(q, M1_TRUE, M2_TRUE)
        friction = FRICTION_GAIN * np.tanh(qd / FRICTION_VEL)
        qdd = np.linalg.solve(M, tau - C @ qd - g - friction - disturbance(t))
        return np.concatenate((qd, qdd, zdot))

    return rhs


# ----------------------------------------------------------------------------
# ILC loop
# ----------------------------------------------------------------------------
def sample_times():
    return np.arange(N_SAMPLES) * H


def simulate_trial(u_l, rtol=RTOL, atol=ATOL, max_step=DEFAULT_MAX_STEP):
    t = sample_times()
    sol = solve_ivp(
        make_rhs(u_l),
        (0.0, t[-1]),
        np.zeros(6),
        method="RK45",
        t_eval=t,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y.T, sol.nfev


def run(
    n_trials: int = DEFAULT_TRIALS,
    rtol: float = RTOL,
    atol: float = ATOL,
    max_step: float = DEFAULT_MAX_STEP,
) -> dict:
    """Run n_trials ILC trials with solve_ivp; return the benchmark dict."""
    n_trials = int(n_trials)
    if n_trials < 1:
        raise ValueError("n_trials must be >= 1")
    if not max_step or max_step <= 0:
        max_step = np.inf
    t = sample_times()
    q_r = np.empty((N_SAMPLES, 2))
    qd_r = np.empty((N_SAMPLES, 2))
    for k, tk in enumerate(t):
        q_r[k], qd_r[k], _ = reference(tk)
    lead_idx = np.minimum(np.arange(N_SAMPLES) + LEAD, N_SAMPLES - 1)
    Mn_r = [mass_matrix(q_r[k], M1_NOM, M2_NOM) for k in range(N_SAMPLES)]

    u_l = np.zeros((N_SAMPLES, 2))
    rms, nfev = [], []
    t0 = time.perf_counter()
    for _ in range(n_trials):
        x, nf = simulate_trial(u_l, rtol=rtol, atol=atol, max_step=max_step)
        nfev.append(int(nf))
        e = q_r - x[:, 0:2]
        edot = qd_r - x[:, 2:4]
        rms.append(float(np.sqrt(np.mean(np.sum(e**2, axis=1)))))
        v = LEARN_KP * e[lead_idx] + LEARN_KD * edot[lead_idx]
        u_l = u_l + np.array([Mn_r[k] @ v[k] for k in range(N_SAMPLES)])
    wall = time.perf_counter() - t0
    return {
        "baseline": "scipy_solve_ivp_rk45",
        "wall_s": wall,
        "per_step_ns": wall / (n_trials * N_STEPS) * 1e9,
        "per_trial_s": wall / n_trials,
        "n_trials": n_trials,
        "n_steps_per_trial": N_STEPS,
        "rms_per_trial": rms,
        "rtol": rtol,
        "atol": atol,
        "max_step": None if math.isinf(max_step) else max_step,
        "nfev_per_trial": nfev,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=DEFAULT_TRIALS)
    ap.add_argument("--rtol", type=float, default=RTOL)
    ap.add_argument("--atol", type=float, default=ATOL)
    ap.add_argument(
        "--max-step",
        type=float,
        default=DEFAULT_MAX_STEP,
        help="RK45 max_step in s (default: unlimited, as in solve_ivp; 0 also means unlimited)",
    )
    args = ap.parse_args(argv)
    print(json.dumps(run(args.trials, rtol=args.rtol, atol=args.atol, max_step=args.max_step)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
