"""The painting task's certificate and robustness margins against stored reference values.

tests/reference/painting_certificate.json holds the numbers as computed before the SDP
solution cache (:func:`rcopt.stability._cached_solve`) and the guided bisection of the
robustness margins (:func:`rcopt.plant_margins._bisect_guided`): the speed-ups must not move them
(1e-9 relative), with an empty cache (cold) and a filled one (warm)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rcopt.certificate import LEARNING_ACCURACY, LEARNING_MARGIN, certify_problem
from rcopt.pipeline import _stability_message
from rcopt.plant_margins import BisectionResult, _bisect, _bisect_guided, robustness_margins
from rcopt.problem import load_problem, resolve_task

REFERENCE = json.loads(
    (Path(__file__).parent / "reference" / "painting_certificate.json").read_text()
)
RTOL = 1e-9


def _numbers(report) -> dict:
    pg, pd = report.plant_gain, report.plant_decay
    return {
        "decay_alpha_per_s": report.decay.alpha, "decay_P": report.decay.P,
        "gain_block_gamma": report.gain_block.gamma, "gain_block_P": report.gain_block.P,
        "gain_full_gamma": report.gain_full.gamma, "gain_full_P": report.gain_full.P,
        "plant_decay_alpha_per_s": pd.alpha, "plant_decay_P": pd.P,
        "plant_gain_alpha_per_s": pg.alpha, "plant_gain_mu": pg.mu, "plant_gain_P": pg.P,
        "plant_gain_error_bound_rad": pg.error_bound,
        "plant_gain_rate_error_bound_rad_s": pg.rate_error_bound,
    }


def test_painting_certificate_matches_the_reference_cold_and_warm(tmp_path, monkeypatch):
    monkeypatch.setenv("RCOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("RCOPT_SDP_CACHE", raising=False)
    spec = load_problem(resolve_task("painting"))
    cold = certify_problem(spec)
    warm = certify_problem(spec)
    assert warm.plant_gain.n_cached_solves == warm.plant_gain.n_solves == 1
    assert warm.plant_decay.n_cached_solves == warm.plant_decay.n_solves > 1
    assert cold.plant_decay.n_cached_solves == 0
    # the stage line of rcopt design says where the solver's answers came from
    assert _stability_message(cold, "") == "certified"
    n = sum(c.stats["n_solves"] for c in (warm.decay, warm.gain_block, warm.gain_full)) + 1 + (
        warm.plant_decay.n_solves)
    assert _stability_message(warm, "") == (
        f"certified; {n} of {n} LMI solves from the solution cache, re-checked")
    for report in (cold, warm):
        assert report.certified is REFERENCE["certified"]
        for key, value in _numbers(report).items():
            np.testing.assert_allclose(np.asarray(value, float), np.asarray(REFERENCE[key]),
                                       rtol=RTOL, atol=0.0, err_msg=key)


def test_painting_robustness_margins_match_the_reference():
    """The guided bisection finds the brackets of the bisection with a proof at every step
    (28 bounds before, 3 now)."""
    m = robustness_margins(load_problem(resolve_task("painting")),
                           margin=LEARNING_MARGIN, accuracy=LEARNING_ACCURACY)
    for key in ("uniform_scale_error", "payload_kg"):
        b = getattr(m, key)
        assert [b.certified_at, b.refused_at] == REFERENCE[f"robustness_{key}"], key
    assert m.uniform_scale_error.evaluations + m.payload_kg.evaluations <= 6


@pytest.mark.parametrize("transition, limit", [(0.3137, 0.9), (57.3, 100.0), (0.0, 1.0),
                                               (5.0, 2.0)])
@pytest.mark.parametrize("bias", [-0.05, 0.0, 0.2])
def test_guided_bisection_is_the_bisection_with_two_proofs(transition, limit, bias):
    """For a verdict that grows with the size, the guided bisection gives _bisect's result
    whatever the guesses (a guessed transition off by ``bias`` relative), with at most a few
    proofs; each point is proven once, at most two per run of the bisection."""
    proofs: list[float] = []

    def prove(x: float) -> bool:
        proofs.append(x)
        return x < transition

    exact = _bisect(lambda x: x < transition, limit, 0.02)
    rng = np.random.default_rng(20261216)
    noise = rng.uniform(-1.0, 1.0, size=64)
    guesses = iter(noise)

    def guess(x: float) -> bool:
        return x < transition * (1.0 + bias * next(guesses, 0.0))

    guided, runs = _bisect_guided(guess, prove, limit, 0.02)
    assert isinstance(guided, BisectionResult)
    assert (guided.certified_at, guided.refused_at) == (exact.certified_at, exact.refused_at)
    assert len(proofs) == len(set(proofs)) and len(proofs) <= 2 * runs
    if bias == 0.0:  # right guesses: the two points the result rests on, proven once each
        assert len(proofs) <= 2 and runs == 1


def test_verify_of_a_planar_task_imports_no_scipy_spatial(tmp_path):
    """scipy.spatial (0.2-0.3 s of import) is for URDF paths' rotations only."""
    code = (
        "import sys\n"
        "from rcopt.cli import main\n"
        "try:\n"
        "    main(['verify', '--task', 'painting'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('SPATIAL', 'scipy.spatial' in sys.modules, file=sys.stderr)\n"
    )
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=120)
    assert "SPATIAL False" in proc.stderr, proc.stderr[-2000:]
