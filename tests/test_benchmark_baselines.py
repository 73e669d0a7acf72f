"""Cross-checks of the hand-written benchmark baselines in benchmarks/.

* numpy RK4 (the accuracy oracle) vs the C99 loop: same algorithm, so the
  per-trial RMS must agree to round-off (asserted at 1e-10 relative).
* scipy solve_ivp(RK45, rtol 1e-6, atol 1e-8) vs numpy RK4: different
  integrators; agreement to what rtol = 1e-6 allows on the RMS of a ~2e-3 rad
  error signal (asserted at 1e-4 relative, observed a few 1e-6).
* sanity of the ILC itself: trial-1 RMS small but nonzero, RMS falls over
  trials 1 -> 3.

benchmarks/ is not a package, so the scripts are imported by path.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

BENCH_DIR = Path(__file__).resolve().parent.parent / "benchmarks"


def _load(name: str):
    path = BENCH_DIR / f"{name}.py"
    mod_name = f"_rcopt_bench_{name}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, path)
    assert spec is not None and spec.loader is not None, path
    mod = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = mod
    spec.loader.exec_module(mod)
    return mod


numpy_rk4 = _load("ilc_numpy_rk4")
scipy_baseline = _load("ilc_scipy_baseline")
c_loop = _load("ilc_c_loop")

N_TRIALS = 3


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def _check_result_dict(res: dict, n_trials: int) -> None:
    assert res["n_trials"] == n_trials
    assert len(res["rms_per_trial"]) == n_trials
    assert all(math.isfinite(r) and r > 0.0 for r in res["rms_per_trial"])
    assert res["wall_s"] > 0.0
    expected_ns = res["wall_s"] / (n_trials * 4000) * 1e9
    assert res["per_step_ns"] == pytest.approx(expected_ns, rel=1e-6)


@pytest.fixture(scope="module")
def numpy_result() -> dict:
    return numpy_rk4.run(N_TRIALS)


@pytest.fixture(scope="module")
def c_result() -> dict:
    if c_loop.find_compiler() is None:
        pytest.skip("no C compiler found ($CC, gcc on PATH, /usr/bin/gcc); C baseline not built")
    return c_loop.run(N_TRIALS)


def test_numpy_rk4_result_and_ilc_sanity(numpy_result):
    _check_result_dict(numpy_result, N_TRIALS)
    rms = numpy_result["rms_per_trial"]
    # trial 1 (u_l = 0): feedback + observer leave a small but nonzero error
    assert 1e-4 < rms[0] < 1e-2
    # learning reduces the error trial over trial
    assert rms[0] > rms[1] > rms[2]
    assert rms[2] < 0.95 * rms[0]


def test_c_loop_matches_numpy_rk4(numpy_result, c_result):
    _check_result_dict(c_result, N_TRIALS)
    pairs = zip(c_result["rms_per_trial"], numpy_result["rms_per_trial"], strict=True)
    for i, (rc, rn) in enumerate(pairs):
        assert _rel(rc, rn) < 1e-10, f"trial {i + 1}: C {rc!r} vs numpy {rn!r}"


def test_scipy_matches_numpy_rk4(numpy_result):
    n = 2
    res = scipy_baseline.run(n)
    _check_result_dict(res, n)
    assert res["rtol"] == 1e-6 and res["atol"] == 1e-8
    rms_s = res["rms_per_trial"]
    rms_n = numpy_result["rms_per_trial"][:n]
    for i, (rs, rn) in enumerate(zip(rms_s, rms_n, strict=True)):
        rel = _rel(rs, rn)
        assert rel < 1e-4, f"trial {i + 1}: scipy {rs!r} vs numpy RK4 {rn!r} (rel {rel:.2e})"
    # the integrators differ, so the agreement must not be suspiciously exact either
    assert any(_rel(rs, rn) > 1e-12 for rs, rn in zip(rms_s, rms_n, strict=True))
    assert 1e-4 < rms_s[0] < 1e-2
    assert rms_s[0] > rms_s[1]


@pytest.mark.parametrize("name", ["ilc_numpy_rk4", "ilc_scipy_baseline", "ilc_c_loop"])
def test_cli_prints_one_json_line(name, capsys, monkeypatch, numpy_result):
    mod = _load(name)
    if name == "ilc_c_loop" and c_loop.find_compiler() is None:
        pytest.skip("no C compiler found ($CC, gcc on PATH, /usr/bin/gcc)")
    if name == "ilc_numpy_rk4":
        # the numpy oracle takes ~2 s per trial; its run() is covered by the fixture,
        # so only the CLI plumbing is exercised here (with a 1-trial result of that shape)
        one = dict(numpy_result, n_trials=1, rms_per_trial=numpy_result["rms_per_trial"][:1])
        one["per_step_ns"] = one["wall_s"] / 4000 * 1e9
        seen = []
        monkeypatch.setattr(mod, "run", lambda n: seen.append(n) or one)
        assert mod.main(["--trials", "1"]) == 0
        assert seen == [1]
    else:
        assert mod.main(["--trials", "1"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert len(lines) == 1
    res = json.loads(lines[0])
    for key in ("wall_s", "per_step_ns", "n_trials", "rms_per_trial"):
        assert key in res
    _check_result_dict(res, 1)


@pytest.mark.parametrize("name", ["ilc_numpy_rk4", "ilc_scipy_baseline", "ilc_c_loop"])
def test_rejects_nonpositive_trials(name):
    with pytest.raises(ValueError):
        _load(name).run(0)
