"""Learning convergence for the plant of the file and for an uncertainty set (rcopt.plant_ilc).

Oracles: the simulator's own rollout, linearised by central differences (the mode model must
reproduce it); explicit RK4 steps; dense lifted matrices and their SVD; python-control's frequency
response; the nominal analysis of rcopt.stability at rho = 1; and the simulated per-trial growth
of the audit's cases (shared/reviews/stability-audit-2026-12-16.md, F1).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from helpers import (
    GAINS_100_35,
    GAINS_150_30,
    GAINS_190_25,
    PAINTING,
    Q50,
    heavy,
    painting_spec,
    painting_variant,
)
from scipy.sparse.linalg import svds

from rcopt.dynamics import planar_arm
from rcopt.errors import DivergenceError, InputError, ProblemFileError
from rcopt.ilc_convergence import ilc_frequency_condition
from rcopt.plant_ilc import (
    inertia_matrices,
    inertia_ratio_range,
    lifted_mode_matrix,
    mode_loop,
    mode_markov_parameters,
    mode_symbol,
    plant_ilc_analysis,
    rk4_discretise,
    symbol_bound,
    uncertainty_vertices,
)
from rcopt.plant_margins import robustness_margins
from rcopt.problem import load_problem, rk4_real_axis_limit
from rcopt.simulation import ClosedLoopRollout, simulate

# --------------------------------------------------------------------------------------------
# The mode model against the simulator and against independent computations
# --------------------------------------------------------------------------------------------


def test_rk4_discretise_equals_explicit_rk4_steps():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((3, 3)) * 20.0
    B = rng.standard_normal(3)
    h, w = 1e-3, 0.7
    Phi, Gam = rk4_discretise(A, B, h)
    x = rng.standard_normal(3)
    f = lambda y: A @ y + B * w  # noqa: E731
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    step = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(Phi @ x + Gam * w, step, rtol=1e-13, atol=1e-15)


def test_simulator_linearised_equals_the_mode_model():
    """The rollout of rcopt.simulation, differentiated numerically, is the mode model.

    Arm at rest (gravity off, so the frozen model is exact to first order), plant and model with
    different masses and inertias: the Markov parameters from u_l = M_n w to (e, de) equal
    V diag(mode responses) V^-1 with the eigenvectors V of M_p^-1 M_n.
    """
    h, N = 1e-3, 30
    model = planar_arm([5.0, 3.0], [1.0, 1.0], inertias=[2.0, 5.0], gravity=0.0)
    plant = planar_arm([6.0, 3.9], [1.0, 1.0], inertias=[2.6, 6.0], gravity=0.0)
    Kp, Kd, K = 100.0, 20.0, 40.0
    r = ClosedLoopRollout(plant, model, observer_form="A", n_steps=N, sample_time_s=h,
                          backend="vm")
    q0 = np.array([0.3, 1.1])
    stages = np.tile(np.concatenate([q0, np.zeros(6)] * 3), (N, 1))
    params = np.array([Kp, Kp, Kd, Kd, K, K])
    x0 = np.concatenate([q0, np.zeros(2), r.observer.initial_state(q0, np.zeros(2), [K, K])])
    Mn, Mp = np.asarray(model.M(q0)), np.asarray(plant.M(q0))
    eps = 1e-4
    sim = np.zeros((N, 4, 2))
    for j in range(2):
        out = []
        for sgn in (1.0, -1.0):
            held = np.zeros((4, N + 1))
            held[:2, 0] = sgn * eps * Mn[:, j]
            _, sig, _ = r.run(x0, held, stages, params)
            out.append(sig[:4, 1:].T.copy())
        sim[:, :, j] = (out[0] - out[1]) / (2 * eps)
    rho, V = np.linalg.eig(np.linalg.solve(Mp, Mn))
    assert np.ptp(rho.real) > 0.01  # two distinct modes, both tested
    pred = np.zeros((N, 4, 2))
    for i in range(2):
        m = mode_loop(rho[i].real, Kp=Kp, Kd=Kd, observer_gain=K, kp=1.0, kd=0.0,
                      sample_time_s=h)
        ge, gv = mode_markov_parameters(m, N)
        P = np.outer(V[:, i], np.linalg.inv(V)[i]).real
        # ERRATA's e = q - q_r in the model, rcopt's e = q_r - q in the simulator
        pred[:, :2] -= ge[:, None, None] * P
        pred[:, 2:] -= gv[:, None, None] * P
    assert np.max(np.abs(sim - pred)) < 1e-6 * np.max(np.abs(pred))


def test_nominal_mode_with_zoh_is_the_nominal_symbol():
    w, c = ilc_frequency_condition(100, 20, 150, 30, sample_time_s=1e-3, Delta_s=1e-3,
                                   q_filter_cutoff_hz=50.0)
    m = mode_loop(1.0, Kp=100, Kd=20, observer_gain=40, kp=150, kd=30, sample_time_s=1e-3,
                  discretisation="zoh")
    g = np.abs(mode_symbol(m, w, delta=1, q_filter_cutoff_hz=50.0))
    np.testing.assert_allclose(g, c, rtol=1e-10, atol=1e-12)


def test_symbol_matches_python_control_frequency_response():
    m = mode_loop(0.8, Kp=100, Kd=20, observer_gain=40, kp=150, kd=30, sample_time_s=1e-3)
    sysd = m.sampled()
    w = np.linspace(1.0, 3000.0, 50)
    H = np.array([complex(sysd(np.exp(1j * wk * 1e-3))[2, 0]) for wk in w])
    g = mode_symbol(m, w, delta=1)
    np.testing.assert_allclose(g, 1.0 - np.exp(1j * w * 1e-3) * H, rtol=1e-10)
    # the audit's continuous symbol 1 - z (kp + kd s) G / (s^2 + G (Kd s + Kp)) near its peak,
    # with the hold's half-sample delay: z e^{-sh/2} = e^{sh/2} (without it: 1 % off at 24 rad/s)
    for w0 in (5.0, 24.0, 100.0):
        s = 1j * w0
        G = 0.8 * (s + 40) / (s + 40 * 0.8)
        cont = abs(1 - np.exp(s * 0.5e-3) * (150 + 30 * s) * G / (s**2 + G * (20 * s + 100)))
        assert abs(abs(mode_symbol(m, [w0], delta=1)[0]) - cont) < 1e-4


def test_inertia_matrices_match_the_arm_model():
    masses, lengths, com, inertias = [5.0, 3.3], [1.0, 0.8], [0.6, 0.5], [2.0, 5.0]
    payload = 1.5
    M0, M1 = inertia_matrices(masses, lengths, com, inertias, payload)
    # the payload is link 2's point mass at its tip: the equivalent link by parallel axes
    m2 = masses[1] + payload
    lc2 = (masses[1] * com[1] + payload * lengths[1]) / m2
    i2 = inertias[1] + masses[1] * (com[1] - lc2) ** 2 + payload * (lengths[1] - lc2) ** 2
    arm = planar_arm([masses[0], m2], lengths, com=[com[0], lc2], inertias=[inertias[0], i2])
    for th in np.linspace(-3.0, 3.0, 7):
        np.testing.assert_allclose(M0 + np.cos(th) * M1, np.asarray(arm.M([0.4, th])),
                                   rtol=1e-13)


def test_rho_range_covers_every_configuration_and_member(tmp_path):
    spec = painting_spec(tmp_path, {"[simulation]": (
        "[uncertainty]\nmass_scale_min = [0.9, 0.95]\nmass_scale_max = [1.2, 1.4]\n"
        "inertia_scale_min = 0.8\ninertia_scale_max = 1.1\npayload_max_kg = 0.7\n\n"
        "[simulation]")})
    Mn = inertia_matrices([5.0, 3.0], [1.0, 1.0], [1.0, 1.0], [2.0, 5.0])
    verts = uncertainty_vertices(spec)
    assert len(verts) == 32
    rr = inertia_ratio_range(Mn, verts)
    rng = np.random.default_rng(7)
    lo, hi = np.array([0.9, 0.95, 0.8, 0.8, 0.0]), np.array([1.2, 1.4, 1.1, 1.1, 0.7])

    def eig(s, theta):
        P0, P1 = inertia_matrices([5 * s[0], 3 * s[1]], [1, 1], [1, 1], [2 * s[2], 5 * s[3]],
                                  s[4])
        c = np.cos(theta)
        return np.linalg.eigvals(np.linalg.solve(P0 + c * P1, Mn[0] + c * Mn[1])).real

    inside = [eig(rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)) for _ in range(2000)]
    assert rr.rho_min <= np.min(inside) and np.max(inside) <= rr.rho_max
    # the extremes are attained by members (vertices, arm stretched or folded)
    corners = [eig(np.where(rng.random(5) < 0.5, lo, hi), rng.choice([0.0, np.pi]))
               for _ in range(600)]
    assert abs(np.min(corners) - rr.rho_min) < 1e-12
    assert abs(np.max(corners) - rr.rho_max) < 1e-12
    assert np.min(inside) > rr.rho_min and np.max(inside) < rr.rho_max  # interior is inside


def test_symbol_bound_brackets_the_dense_lifted_norm():
    kw = dict(Kp=100.0, Kd=20.0, observer_gain=40.0, kp=150.0, kd=30.0, sample_time_s=1e-3)
    b = symbol_bound(**kw, delta=1, rho_min=0.75, rho_max=0.9)
    assert b.lower <= b.upper <= b.lower + b.accuracy
    assert b.stable
    for rho in (0.75, 0.8, 0.9):
        X = lifted_mode_matrix(mode_loop(rho, **kw), 400, delta=1)
        assert np.linalg.norm(X, 2) <= b.upper
    # a long horizon comes close to the supremum (the finite sections converge to it)
    X = lifted_mode_matrix(mode_loop(b.rho, **kw), 3000, delta=1)
    top = svds(X, k=1, return_singular_vectors=False, random_state=0)[0]
    assert b.lower - 2e-3 < top <= b.upper
    # and no sampled frequency exceeds the proven bound
    w = np.linspace(0.0, np.pi / 1e-3, 8001)
    for rho in np.linspace(0.75, 0.9, 4):
        assert np.abs(mode_symbol(mode_loop(rho, **kw), w, delta=1)).max() <= b.upper


# --------------------------------------------------------------------------------------------
# The audit's cases: refused where learning diverges, certified where it is monotone
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case, reps, growth", [
    ("c2 150/30 plant x1.3", (GAINS_150_30, heavy(1.3)), 1.10),
    ("c13 150/30 plant x1.15", (GAINS_150_30, heavy(1.15)), 1.04),
    ("q4 150/30 Q 50 Hz plant x1.3", (GAINS_150_30, heavy(1.3), Q50), 1.10),
    ("c3 shipped gains plant x1.4", (heavy(1.4),), 1.02),
])
def test_audit_diverging_cases_are_refused(tmp_path, case, reps, growth):
    spec = painting_spec(tmp_path, *reps)
    nominal = plant_ilc_analysis(spec, scope="nominal model")
    r = plant_ilc_analysis(spec)
    assert nominal.bound.upper < 1.0  # the model alone would pass, as before
    assert not r.certified and r.verdict == "not certified"
    assert r.growth_per_trial is not None and abs(r.growth_per_trial - growth) < 0.015
    assert "plant of the file" in r.reason


def test_shipped_painting_is_certified_for_its_plant():
    r = plant_ilc_analysis(load_problem(PAINTING))
    assert r.certified and r.verdict == "monotone" and r.finite_horizon
    assert r.bound.upper < 1.0 - r.margin
    assert r.rho_range.rho_min < 0.96 and abs(r.rho_range.rho_max - 1.0) < 1e-9
    assert r.elapsed_s < 10.0


@pytest.mark.parametrize("reps", [GAINS_100_35, GAINS_190_25], ids=["100/35", "190/25"])
def test_faster_gains_on_the_shipped_plant_are_not_proven_monotone(tmp_path, reps):
    """kp/kd 100/35 and 190/25 converge in simulation but are not monotone for the plant.

    Their symbol peaks above 1 near 25 rad/s for rho <= 0.98, and the shipped plant's lower mode
    is at most 0.964 at every configuration: monotone l2 convergence fails for the frozen loop
    (the simulated error shrinks because the growing band is absorbed at the horizon's end).
    Certifying them would need a transient bound, not a weaker test.
    """
    spec = painting_spec(tmp_path, reps)
    assert plant_ilc_analysis(spec, scope="nominal model").certified
    r = plant_ilc_analysis(spec)
    assert not r.certified and r.bound.lower > 1.0


def test_predicted_growth_matches_the_simulated_growth(tmp_path):
    """c2 and c13: the attained peak is the per-trial growth of the simulated RMS error."""
    for reps in ((GAINS_150_30, heavy(1.3)), (GAINS_150_30, heavy(1.15))):
        spec = painting_spec(tmp_path, *reps)
        predicted = plant_ilc_analysis(spec).growth_per_trial
        try:
            rms = simulate(spec, iterations=80, progress=False).rms_rad
        except DivergenceError as err:
            rms = err.result.rms_rad
        growth = float(np.exp(np.mean(np.log(rms[-20:] / rms[-21:-1]))))
        assert abs(growth - predicted) < 0.012 * predicted, (growth, predicted)


def test_margin_must_exceed_accuracy_and_is_applied(tmp_path):
    spec = load_problem(PAINTING)
    with pytest.raises(InputError, match="margin"):
        plant_ilc_analysis(spec, margin=1e-4, accuracy=1e-4)
    # kp = 2 Kp, kd = Kd: the nominal symbol touches 1 at DC (audit F3): refused with a margin
    near = painting_spec(tmp_path, {"kp = [100.0, 100.0]     # 1/s^2": "kp = [200.0, 200.0]"})
    r = plant_ilc_analysis(near, scope="nominal model")
    assert r.bound.upper > 1.0 - r.margin and not r.certified
    assert plant_ilc_analysis(spec, margin=0.02).verdict == "not certified"


def test_uncertainty_set_scope(tmp_path):
    small = painting_spec(tmp_path, {"[simulation]": (
        "[uncertainty]\nmass_scale_max = [1.0, 1.1]\n\n[simulation]")}, name="s.toml")
    r = plant_ilc_analysis(small, scope="uncertainty set")
    assert r.certified and r.rho_range.n_plants == 2
    big = painting_spec(tmp_path, {"[simulation]": (
        "[uncertainty]\nmass_scale_max = 1.4\ninertia_scale_max = 1.4\n\n[simulation]")},
        name="b.toml")
    assert not plant_ilc_analysis(big, scope="uncertainty set").certified
    with pytest.raises(InputError, match=r"\[uncertainty\]"):
        plant_ilc_analysis(load_problem(PAINTING), scope="uncertainty set")


def test_not_analysed_loops_say_why(tmp_path):
    obs_b = painting_spec(tmp_path, {'form = "A"': 'form = "B"'})
    r = plant_ilc_analysis(obs_b)
    assert not r.analysed and "observer B" in r.reason
    uneq = painting_spec(tmp_path, {"kp = [100.0, 100.0]     # 1/s^2": "kp = [100.0, 90.0]"})
    assert "[ilc].kp" in plant_ilc_analysis(uneq).reason


def test_observer_off_is_analysed(tmp_path):
    off = painting_spec(tmp_path, {'form = "A"\ngain = [40.0, 40.0]': "enabled = false"})
    r = plant_ilc_analysis(off)
    assert r.analysed and r.bound.stable


# --------------------------------------------------------------------------------------------
# Problem file: [uncertainty] and the observer gain against the integrator
# --------------------------------------------------------------------------------------------


def test_uncertainty_section_is_parsed_and_checked(tmp_path):
    spec = painting_spec(tmp_path, {"[simulation]": (
        "[uncertainty]\nmass_scale_min = 0.9\nmass_scale_max = [1.1, 1.3]\n"
        "payload_max_kg = 0.5\n\n[simulation]")})
    u = spec.uncertainty
    assert u.mass_scale_min == (0.9, 0.9) and u.mass_scale_max == (1.1, 1.3)
    assert u.inertia_scale_min == (1.0, 1.0) and u.payload_min_kg == 0.0
    assert load_problem(PAINTING).uncertainty is None
    with pytest.raises(ProblemFileError, match=r"\[uncertainty\]\.mass_scale_max"):
        painting_spec(tmp_path, {"[simulation]": (
            "[uncertainty]\nmass_scale_min = 1.2\nmass_scale_max = 1.1\n\n[simulation]")})


def test_rk4_limit_is_computed():
    x = rk4_real_axis_limit()
    assert abs(1 - x + x**2 / 2 - x**3 / 6 + x**4 / 24 - 1.0) < 1e-12
    assert 2.78 < x < 2.79


def test_observer_gain_past_the_rk4_limit_is_refused(tmp_path):
    bad = painting_variant(tmp_path, {"gain = [40.0, 40.0]": "gain = [3000.0, 3000.0]"}, "b.toml")
    out = subprocess.run([sys.executable, "-m", "rcopt", "check", "--task", str(bad)],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "[observer].gain" in out.stderr and "3000" in out.stderr and "2.785" in out.stderr
    ok = painting_variant(tmp_path, {"gain = [40.0, 40.0]": "gain = [2700.0, 2700.0]"}, "o.toml")
    load_problem(ok)


# --------------------------------------------------------------------------------------------
# Robustness margins and long confirmations
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_robustness_margins_agree_with_the_set_verdict(tmp_path):
    spec = load_problem(PAINTING)
    m = robustness_margins(spec)
    e_ok, e_bad = m.uniform_scale_error.certified_at, m.uniform_scale_error.refused_at
    assert 0.05 < e_ok < e_bad
    for e, expected in ((e_ok, True), (e_bad, False)):
        s = painting_spec(tmp_path, {"[simulation]": (
            f"[uncertainty]\nmass_scale_min = {1 - e!r}\nmass_scale_max = {1 + e!r}\n"
            f"inertia_scale_min = {1 - e!r}\ninertia_scale_max = {1 + e!r}\n\n[simulation]")},
            name=f"e{e}.toml")
        assert plant_ilc_analysis(s, scope="uncertainty set").certified is expected
    assert m.payload_kg.certified_at > 0.0


Q20 = {"Delta_s = 0.001": "Delta_s = 0.001\nq_filter_cutoff_hz = 20.0"}


def _uniform_set(tmp_path, e, *reps):
    return painting_spec(tmp_path, *reps, {"[simulation]": (
        f"[uncertainty]\nmass_scale_min = {1 - e!r}\nmass_scale_max = {1 + e!r}\n"
        f"inertia_scale_min = {1 - e!r}\ninertia_scale_max = {1 + e!r}\n\n[simulation]")},
        name=f"e{e}.toml")


def test_robustness_margins_for_delta_two_rest_on_the_attained_symbol(tmp_path):
    """delta = 2 without a Q-filter (before: InputError). The symbol exceeds 1 near Nyquist
    for every rho (1.0101 on the shipped plant), so even the smallest set is refused, by a
    value attained, and no lifted bound is computed (it could not decide anything)."""
    spec = painting_spec(tmp_path, {"Delta_s = 0.001": "Delta_s = 0.002"})
    m = robustness_margins(spec)
    assert m.n_samples == 6000
    for b in (m.uniform_scale_error, m.payload_kg):
        assert (b.certified_at, b.refused_at) == (0.0, 0.0)
        assert b.refused_attained > 1.0 and b.evaluations == 1


@pytest.mark.slow
def test_robustness_margins_with_a_q_filter_are_proven_on_the_horizon(tmp_path):
    """A Q-filter: before, robustness_margins refused (InputError). Now each size's verdict is
    the finite-horizon lifted bound over its rho range: certified_at is certified by the set
    verdict (symbol and lifted bound), refused_at refused by a norm that is attained (a
    Lanczos value at or above 1 - margin, or the symbol's). A short trial (N = 300): about
    60 s at load 11 on 2 cores, 25 banded Cholesky factorisations."""
    from rcopt.plant_ilc_bound import lifted_norm_at, with_lifted_bound

    spec = painting_spec(tmp_path, Q20)
    m = robustness_margins(spec, duration_s=0.3)
    assert m.n_samples == 300
    thr = 1.0 - m.margin
    u = m.uniform_scale_error
    assert 0.1 < u.certified_at < u.refused_at < m.uniform_scale_error.limit
    assert u.refused_at - u.certified_at <= 0.02 * u.refused_at * (1 + 1e-12)
    assert u.refused_attained >= thr
    for e, expected in ((u.certified_at, True), (u.refused_at, False)):
        s = _uniform_set(tmp_path, e, Q20)
        r = with_lifted_bound(s, plant_ilc_analysis(s, scope="uncertainty set"), duration_s=0.3)
        assert r.certified is expected, e
        if expected:
            assert r.lifted.decided and r.lifted.upper < thr
    # the trial operator is near the threshold at the heaviest plant's rho
    s = _uniform_set(tmp_path, u.refused_at, Q20)
    rr = plant_ilc_analysis(s, scope="uncertainty set").rho_range
    g = {"Kp": 100.0, "Kd": 20.0, "observer_gain": 40.0, "kp": 100.0, "kd": 20.0}
    assert lifted_norm_at(rr.rho_min, **g, sample_time_s=1e-3, delta=1, n_samples=300,
                          q_filter_cutoff_hz=20.0) > thr - 0.05
    p = m.payload_kg
    assert 0.0 < p.certified_at < p.refused_at and p.refused_attained >= thr
    # without a Q-filter the margins need no horizon
    assert robustness_margins(load_problem(PAINTING)).n_samples is None


def test_roomy_guided_bisection_gives_a_proven_bracket():
    """The bracket of the lifted case: certified_at = (1 - tol) refused_at, both proven, the
    transition between them, whatever the guesses (off by up to 20 %)."""
    from rcopt.plant_margins import _bisect_guided

    rng = np.random.default_rng(20261216)
    for transition, bias in ((0.3137, 0.2), (0.3137, -0.2), (57.3, 0.05), (0.7, 0.0)):
        proofs: list[float] = []

        def prove(x: float, transition=transition, proofs=proofs) -> bool:
            proofs.append(x)
            return x < transition

        noise = iter(rng.uniform(-1.0, 1.0, size=200))

        def guess(x: float, transition=transition, bias=bias, noise=noise) -> bool:
            return x < transition * (1.0 + bias * next(noise, 0.0))

        limit = 100.0 if transition > 1 else 0.9
        res, runs = _bisect_guided(guess, prove, limit, 0.02, roomy=True)
        assert res.certified_at < transition <= res.refused_at
        assert res.certified_at == pytest.approx(0.98 * res.refused_at, rel=1e-12)
        assert len(proofs) == len(set(proofs)) and len(proofs) <= 2 * runs


@pytest.mark.slow
def test_q_filtered_margins_on_the_trial_and_the_simulator(tmp_path):
    """painting + Q 20 Hz on its 6000-sample trial: the margins are proven, a plant just inside
    the certified uniform error converges in simulation and one well beyond the refused size
    grows."""
    m = robustness_margins(painting_spec(tmp_path, Q20))
    u = m.uniform_scale_error
    assert m.n_samples == 6000 and u.refused_attained >= 1.0 - m.margin
    assert 0.3 < u.certified_at < u.refused_at < 0.9
    inside = 1.0 + 0.95 * u.certified_at  # the heaviest plants set the lowest rho
    beyond = 1.0 + min(1.5 * u.refused_at, 0.89)
    rms = simulate(painting_spec(tmp_path, Q20, heavy(inside), name="in.toml"), iterations=150,
                   progress=False).rms_rad
    # measured at plant x1.53: 3.9e-3 to 7.6e-5 rad, still falling over the last 20 trials
    assert rms[-1] < 0.05 * rms[0] and rms[-1] <= rms[-21] and float(np.max(rms)) == rms[0]
    try:
        rms = simulate(painting_spec(tmp_path, Q20, heavy(beyond), name="out.toml"),
                       iterations=150, progress=False).rms_rad
    except DivergenceError as err:
        rms = err.result.rms_rad
    assert rms[-1] > rms[-21] * 1.01  # still growing at the end (x1.85: 0.16 to 0.62 rad)


@pytest.mark.slow
@pytest.mark.parametrize("reps, certified", [
    ((), True),
    ((heavy(1.4),), False),
    ((GAINS_150_30, heavy(1.15)), False),
])
def test_several_hundred_trials(tmp_path, reps, certified):
    """Certified: the RMS error never grows over 400 trials. Refused: it grows somewhere."""
    spec = painting_spec(tmp_path, *reps)
    assert plant_ilc_analysis(spec).certified is certified
    try:
        rms = simulate(spec, iterations=400, progress=False).rms_rad
    except DivergenceError as err:
        rms = err.result.rms_rad
    grows = bool(np.any(rms[1:] > rms[:-1] * (1 + 1e-3)))
    assert grows is not certified


def test_docstring_examples_run():
    import doctest

    import rcopt.plant_ilc as module

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 5 and result.failed == 0


def test_result_serialises_and_names_its_scope(tmp_path):
    import json

    r = plant_ilc_analysis(painting_spec(tmp_path, GAINS_150_30, heavy(1.3)))
    d = json.loads(json.dumps(r.as_dict()))
    assert d["scope"] == "plant of the file" and d["certified"] is False
    assert d["bound"]["lower"] == r.bound.lower and d["rho_range"]["rho_min"] == r.rho_range.rho_min
    assert r.summary().startswith("learning for the plant of the file: NOT CERTIFIED")


def test_zoh_comparison_is_close_to_the_rk4_loop():
    spec = load_problem(PAINTING)
    rk4 = plant_ilc_analysis(spec)
    zoh = plant_ilc_analysis(spec, discretisation="zoh")
    assert zoh.discretisation == "zoh" and not zoh.bound.refined and not zoh.certified
    assert "not proven" in zoh.verdict
    assert abs(zoh.bound.lower - rk4.bound.lower) < 1e-3


def test_spectral_norm_of_the_branch_and_bound_is_the_largest_singular_value():
    """symbol_bound's batched ||X||_2 (eigvalsh of X^H X, faster than a batched SVD) agrees
    with numpy's SVD-based 2-norm to rounding, for real and complex batches."""
    from rcopt.plant_ilc import _spectral_norm

    rng = np.random.default_rng(2)
    X = rng.normal(size=(500, 4, 3, 3))
    Z = rng.normal(size=(500, 3, 3)) + 1j * rng.normal(size=(500, 3, 3))
    for A in (X, Z, 1e-6 * X, 1e6 * Z):
        ref = np.linalg.norm(A, 2, axis=(-2, -1))
        np.testing.assert_allclose(_spectral_norm(A), ref, rtol=1e-13)


@pytest.mark.parametrize("delta", [0, 1])
def test_lifted_power_bounds_are_the_l1_norms_of_the_dense_powers(delta):
    """X^k of the lower-triangular Toeplitz lifted operator: the FFT bound equals its exact
    1-norm (= inf-norm), and is above its 2-norm, at N = 200 (dense matrix powers)."""
    from rcopt.plant_ilc import lifted_power_bounds

    m = mode_loop(0.95, Kp=100, Kd=20, observer_gain=40, kp=100, kd=35, sample_time_s=1e-3)
    b = lifted_power_bounds(m, 200, 40, delta=delta)
    X = lifted_mode_matrix(m, 200, delta=delta)
    P = np.eye(200)
    for k in range(40):
        P = P @ X
        assert abs(b[k] - np.abs(P).sum(axis=0).max()) <= 1e-9 * b[k]
        assert abs(b[k] - np.abs(P).sum(axis=1).max()) <= 1e-9 * b[k]
        assert np.linalg.norm(P, 2) <= b[k] * (1 + 1e-12)
    with pytest.raises(InputError, match="delta"):
        lifted_power_bounds(m, 200, 5, delta=2)
