"""Tests of rcopt.stability: the configuration cover, the error system and its LMI certificates
(ERRATA 2's numbers, simulated Lyapunov decay and L2 gain, the numpy re-check, destabilised
designs) and their settings."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from scipy.integrate import solve_ivp

from rcopt import stability as st
from rcopt.dynamics import planar_arm
from rcopt.errors import InputError

RNG_SEED = 20261213


@functools.lru_cache(maxsize=1)
def _arm():
    # Table 1 of [1] with the link inertias (ERRATA 1b): M = [[18 + 6 c2, 8 + 3 c2], [., 8]].
    return planar_arm([5.0, 3.0], [1.0, 1.0], inertias=[2.0, 5.0])


@functools.lru_cache(maxsize=4)
def _system(form: str = "A", gain: float = 40.0, Kd: float = 20.0) -> st.ErrorSystem:
    return st.error_system(
        _arm(), 100.0, Kd, observer_form=form, observer_gain=None if form == "none" else gain
    )


@functools.lru_cache(maxsize=4)
def _gain(structure: str) -> st.LmiCertificate:
    return st.certify_gain(_system(), structure=structure)


@functools.lru_cache(maxsize=1)
def _decay() -> st.LmiCertificate:
    return st.certify_decay(_system())


# ----------------------------------------------------------------------------------------------
# Configuration cover
# ----------------------------------------------------------------------------------------------


def test_cover_matches_the_arm_and_its_bound_holds_between_grid_points():
    cover = _system().cover
    assert cover.grid_rad.size == 73  # 5-degree grid over [-pi, pi], as in ERRATA 2
    rng = np.random.default_rng(RNG_SEED)
    theta = rng.uniform(-math.pi, math.pi, 400)
    q1 = rng.uniform(-3, 3, 400)
    M_arm = np.array([np.asarray(_arm().M([a, b])) for a, b in zip(q1, theta, strict=True)])
    # ERRATA 1b: M_b = [[18 + 6 c2, 8 + 3 c2], [8 + 3 c2, 8]]
    c2 = np.cos(theta)
    M_ref = np.stack(
        [np.stack([18 + 6 * c2, 8 + 3 * c2], -1), np.stack([8 + 3 * c2, 8 + 0 * c2], -1)], -2
    )
    np.testing.assert_allclose(M_arm, M_ref, atol=1e-12)
    np.testing.assert_allclose(cover.minv_at(theta), np.linalg.inv(M_ref), atol=1e-12)
    # every theta is within the gap of a grid point, and M^-1 moves by at most r_k from it
    k = np.argmin(np.abs(theta[:, None] - cover.grid_rad[None]), axis=1)
    assert np.all(np.abs(theta - cover.grid_rad[k]) <= cover.max_gap_rad + 1e-12)
    dist = np.linalg.norm(cover.minv_at(theta) - cover.Minv[k], ord=2, axis=(1, 2))
    assert np.all(dist <= cover.radius[k])
    # the bound is nearly tight: at theta_k +- gap, within a factor 2 of the true change
    for sign in (1.0, -1.0):
        edge = np.clip(cover.grid_rad + sign * cover.max_gap_rad, -math.pi, math.pi)
        true = np.linalg.norm(cover.minv_at(edge) - cover.Minv, ord=2, axis=(1, 2))
        assert np.all(true <= cover.radius)
        assert np.max(cover.radius) < 2 * np.max(true)
    assert cover.lambda_star <= np.min(np.linalg.eigvalsh(M_ref)[:, 0]) + 1e-12


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    masses=hst.tuples(hst.floats(0.5, 8.0), hst.floats(0.2, 6.0)),
    lengths=hst.tuples(hst.floats(0.3, 1.5), hst.floats(0.3, 1.5)),
    com_frac=hst.tuples(hst.floats(0.1, 1.0), hst.floats(0.1, 1.0)),
    inertias=hst.tuples(hst.floats(0.0, 3.0), hst.floats(0.0, 3.0)),
    step=hst.floats(0.5, 8.0),
)
def test_cover_bound_holds_for_any_two_link_arm(masses, lengths, com_frac, inertias, step):
    arm = planar_arm(
        masses,
        lengths,
        com=[f * l for f, l in zip(com_frac, lengths, strict=True)],
        inertias=inertias,
    )
    cover = st.configuration_cover(arm, grid_step_deg=step)
    theta = np.random.default_rng(RNG_SEED).uniform(-math.pi, math.pi, 300)
    k = np.argmin(np.abs(theta[:, None] - cover.grid_rad[None]), axis=1)
    dist = np.linalg.norm(cover.minv_at(theta) - cover.Minv[k], ord=2, axis=(1, 2))
    assert np.all(dist <= cover.radius[k] * (1 + 1e-9) + 1e-15)
    M = np.array([np.asarray(arm.M([0.3, t])) for t in theta[:20]])
    np.testing.assert_allclose(cover.minv_at(theta[:20]), np.linalg.inv(M), rtol=1e-10)


def test_cover_rejects_what_it_cannot_cover():
    with pytest.raises(InputError, match="expected 2"):
        st.configuration_cover(planar_arm([1.0, 1.0, 1.0], [1.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="max > min"):
        st.configuration_cover(_arm(), theta_range_rad=(1.0, 0.5))


def test_error_system_eigenvalues_are_the_feedback_and_observer_roots():
    sys_ = _system()
    # [1] Eq. (17) corrected: block upper-triangular, eigenvalues of s^2 + Kd s + Kp and of -K.
    expected = np.sort_complex(np.r_[np.roots([1, 20, 100]), np.roots([1, 20, 100]), -40, -40])
    for Minv in sys_.cover.Minv[::12]:
        got = np.sort_complex(np.linalg.eigvals(sys_.A(Minv)))
        np.testing.assert_allclose(got, expected, atol=1e-5)  # a double root: sqrt(eps)-accurate


# ----------------------------------------------------------------------------------------------
# LMIs: ERRATA 2's example, invariants, verification
# ----------------------------------------------------------------------------------------------


def test_errata2_gain_certified_at_0_02501():
    block, full = _gain("block"), _gain("full")
    assert block.certified and full.certified, (block.reason, full.reason)
    # ERRATA 2 prints gamma = 0.025 (no between-grid bound); with the proven bound between
    # grid points the stability audit measured 0.0250116 (block) and 0.0250057 (full). The
    # tolerance (4e-4 relative) is far below a drift from 0.0251 to 0.027.
    assert block.gamma == pytest.approx(0.02501, abs=1e-5)
    assert full.gamma == pytest.approx(0.025006, abs=1e-5)
    # a full P is a relaxation of blkdiag(P1, P2); neither can beat 1/K = 0.025
    assert 0.025 <= full.gamma <= block.gamma * (1 + 1e-6)
    # no certificate can beat the H-infinity norm of any frozen configuration; the tau_tilde
    # channel alone, 1/(s + 40), has gain 1/40
    sys_ = _system()
    w = np.r_[0.0, np.geomspace(1e-2, 1e4, 300)]
    for Minv in sys_.cover.Minv[::9]:
        A = sys_.A(Minv)
        hinf = max(
            np.linalg.norm(np.linalg.solve(1j * wi * np.eye(6) - A, sys_.B_w), 2) for wi in w
        )
        assert block.gamma >= hinf * (1 - 1e-9)
    assert block.verification.passed and block.verification.max_eig_proven < 0


def test_gain_certificate_bounds_a_simulated_trajectory():
    """L2 gain: int |x|^2 <= gamma^2 int |w|^2 from x(0) = 0, for a time-varying theta2(t)."""
    cert = _gain("block")
    sys_ = _system()
    rng = np.random.default_rng(RNG_SEED)
    freqs, amps = rng.uniform(0.5, 30, 4), rng.uniform(0.5, 3, (4, 2))
    th_f, th_p = rng.uniform(0.5, 3.0), rng.uniform(0, 2 * np.pi)

    def w(t):
        return (amps * np.sin(freqs[:, None] * t)).sum(0)

    def rhs(t, z):
        theta = np.pi * np.sin(th_f * t + th_p)
        Minv = sys_.cover.minv_at(theta)[0]
        x = z[:6]
        dx = sys_.A(Minv) @ x + sys_.B_w @ w(t)
        return np.r_[dx, x @ x, w(t) @ w(t)]

    sol = solve_ivp(rhs, (0, 3.0), np.zeros(8), rtol=1e-8, atol=1e-11)
    energy_x, energy_w = sol.y[6, -1], sol.y[7, -1]
    assert energy_x <= cert.gamma**2 * energy_w
    assert energy_x > 0.2 * cert.gamma**2 * energy_w  # and the bound is not loose


def test_decay_certificate_and_simulated_lyapunov_decay():
    cert = _decay()
    assert cert.certified, cert.reason
    sys_ = _system()
    # no quadratic Lyapunov function certifies faster than the slowest eigenvalue (-10)
    assert 5.0 < cert.alpha < 10.0
    assert cert.stats["spectral_bound"] == pytest.approx(10.0, rel=1e-6)
    P = cert.P
    rng = np.random.default_rng(RNG_SEED + 1)
    x0 = rng.standard_normal(6)
    th_f = rng.uniform(1.0, 5.0)

    def rhs(t, x):
        return sys_.A(sys_.cover.minv_at(np.pi * np.cos(th_f * t))[0]) @ x

    t = np.linspace(0, 1.0, 201)
    sol = solve_ivp(rhs, (0, 1.0), x0, t_eval=t, rtol=1e-9, atol=1e-12)
    V = np.einsum("it,ij,jt->t", sol.y, P, sol.y)
    assert np.all(V <= V[0] * np.exp(-2 * cert.alpha * t) * (1 + 1e-6))


def test_verification_rejects_a_tampered_certificate():
    cert = _gain("block")
    sys_ = _system()
    ok = st.recheck_lmi(sys_, cert.P, kind="gain", gamma=cert.gamma)
    assert ok.passed
    # a gamma below the certified one is not supported by this P
    bad = st.recheck_lmi(sys_, cert.P, kind="gain", gamma=0.9 * cert.gamma)
    assert not bad.passed and "largest eigenvalue" in bad.reason
    # an indefinite P
    flipped = st.recheck_lmi(sys_, -cert.P, kind="gain", gamma=cert.gamma)
    assert not flipped.passed and "not positive definite" in flipped.reason
    # a decay rate above the certified one
    d = _decay()
    assert not st.recheck_lmi(sys_, d.P, kind="decay", alpha=1.5 * d.alpha).passed


@pytest.mark.parametrize(
    ("form", "gain", "Kd", "needle"),
    [
        ("A", 40.0, -20.0, "Kd = [-20.0, -20.0]"),
        ("A", -40.0, 20.0, "observer gain [-40.0, -40.0]"),
        ("none", 0.0, -20.0, "Kd = [-20.0, -20.0]"),
    ],
)
def test_destabilised_designs_are_not_certified_with_the_reason(form, gain, Kd, needle):
    sys_ = _system(form, gain, Kd)
    g = st.certify_gain(sys_)
    d = st.certify_decay(sys_)
    for cert in (g, d):
        assert not cert.certified
        assert needle in cert.reason and "eigenvalue with real part" in cert.reason


def test_observer_b_is_certified_and_slower_than_a():
    # ERRATA 2, observer B with X = diag(0.02, 0.05), i.e. Y = X^-1 = diag(50, 20)
    sys_ = st.error_system(_arm(), 100.0, 20.0, observer_form="B", observer_gain=[50.0, 20.0])
    g = st.certify_gain(sys_)
    assert g.certified, g.reason
    assert g.gamma > _gain("block").gamma  # slower observer, larger gain
    np.testing.assert_allclose(sys_.G[4:], -np.diag([50.0, 20.0]))


# ----------------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------------


def test_lmi_settings_defaults_are_the_documented_values_and_are_used():
    cfg = st.LmiSettings()
    assert (cfg.grid_step_deg, cfg.decay_margin, cfg.gain_margin, cfg.max_condition) == (
        5.0, 1e-6, 1e-7, 1e4
    )
    assert cfg.solver_options == {"max_iter": 300}
    # the defaults are what certify_* use without settings
    assert _decay().margin == cfg.decay_margin and _gain("block").margin == cfg.gain_margin
    assert _decay().verification.margin == pytest.approx(cfg.decay_margin * cfg.recheck_fraction)
    # a tighter condition cap is passed down: P is better conditioned and alpha smaller
    tight = st.certify_decay(_system(), settings=st.LmiSettings(max_condition=100.0))
    assert tight.certified and tight.stats["max_condition"] == 100.0
    assert tight.verification.P_condition <= 100.0 * (1 + 1e-6)
    assert tight.alpha < _decay().alpha
    # a larger gain margin is enforced in the solve and asked (a tenth) by the re-check
    wide = st.certify_gain(_system(), settings=st.LmiSettings(gain_margin=1e-4))
    assert wide.margin == 1e-4 and wide.verification.margin == pytest.approx(1e-5)
    assert wide.verification.max_eig_proven < -1e-5
    assert wide.gamma > _gain("block").gamma


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"decay_margin": 0.0}, "LmiSettings.decay_margin = 0.0; expected a number > 0"),
        ({"max_condition": 0.5}, "LmiSettings.max_condition = 0.5; expected a number >= 1"),
        ({"max_bisections": 2.5}, "LmiSettings.max_bisections = 2.5; expected a whole number"),
        ({"recheck_fraction": 2.0}, "recheck_fraction = 2.0; expected a number in (0, 1]"),
    ],
)
def test_lmi_settings_reject_bad_values(kwargs, needle):
    with pytest.raises(InputError) as err:
        st.LmiSettings(**kwargs)
    assert needle in str(err.value)


def test_docstring_examples_run():
    import doctest

    result = doctest.testmod(st, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 8 and result.failed == 0


def test_svec_is_clarabels_packing_and_preserves_the_inner_product():
    X = np.arange(9.0).reshape(3, 3)
    X = X + X.T
    s2 = math.sqrt(2.0)
    # upper triangle by columns: (0,0), (0,1), (1,1), (0,2), (1,2), (2,2); off-diagonals * sqrt 2
    np.testing.assert_array_equal(
        st._svec(X), [X[0, 0], s2 * X[0, 1], X[1, 1], s2 * X[0, 2], s2 * X[1, 2], X[2, 2]]
    )
    rng = np.random.default_rng(RNG_SEED)
    A, B = rng.standard_normal((2, 7, 7))
    A, B = A + A.T, B + B.T
    assert st._svec(A) @ st._svec(B) == pytest.approx(np.trace(A @ B), rel=1e-13)
    assert st._svec(np.stack([A, B])).shape == (2, 28)


def test_batched_error_system_and_lmi_stack_equal_the_one_at_a_time_forms():
    for form, gain in (("A", 40.0), ("B", 320.0)):
        sys_ = _system(form, gain)
        Minv = sys_.cover.Minv
        np.testing.assert_array_equal(sys_.A(Minv), np.array([sys_.A(m) for m in Minv]))
        P = _gain("full").P
        for kind, value in (("decay", 8.6), ("gain", 0.025**2)):
            one = np.array([st._lmi_matrix(sys_, sys_.A(m), P, kind, value) for m in Minv])
            np.testing.assert_array_equal(st._lmi_stack(sys_, Minv, P, kind, value), one)


def test_lmis_are_solved_by_clarabel_directly_without_cvxpy():
    """The LMI programs go to Clarabel as arrays: no modelling layer is imported (it cost
    about 0.5 s of compilation per problem and 1-3 s of import)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from rcopt import stability as st\n"
        "from rcopt.dynamics import planar_arm\n"
        "arm = planar_arm([5.0, 3.0], [1.0, 1.0], inertias=[2.0, 5.0])\n"
        "s = st.error_system(arm, 100.0, 20.0, observer_gain=40.0)\n"
        "c = st.certify_gain(s, settings=st.LmiSettings(grid_step_deg=30.0))\n"
        "print(c.certified, c.status, 'cvxpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "optimal", "False"]


def test_direct_program_is_the_cvxpy_formulation():
    """Agreement of two formulations: the gain LMI written independently in cvxpy (P as a
    symmetric matrix variable, bmat blocks) gives the same gamma to Clarabel's tolerance.
    (rcopt's former cvxpy program, with the same variables as the direct one, gave a
    bit-identical P on painting.)"""
    cp = pytest.importorskip("cvxpy")
    sys_ = _system()
    direct = _gain("block")
    nx, n = sys_.n_states, sys_.n_joints
    basis = st._p_basis(nx, n, "block")
    nb = basis.shape[0]
    P = cp.Variable((nx, nx), symmetric=True)
    p = cp.Variable(nb)
    s, mu = cp.Variable(), cp.Variable()
    m = st.LmiSettings().gain_margin
    Bw, G = sys_.B_w, sys_.G
    cons = [P == sum(p[i] * basis[i] for i in range(nb)), P >> m * np.eye(nx)]
    cons.append(cp.bmat([[s * np.eye(n), G.T @ P], [P @ G, s * np.eye(nx)]]) >> 0)
    for A, fac in zip(sys_.A_grid(), sys_.between_grid_factor, strict=True):
        L = cp.bmat(
            [
                [A.T @ P + P @ A + (1 + m + fac * s) * np.eye(nx), P @ Bw],
                [Bw.T @ P, (m - mu) * np.eye(n)],
            ]
        )
        cons.append(0.5 * (L + L.T) << 0)
    cp.Problem(cp.Minimize(mu), cons).solve(solver=cp.CLARABEL)
    assert direct.gamma == pytest.approx(math.sqrt(mu.value), rel=1e-6)
    # the minimiser P is not unique (many P reach the same gamma); both must verify
    other = st.recheck_lmi(sys_, P.value, kind="gain", gamma=math.sqrt(mu.value), margin=1e-8)
    assert other.passed and direct.verification.passed


# --------------------------------------------------------------------------------------------
# The SDP solution cache: the same program gives the same answer, without solving it again
# --------------------------------------------------------------------------------------------


def test_sdp_solution_cache_gives_the_same_certificate_bit_for_bit(tmp_path, monkeypatch):
    """A repeated decay bisection takes every solve from the cache and returns the same alpha,
    P and re-check; with the cache off (``$RCOPT_SDP_CACHE = 0``) Clarabel gives the same
    again; an unreadable entry is solved again and rewritten."""
    monkeypatch.setenv("RCOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(st.SDP_CACHE_ENV, raising=False)
    system = _system()
    cold = st.certify_decay(system)
    warm = st.certify_decay(system)
    entries = sorted(tmp_path.glob("rcopt_sdp_*.npz"))
    assert cold.stats["cached_solves"] == 0 and len(entries) == cold.stats["n_solves"] > 2
    assert warm.stats["cached_solves"] == warm.stats["n_solves"] == cold.stats["n_solves"]
    monkeypatch.setenv(st.SDP_CACHE_ENV, "0")
    off = st.certify_decay(system)
    assert off.stats["cached_solves"] == 0
    for other in (warm, off):
        assert other.alpha == cold.alpha and other.certified and cold.certified
        np.testing.assert_array_equal(other.P, cold.P)
        assert other.verification == cold.verification
        assert other.stats["bisection"] == cold.stats["bisection"]
    monkeypatch.delenv(st.SDP_CACHE_ENV)
    entries[0].write_bytes(b"not an npz file")
    again = st.certify_decay(system)
    assert again.stats["cached_solves"] == again.stats["n_solves"] - 1
    np.testing.assert_array_equal(again.P, cold.P)
    assert entries[0].read_bytes()[:2] == b"PK"  # rewritten as a zip (npz) archive


@pytest.mark.parametrize("max_condition, zero_solved", [(1e4, False), (100.0, True)])
def test_decay_bisection_solves_alpha_zero_only_when_its_first_step_fails(
        monkeypatch, max_condition, zero_solved):
    """The steps are those of the bisection from [0, spectral bound] (the same alphas, so the
    same programs, P and alpha); alpha = 0 is solved only after a failed first step."""
    monkeypatch.setenv("RCOPT_SDP_CACHE", "0")
    cert = st.certify_decay(_system(), settings=st.LmiSettings(max_condition=max_condition))
    steps = cert.stats["bisection"]
    lo, hi = 0.0, cert.stats["spectral_bound"]
    assert steps[0]["alpha"] == 0.5 * hi
    assert (steps[1]["alpha"] == 0.0) is zero_solved and steps[1]["verified"]
    bisection = [s for s in steps if s["alpha"] != 0.0]
    for s in bisection:  # each step the middle of the bracket the steps before left
        assert s["alpha"] == 0.5 * (lo + hi)
        lo, hi = (s["alpha"], hi) if s["verified"] else (lo, s["alpha"])
    assert cert.certified and cert.alpha == lo and tuple(cert.stats["alpha_bracket"]) == (lo, hi)
    assert hi - lo <= st.LmiSettings().decay_rel_tol * lo
    assert cert.stats["n_solves"] == len(bisection) + zero_solved


@pytest.mark.parametrize("structure", ["block", "full"])
def test_gain_program_is_the_one_at_a_time_products_bit_for_bit(structure, monkeypatch):
    """certify_gain builds its grid blocks as batched products; the program handed to Clarabel
    is byte for byte the one of the former one-at-a-time products (so the same P and gamma as
    before, and the same SDP cache key), written out here independently."""
    seen = []

    def record(n_z, c, A, b, sizes, options):
        seen.append((A.copy(), b.copy(), sizes))
        return "solver_error: recorded", None

    monkeypatch.setattr(st, "_clarabel_solve", record)
    monkeypatch.setenv("RCOPT_SDP_CACHE", "0")
    sys_ = _system()
    st.certify_gain(sys_, structure=structure)
    (A_got, b_got, sizes), = seen
    nx, n = sys_.n_states, sys_.n_joints
    basis = st._p_basis(nx, n, structure)
    nb, m = basis.shape[0], nx + n
    margin = st.LmiSettings().gain_margin
    Bw, G = sys_.B_w, sys_.G
    blocks = []
    P_c = np.concatenate([basis, np.zeros((2, nx, nx))])
    blocks.append((P_c, -margin * np.eye(nx)))
    norm = np.zeros((nb + 2, n + nx, n + nx))
    for i, E in enumerate(basis):
        norm[i, n:, :n] = E @ G
        norm[i, :n, n:] = (E @ G).T
    norm[nb] = np.eye(n + nx)
    blocks.append((norm, np.zeros((n + nx, n + nx))))
    const = np.zeros((m, m))
    const[:nx, :nx] = (1.0 + margin) * np.eye(nx)
    const[nx:, nx:] = margin * np.eye(n)
    for A, fac in zip(sys_.A_grid(), sys_.between_grid_factor, strict=True):
        lin = np.zeros((nb + 2, m, m))
        for i, E in enumerate(basis):
            lin[i, :nx, :nx] = A.T @ E + E @ A
            lin[i, :nx, nx:] = E @ Bw
            lin[i, nx:, :nx] = Bw.T @ E
        lin[nb, :nx, :nx] = fac * np.eye(nx)
        lin[nb + 1, nx:, nx:] = -np.eye(n)
        blocks.append((-lin, -const))
    A_want = np.vstack([-st._svec(co).T for co, _ in blocks])
    b_want = np.concatenate([st._svec(c0) for _, c0 in blocks])
    assert sizes == tuple(c0.shape[0] for _, c0 in blocks)
    assert A_got.tobytes() == A_want.tobytes() and b_got.tobytes() == b_want.tobytes()


def test_psd_blocks_is_psd_one_block_at_a_time_bit_for_bit():
    """_Lmis.psd_blocks (the plant gain LMI's grid, all points at once) stacks the program
    that psd gives one block at a time, byte for byte, with and without the parameter part."""
    rng = np.random.default_rng(7)
    K, n_z, m = 5, 4, 3
    coeff = rng.standard_normal((K, n_z, m, m))
    coeff = coeff + np.swapaxes(coeff, -1, -2)
    const = rng.standard_normal((K, m, m))
    const = const + np.swapaxes(const, -1, -2)
    par = rng.standard_normal((K, n_z, m, m))
    par = par + np.swapaxes(par, -1, -2)
    for p in (None, par):
        one, many = st._Lmis(n_z), st._Lmis(n_z)
        one.psd(-coeff[0, :, :2, :2], np.eye(2))  # a block of another size first
        many.psd(-coeff[0, :, :2, :2], np.eye(2))
        for k in range(K):
            one.psd(coeff[k], const[k], param_coeff=None if p is None else p[k])
        many.psd_blocks(coeff, const, param_coeff=p)
        assert one._sizes == many._sizes
        for a, b in zip(one.stack(), many.stack(), strict=True):
            assert a.tobytes() == b.tobytes()
