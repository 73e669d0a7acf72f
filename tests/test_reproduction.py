"""scripts/reproduce_paper.py: the paper-reproduction study.

* slow: the script's smallest configuration (``--quick``) runs end to end into a temporary
  folder, writes reproduction.md with every row of the comparison table and every figure it
  links, and leaves the repository's docs/ alone;
* fast: the table builder's verdicts follow the numbers (a contradiction of the paper is
  reported as one, a rational spline that equals the cubic one is called identical), on
  synthetic summaries with known answers.

scripts/ is not a package, so the script is imported by path.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_paper.py"


def _load():
    name = "_rcopt_reproduce_paper"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


repro = _load()


def _summary(rms_last, pct_last=None, *, rms_jerk=(30.0, 30.0), n_trials=80):
    """A Summary with the given final RMS error (rad) and per-joint percentages."""
    pct = np.full(2, 1e-5) if pct_last is None else np.asarray(pct_last, dtype=float)
    return repro.Summary(
        n_trials=n_trials,
        rms_percent_first=np.array([0.1, 0.02]),
        rms_percent_last=pct,
        rms_rad_first=1.7e-3,
        rms_rad_last=float(rms_last),
        rms_rad=np.geomspace(1.7e-3, rms_last, n_trials),
        range_of_motion_rad=np.array([1.4, 1.2]),
        rms_jerk=np.asarray(rms_jerk, dtype=float),
        peak_jerk=np.asarray(rms_jerk, dtype=float) * 3,
        max_jerk_jump=np.array([100.0, 100.0]),
        max_end_acceleration=np.array([10.0, 5.0]),
        start_acceleration=np.array([10.0, -5.0]),
        ipopt_status="Solve_Succeeded",
    )


def _study(*, improved_better: bool, rational_same: bool = True):
    """Summaries for every key run_study produces."""
    good, bad = _summary(1e-7, [1e-5, 1e-5]), _summary(5e-7, [3e-5, 3e-5])
    s = {}
    for problem, _, _ in repro.CASES:
        placements = ("nonuniform", "uniform") if problem == "painting" else ("nonuniform",)
        for placement in placements:
            s[(problem, placement, "cubic")] = bad if improved_better else good
            s[(problem, placement, "improved")] = good if improved_better else bad
            s[(problem, placement, "quintic")] = good
    for method in ("cubic", "improved", "quintic", "cubic-ik"):
        s[("simscape_friction", "nonuniform", method)] = _summary(1.36e-5, n_trials=10)
    s[("simscape_friction", "nonuniform", "rational")] = _summary(
        1.36e-5 if rational_same else 2e-5, n_trials=10
    )
    return s


def _row(rows, figure, quantity_part):
    hits = [r for r in rows if r[0] == figure and quantity_part in r[1]]
    assert len(hits) == 1, (figure, quantity_part, rows)
    return hits[0]


def test_table_has_every_row_of_the_issue():
    rows = repro.comparison_rows(_study(improved_better=True))
    figures = {r[0] for r in rows}
    for figure in ("Fig. 3 (cubic, nonuniform)", "Fig. 4 (improved, nonuniform)",
                   "Fig. 5 (cubic, uniform)", "Fig. 6 (improved, uniform)",
                   "Fig. 7 (case 1)", "Fig. 8 (case 2)", "Fig. 9 (case 3)", "Fig. 12"):
        assert figure in figures
    assert any("quintic" in r[1] for r in rows)
    # the paper's four printed RMSE values appear in the paper column
    paper = [r[2] for r in rows if r[1].startswith("RMSE after")]
    assert paper == ["3.6", "0.5", "2.9", "0.4"]
    # every row has its explanation
    assert all(len(r) == 5 and r[4].strip() for r in rows)


def test_verdicts_follow_the_numbers():
    agrees = repro.comparison_rows(_study(improved_better=True))
    contradicts = repro.comparison_rows(_study(improved_better=False))
    ratio = "ratio conventional / improved"
    assert _row(agrees, "Fig. 3/4", ratio)[4].startswith("agrees in direction")
    assert _row(agrees, "Fig. 3/4", ratio)[3] == "5"
    assert "contradicts the paper" in _row(contradicts, "Fig. 3/4", ratio)[4]
    assert "contradicts the paper" in _row(contradicts, "Fig. 8 (case 2)", "RMS error")[4]


def test_lower_overall_but_not_per_joint_is_reported_as_partly():
    cubic = _summary(5e-7, [3e-5, 1e-5])
    improved = _summary(4e-7, [1e-5, 2e-5])
    assert repro._lower_verdict(improved, cubic).startswith("partly")


def test_rational_equal_to_cubic_is_called_identical():
    same = repro.comparison_rows(_study(improved_better=True, rational_same=True))
    differ = repro.comparison_rows(_study(improved_better=True, rational_same=False))
    quantity = "rational B-spline differs"
    assert _row(same, "Fig. 12", quantity)[3] == "no (identical)"
    assert _row(differ, "Fig. 12", quantity)[3] == "yes"


def test_paper_factor_is_paper_over_ours():
    s = _study(improved_better=True)
    lo, hi = repro.paper_factor(s)
    # improved 1e-5 % against 0.5 and 0.4 %, cubic 3e-5 % against 3.6 and 2.9 %
    assert lo == pytest.approx(0.4 / 1e-5) and hi == pytest.approx(3.6 / 3e-5)


def test_quick_flag_and_default_docs_dir():
    args = repro.parse_args(["--quick", "--no-show"])
    config = repro.config_from_args(args)
    assert config.quick and config.iterations == 3 and config.friction_iterations == 2
    assert args.docs_dir == SCRIPT.parents[1] / "docs"
    full = repro.config_from_args(repro.parse_args([]))
    assert not full.quick and full.iterations is None  # the problem files' 80 and 10


@pytest.mark.slow
def test_quick_run_writes_the_page_and_its_figures(tmp_path):
    docs = SCRIPT.parents[1] / "docs" / "reproduction.md"
    before = docs.stat().st_mtime_ns if docs.exists() else None
    out = tmp_path / "docs"
    assert repro.main(["--no-show", "--quick", "--docs-dir", str(out)]) == 0
    text = (out / "reproduction.md").read_text(encoding="utf-8")
    assert "Quick configuration" in text
    for figure in ("Fig. 3 ", "Fig. 4 ", "Fig. 5 ", "Fig. 6 ", "Fig. 7 ", "Fig. 8 ",
                   "Fig. 9 ", "Fig. 12"):
        assert f"| {figure}" in text
    links = re.findall(r"\]\((figures/reproduction_[a-z_]+\.png)\)", text)
    written = sorted(f"figures/{p.name}" for p in (out / "figures").glob("reproduction_*.png"))
    assert sorted(links) == written and len(written) >= 11
    for link in links:
        assert (out / link).stat().st_size > 20_000, link
    # the repository's page is not touched by a run into another folder
    after = docs.stat().st_mtime_ns if docs.exists() else None
    assert after == before
