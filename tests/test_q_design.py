"""``[ilc].q_filter_cutoff_hz = "design"``: the key, the designed cutoff, verify's hint and the
report's figure (rcopt.q_filter, rcopt.learning.q_design)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rcopt.errors import ProblemFileError
from rcopt.ilc_convergence import ilc_convergence
from rcopt.learning.q_design import (
    MONOTONE_TARGET,
    design_q_filter,
    learning_factor,
    loop_responses,
    predicted_error_psd,
    q_filter_hint,
    q_filter_magnitude,
)
from rcopt.problem import load_problem, problems_dir
from rcopt.q_filter import (
    FIGURE_CAPTION,
    FIGURE_NAME,
    resolve_q_filter,
    shows_q_filter_figure,
)


def _painting(tmp_path: Path, *, task: str = "painting", Delta_s: float = 0.005,
              cutoff: str | None = '"design"', extra: str = "") -> Path:
    text = (problems_dir() / f"{task}.toml").read_text()
    line = f"Delta_s = {Delta_s}" + ("" if cutoff is None else f"\nq_filter_cutoff_hz = {cutoff}")
    assert "Delta_s = 0.001\n" in text
    text = text.replace("Delta_s = 0.001\n", line + "\n" + extra, 1)
    path = tmp_path / f"{task}_q.toml"
    path.write_text(text)
    return path


# ---- the key


def test_design_parses_as_a_request_and_a_number_as_before(tmp_path):
    spec = load_problem(_painting(tmp_path))
    assert spec.ilc.q_filter_cutoff_hz is None and spec.ilc.q_filter_design == "requested"
    num = load_problem(_painting(tmp_path, cutoff="20.0"))
    assert num.ilc.q_filter_cutoff_hz == 20.0 and num.ilc.q_filter_design is None
    default = load_problem(problems_dir() / "painting.toml")
    assert default.ilc.q_filter_cutoff_hz is None and default.ilc.q_filter_design is None
    assert resolve_q_filter(default) == (default, None)  # nothing asked: the same object
    assert resolve_q_filter(num)[0] is num


@pytest.mark.parametrize("value, expected", [
    ('"auto"', 'a positive number in Hz or "design"'),
    ("-3.0", 'a positive number in Hz or "design"'),
    ("600.0", "a cutoff below the Nyquist frequency 500 Hz"),
])
def test_a_bad_cutoff_names_file_key_value_and_expectation(tmp_path, value, expected):
    path = _painting(tmp_path, cutoff=value)
    with pytest.raises(ProblemFileError) as err:
        load_problem(path)
    msg = str(err.value)
    assert str(path) in msg and "[ilc].q_filter_cutoff_hz" in msg and expected in msg
    assert value.strip('"') in msg


def test_design_needs_the_scaled_form(tmp_path):
    path = _painting(tmp_path, extra="")
    text = path.read_text().replace('form = "scaled"', 'form = "torque"', 1)
    path.write_text(text)
    with pytest.raises(ProblemFileError, match=r"q_filter_cutoff_hz = 'design'; expected a "
                       r"number in Hz with \[ilc\].form = 'torque'"):
        load_problem(path)


# ---- the designed cutoff


@pytest.mark.parametrize("Delta_s", [0.005, 0.03])
def test_design_gives_the_cutoff_design_q_filter_gives(tmp_path, Delta_s):
    """Without non-repeating conditions (painting) the cutoff is step 1's: design_q_filter's
    monotone cutoff at the certificate's margin, the lowest over the joints, capped below the
    Nyquist frequency (Delta = 5 ms: the cap; 30 ms: the bisection)."""
    spec = load_problem(_painting(tmp_path, Delta_s=Delta_s))
    done, choice = resolve_q_filter(spec)
    c, il = spec.controller, spec.ilc
    gains = {(c.Kp[j], c.Kd[j], il.kp[j], il.kd[j]) for j in range(spec.n_joints)}
    expected = min(
        min(design_q_filter(*g, sample_time_s=1e-3, Delta_s=Delta_s,
                            contraction=1 - 1e-3).monotone_cutoff_hz, 499.5)
        for g in gains)
    assert MONOTONE_TARGET == 1 - 1e-3
    assert done.ilc.q_filter_cutoff_hz == pytest.approx(expected, rel=1e-12)
    assert choice is not None and not choice.noisy and choice.cutoff_hz == expected
    assert (Delta_s == 0.005) == (expected == 499.5)
    assert choice.contraction <= MONOTONE_TARGET + 1e-9
    assert done.ilc.q_filter_design == choice.reason
    assert choice.reason.startswith(f"Q-filter cutoff designed: {expected:.4g} Hz")
    # the unfiltered iteration is not monotone at this shift; every stage gets the number
    w, L = learning_factor(c.Kp[0], c.Kd[0], il.kp[0], il.kd[0], sample_time_s=1e-3,
                           Delta_s=Delta_s)
    assert np.abs(L).max() > 1.0
    assert resolve_q_filter(done)[0] is done  # resolved once: a second call changes nothing


def test_the_predicted_settled_error_is_the_fixed_point_of_the_iteration():
    """Invariant: the bias term is |e_inf / e_1|^2 of the iteration's fixed point at one
    frequency, and the noise term the stationary variance of w_{i+1} = Q L w_i - Q n_i seen
    through G_e, by simulating that scalar iteration (seeded)."""
    w = np.array([2 * math.pi * 30.0])
    L, G = loop_responses(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=5e-3, omega_rad_s=w)
    Q = q_filter_magnitude(40.0, 1e-3, w)
    bias = predicted_error_psd(L, G, Q, [1.0], [0.0])[0]
    e1, wk = 1.0, 0.0
    H = 1.0 - L[0]  # e^{jw Delta} H: e = G w + e1 and the update subtracts K e
    K = H / G[0]
    for _ in range(3000):
        wk = Q[0] * (wk - K * (G[0] * wk + e1))
    assert abs(G[0] * wk + e1) ** 2 == pytest.approx(bias, rel=1e-9)
    rng = np.random.default_rng(16)
    n = (rng.standard_normal(200_000) + 1j * rng.standard_normal(200_000)) / math.sqrt(2)
    v, acc = 0.0, []
    for x in n:
        v = Q[0] * L[0] * v - Q[0] * x
        acc.append(abs(G[0] * v) ** 2)
    var = predicted_error_psd(L, G, Q, [0.0], [1.0])[0]
    assert np.mean(acc[1000:]) == pytest.approx(var, rel=0.03)


def test_verify_hint_names_the_key_and_the_designed_value():
    a = ilc_convergence([100.0, 100.0], [20.0, 20.0], [100.0, 100.0], [20.0, 20.0],
                        sample_time_s=1e-3, duration_s=0.5, Delta_s=5e-3)
    hint = q_filter_hint(a, monotone=False)
    assert hint is not None and hint.startswith("set [ilc].q_filter_cutoff_hz = 499.5 ")
    assert '= "design"' in hint
    assert q_filter_hint(a, monotone=True) is None
    one = ilc_convergence([100.0], [20.0], [100.0], [20.0], sample_time_s=1e-3,
                          duration_s=0.5, Delta_s=1e-3)
    assert q_filter_hint(one, monotone=False) is None  # delta = 1: not the shift's doing
    narrow = dataclasses.replace(a, q_filter_cutoff_hz=20.0)
    assert q_filter_hint(narrow, monotone=False) is None  # the filter is not too wide
    wide = ilc_convergence([100.0], [20.0], [100.0], [20.0], sample_time_s=1e-3,
                           duration_s=0.5, Delta_s=30e-3, q_filter_cutoff_hz=400.0)
    hint = q_filter_hint(wide, monotone=False)
    assert hint is not None and "the file's 400 Hz is wider" in hint


def test_verify_prints_the_hint_for_an_unfiltered_shift_of_five_samples(tmp_path):
    from rcopt.certificate import certify_problem

    spec = load_problem(_painting(tmp_path, cutoff=None))
    short = dataclasses.replace(spec, path=dataclasses.replace(
        spec.path, durations_s=(0.2, 0.4, 0.2)))
    text = certify_problem(short, scope="nominal").summary()
    lines = [ln for ln in text.splitlines() if ln.strip().startswith("hint")]
    assert len(lines) == 1 and "set [ilc].q_filter_cutoff_hz = 499.5" in lines[0]
    default = certify_problem(dataclasses.replace(short, ilc=dataclasses.replace(
        short.ilc, Delta_s=1e-3)), scope="nominal").summary()
    assert "hint" not in default


# ---- the report's figure


def test_the_figure_shows_only_where_a_filter_or_a_long_shift_is(tmp_path):
    default = load_problem(problems_dir() / "painting.toml")
    assert not shows_q_filter_figure(default)  # the default report stays as it was
    assert shows_q_filter_figure(load_problem(_painting(tmp_path, cutoff=None)))
    assert shows_q_filter_figure(load_problem(_painting(tmp_path, Delta_s=0.001,
                                                        cutoff="20.0")))
    gradient = dataclasses.replace(default, ilc=dataclasses.replace(default.ilc,
                                                                   law="gradient"))
    assert not shows_q_filter_figure(dataclasses.replace(gradient, ilc=dataclasses.replace(
        gradient.ilc, Delta_s=0.005)))


def test_design_report_has_the_q_filter_figure_with_its_caption(tmp_path):
    from rcopt.pipeline import design
    from rcopt.report import write_report

    spec = load_problem(_painting(tmp_path, Delta_s=0.03))
    spec = dataclasses.replace(spec, path=dataclasses.replace(  # a short trial: a fast test
        spec.path, durations_s=(0.4, 0.8, 0.4)))
    res = design(spec, methods=["rational"], iterations=2, codegen=False, scope="nominal")
    fc = resolve_q_filter(spec)[0].ilc.q_filter_cutoff_hz
    assert fc is not None and fc < 100.0
    # resolved at the start, the same number in the trials and the certificate
    assert res.spec.ilc.q_filter_cutoff_hz == fc == res.stability.ilc.q_filter_cutoff_hz
    assert f"Q-filter at {fc:g} Hz" in res.methods["rational"].simulation.learning
    out = write_report(res, tmp_path / "report")
    png = (out / FIGURE_NAME).read_bytes()
    assert png[:4] == b"\x89PNG"
    md = (out / "report.md").read_text()
    assert f"]({FIGURE_NAME})" in md and FIGURE_CAPTION in md
    assert "data:image/png;base64" in (out / "report.html").read_text()


@pytest.mark.slow
def test_designed_filter_makes_painting_real_with_5_ms_certified_monotone(tmp_path):
    """The acceptance line: painting_real with Delta = 5 ms and no filter is not certified
    (the plant's learning symbol exceeds 1); with the designed cutoff it is."""
    from rcopt.certificate import certify_problem

    none = load_problem(_painting(tmp_path, task="painting_real", cutoff=None))
    spec, choice = resolve_q_filter(load_problem(_painting(tmp_path, task="painting_real")))
    assert choice is not None and choice.noisy and choice.cutoff_hz < choice.monotone_cutoff_hz
    before, after = certify_problem(none), certify_problem(spec)
    assert not before.plant_ilc.certified
    assert any(ln.strip().startswith("hint") for ln in before.summary().splitlines())
    assert after.plant_ilc.certified and all(j.verdict == "monotonic" for j in after.ilc.joints)


def test_an_unresolved_design_cutoff_is_refused_by_the_library(tmp_path):
    """A "design" file loaded and run without resolve_q_filter would run with no Q-filter:
    trial_setup and certify_problem refuse it, naming the file, the key and what to call."""
    import dataclasses

    from rcopt.certificate import certify_problem
    from rcopt.errors import InputError
    from rcopt.problem import load_problem, problems_dir
    from rcopt.trial import trial_setup

    spec = load_problem(problems_dir() / "painting.toml")
    spec = dataclasses.replace(spec, ilc=dataclasses.replace(
        spec.ilc, Delta_s=0.005, q_filter_design="requested"))
    for call in (lambda: trial_setup(spec), lambda: certify_problem(spec, scope="nominal")):
        with pytest.raises(InputError, match=r"painting\.toml: \[ilc\]\.q_filter_cutoff_hz = "
                           r"\"design\" is not resolved; expected spec = "
                           r"rcopt\.q_filter\.resolve_q_filter\(spec\)"):
            call()
