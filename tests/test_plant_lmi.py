"""Decay-rate certificate of the error system for the plant of the file (rcopt.plant_lmi).

Oracles: the nominal error system of rcopt.stability (plant = model), the per-mode loop of
rcopt.plant_ilc (itself checked against the simulator's linearisation), the audit's spectral
abscissae (shared/reviews/stability-audit-2026-12-16.md, F1: -8.92, -8.34, -7.87 1/s), sampled
configurations between grid points, and an independent numpy re-check on a fine grid.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import PAINTING, heavy, painting_spec

from rcopt.dynamics import planar_arm
from rcopt.plant_ilc import mode_loop
from rcopt.plant_lmi import certify_plant_decay, plant_error_system
from rcopt.problem import load_problem
from rcopt.stability import error_system

NOMINAL = {"[plant]\nmasses = [5.0, 3.3]": "[plant]"}


def test_plant_equal_to_model_gives_the_nominal_error_system(tmp_path):
    sys_p = plant_error_system(painting_spec(tmp_path, NOMINAL), grid_step_deg=10.0)
    arm = planar_arm([5.0, 3.0], [1.0, 1.0], inertias=[2.0, 5.0])
    nom = error_system(arm, 100.0, 20.0, observer_form="A", observer_gain=40.0)
    for th in (-2.0, 0.3, 1.7):
        Minv = nom.cover.minv_at(np.array([th]))[0]
        np.testing.assert_allclose(sys_p.A_at(th), nom.A(Minv), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("f, abscissa", [(1.15, -8.34), (1.3, -7.87)])
def test_eigenvalues_are_the_modes_of_the_mismatched_loop(tmp_path, f, abscissa):
    spec = painting_spec(tmp_path, heavy(f))
    s = plant_error_system(spec, grid_step_deg=30.0)
    # uniform scaling: both modes have rho = 1/f at every configuration
    m = mode_loop(1.0 / f, Kp=100, Kd=20, observer_gain=40, kp=0.0, kd=0.0, sample_time_s=1e-3)
    mode_ev = np.repeat(np.linalg.eigvals(m.A), 2)
    for th in (-1.0, 0.5, 2.5):
        ev = np.linalg.eigvals(s.A_at(th))
        # each eigenvalue of the mode (twice: two modes) is one of the system's, and vice versa
        dist = np.abs(ev[:, None] - mode_ev[None, :])
        assert dist.min(axis=0).max() < 1e-5 and dist.min(axis=1).max() < 1e-5
    assert abs(np.max(np.linalg.eigvals(s.A).real) - abscissa) < 5e-3  # the audit's numbers


def test_between_grid_radius_bounds_the_change_of_A(tmp_path):
    s = plant_error_system(load_problem(PAINTING), grid_step_deg=5.0)
    rng = np.random.default_rng(11)
    T = s.scaling
    for k in rng.integers(0, s.grid_rad.size, 40):
        for _ in range(5):
            th = s.grid_rad[k] + rng.uniform(-1, 1) * s.max_gap_rad
            dA = (s.A_at(th) - s.A_at(s.grid_rad[k])) * T[None, :] / T[:, None]
            assert np.linalg.norm(dA, 2) <= s.radius[k] * (1 + 1e-12)
    # the scaled grid matrices are the original ones
    np.testing.assert_allclose(s.A[3], s.A_at(s.grid_rad[3]) * T[None, :] / T[:, None])


def test_shipped_plant_decay_is_certified_and_rechecked():
    s = plant_error_system(load_problem(PAINTING), grid_step_deg=2.0)
    c = certify_plant_decay(s, tolerance=0.05)
    assert c.certified and c.scope == "plant of the file"
    assert 0.0 < c.alpha < -c.abscissa and abs(c.abscissa + 8.92) < 5e-3
    # independent re-check on a fine set of configurations, P in the scaled coordinates
    T = s.scaling
    P = c.P
    for th in np.linspace(-math.pi, math.pi, 1441):
        A = s.A_at(th) * T[None, :] / T[:, None]
        L = A.T @ P + P @ A + 2 * c.alpha * P
        assert np.linalg.eigvalsh(0.5 * (L + L.T))[-1] < 0


def test_verify_budget_bisection_is_a_lower_bound_and_refusals_say_why(tmp_path):
    """rcopt verify's settings (25 % bracket, parametric re-solves): few solves, a certified
    alpha no larger than the finer bisection's, and a reason when no P exists."""
    s = plant_error_system(load_problem(PAINTING), grid_step_deg=2.0)
    fine = certify_plant_decay(s, tolerance=0.05)
    quick = certify_plant_decay(s, tolerance=0.25)
    assert quick.certified and quick.reason == "" and quick.n_solves <= 4
    assert 0.4 * -quick.abscissa <= quick.alpha <= fine.alpha
    assert quick.n_solves < fine.n_solves
    np.testing.assert_array_equal(quick.scaling, s.scaling)
    # x1.3: the between-grid bound of the 2-degree grid is too large for any P (alpha = 0 too)
    heavy_sys = plant_error_system(painting_spec(tmp_path, heavy(1.3)), grid_step_deg=2.0)
    refused = certify_plant_decay(heavy_sys, tolerance=0.25)
    assert not refused.certified and refused.P is None and refused.n_solves == 2
    assert "even for alpha = 0" in refused.reason


# -------------------------------------------------------------------------------------------
# The gain LMI: friction, disturbance, base motion and model error as bounded inputs
# -------------------------------------------------------------------------------------------


def test_gain_system_has_the_modes_of_the_decay_system_and_the_nominal_input_map(tmp_path):
    from rcopt.plant_lmi import plant_gain_system

    spec = painting_spec(tmp_path, heavy(1.3))
    g = plant_gain_system(spec, grid_step_deg=30.0)
    d = plant_error_system(spec, grid_step_deg=30.0)
    for th in (0.2, 1.4, 3.0):
        A, _ = g.AB_at(th)
        ev_g = np.sort_complex(np.linalg.eigvals(A))
        ev_d = np.sort_complex(np.linalg.eigvals(d.A_at(th)))
        np.testing.assert_allclose(ev_g, ev_d, rtol=1e-9, atol=1e-9)
    # plant = model: e'' = -Kp e - Kd e' + M^-1 (w - tau_hat), tau_hat' = K (w - tau_hat)
    g0 = plant_gain_system(painting_spec(tmp_path, NOMINAL), grid_step_deg=30.0)
    A, B = g0.AB_at(0.7)
    Mn = g0.model[0] + math.cos(0.7) * g0.model[1]
    np.testing.assert_allclose(B[2:4], np.linalg.inv(Mn), rtol=1e-12)
    np.testing.assert_allclose(B[4:], 40.0 * np.eye(2), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(A[4:, :4], 0.0, atol=1e-9)  # K Kp M-sized terms cancel


def test_gain_system_between_grid_radii_bound_the_change_of_A_and_B():
    from rcopt.plant_lmi import plant_gain_system

    s = plant_gain_system(load_problem(PAINTING), grid_step_deg=5.0)
    rng = np.random.default_rng(5)
    T = s.scaling
    for k in rng.integers(0, s.grid_rad.size, 30):
        Ak, Bk = s.AB_at(s.grid_rad[k])
        for _ in range(5):
            th = s.grid_rad[k] + rng.uniform(-1, 1) * s.max_gap_rad
            for sign in (1.0, -1.0):  # the mirror image: A is even in theta2
                A, B = s.AB_at(sign * th)
                dA = (A - Ak) * T[None, :] / T[:, None]
                assert np.linalg.norm(dA, 2) <= s.radius_A[k] * (1 + 1e-12)
                assert np.linalg.norm((B - Bk) / T[:, None], 2) <= s.radius_B[k] * (1 + 1e-12)


def test_input_bounds_hold_for_the_arms_lumped_torque():
    """w = tau_dist + [M_n ddq_r + C_n dq dq + g_n + f_n] - [the plant's inverse dynamics with
    the base] for sampled q, |dq| <= the bound's rates, base inputs within their amplitudes."""
    from rcopt.dynamics import arm_from_parameters
    from rcopt.plant_lmi import plant_input_bounds

    spec = load_problem(PAINTING)
    dq_ref, ddq_ref = np.array([2.2, 1.2]), np.array([17.0, 10.7])
    inputs = plant_input_bounds(spec, dq_ref, ddq_ref)
    E = np.array([0.5, 0.3])
    W = inputs.bound(E)
    model = arm_from_parameters(spec.robot.parameters())
    plant = arm_from_parameters(spec.plant.parameters(spec.robot))
    b, d = spec.base, spec.plant.disturbance
    rng = np.random.default_rng(3)
    worst = np.zeros(2)
    for _ in range(3000):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.uniform(-1, 1, 2) * (dq_ref + E)
        ddq = rng.uniform(-1, 1, 2) * ddq_ref
        ph = rng.uniform(0, 2 * math.pi)
        wp = 2 * math.pi * b.pitch_frequency_hz
        base = [b.pitch_amplitude_rad * math.sin(ph), b.pitch_amplitude_rad * wp * math.cos(ph),
                -b.pitch_amplitude_rad * wp**2 * math.sin(ph), 0.0,
                b.heave_amplitude_m_s2 * math.sin(rng.uniform(0, 2 * math.pi))]
        dist = np.asarray(d.offset) + np.asarray(d.amplitude) * math.sin(rng.uniform(0, 7))
        w = (dist + np.asarray(model.inverse_dynamics(q, dq, ddq)).ravel()
             - np.asarray(plant.inverse_dynamics_base(q, dq, ddq, base)).ravel())
        worst = np.maximum(worst, np.abs(w))
    assert np.all(worst <= W)
    assert np.all(worst >= 0.3 * W)  # not vacuous: the bound is within a factor of ~3


def test_shipped_plant_gain_is_certified_with_an_error_bound_above_the_simulated_error():
    from rcopt.certificate import certify_problem

    r = certify_problem(load_problem(PAINTING))
    g = r.plant_gain
    assert g is not None and g.certified and g.worst_check < 0
    assert 0 < g.alpha < -np.max(np.linalg.eigvals(plant_error_system(
        load_problem(PAINTING)).A).real)
    # the fixed point: the rate bound reproduces itself
    W = g.inputs.bound(g.rate_error_bound)
    np.testing.assert_allclose(W, g.input_bound)
    # the first simulated trial's peak error (shared/reviews: RMS 1.7e-3 rad) is below the bound
    assert np.all(g.error_bound > 2e-3)
    assert any(p == "gain LMI" and c.startswith("plant of the file") for p, c in r.coverage)
    from rcopt.certificate import render_markdown

    md = render_markdown(r)
    assert "Gain LMI for the plant of the file" in md and "first-trial error |e| <= [0.2" in md


NO_OBSERVER = {'[observer]\nform = "A"': '[observer]\nenabled = false\nform = "A"'}


@pytest.mark.parametrize("reps", [{}, NO_OBSERVER])
def test_simulated_first_trial_stays_within_the_proven_error_bound(tmp_path, reps):
    """The first trial (learning input zero) of the simulator, plant and base motion included,
    stays within the gain LMI's proven bound of |e| (shipped painting, and observer off)."""
    from rcopt.certificate import _plant_gain
    from rcopt.simulation import simulate

    spec = painting_spec(tmp_path, reps) if reps else load_problem(PAINTING)
    g, why, _ = _plant_gain(spec, None)
    assert g is not None and g.certified, why
    peak = np.asarray(simulate(spec, iterations=1, progress=False).peak_error_rad)[0]
    assert np.all(peak < g.error_bound)
    assert np.all(peak > 1e-4)  # the simulated trial has an error to bound


def test_gain_program_built_before_gives_the_same_certificate_bit_for_bit(monkeypatch):
    """certify_problem builds the plant gain SDP in its own thread and solves it in another
    (plant_gain_program, then certify_plant_gain(program=...)): the same program, so the same
    certificate, bit for bit, as building and solving in one call; a program of other inputs
    is refused."""
    from rcopt.certificate import _reference_samples
    from rcopt.errors import InputError
    from rcopt.plant_lmi import (
        certify_plant_gain,
        plant_gain_program,
        plant_gain_system,
        plant_input_bounds,
    )

    monkeypatch.setenv("RCOPT_SDP_CACHE", "0")  # both solved by Clarabel
    spec = load_problem(PAINTING)
    g = plant_gain_system(spec, grid_step_deg=1.5)  # certified from 1.5 degrees on
    X, _ = _reference_samples(spec)
    inputs = plant_input_bounds(spec, np.max(np.abs(X[1]), axis=1), np.max(np.abs(X[2]), axis=1))
    one = certify_plant_gain(g, inputs)
    program = plant_gain_program(g, inputs)
    two = certify_plant_gain(g, inputs, program=program)
    assert one.certified and two.certified
    for name in ("alpha", "mu", "P", "error_bound", "rate_error_bound", "input_bound",
                 "worst_check"):
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name), err_msg=name)
    assert two.elapsed_s >= program.build_s
    other = plant_input_bounds(spec, 2 * np.max(np.abs(X[1]), axis=1),
                               np.max(np.abs(X[2]), axis=1))
    with pytest.raises(InputError, match="another system, inputs or margin"):
        certify_plant_gain(g, other, program=program)
