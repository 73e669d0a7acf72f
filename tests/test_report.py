"""Tests of rcopt.report and ``rcopt design``: the report folder's contents (images that exist,
a self-contained report.html, metrics.json against docs/metrics.schema.json and equal to the
design's numbers, reference CSVs), Markdown and HTML with the same content, the verdict on the
limits, a [joint_path] problem, atomic writing, refusal to overwrite, and the exit codes.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import json
import re
import subprocess
import sys
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from helpers import ROOT, SMALL
from helpers import painting_variant as variant

from rcopt._native import find_compiler
from rcopt.cli import main
from rcopt.errors import OutputExistsError
from rcopt.pipeline import DesignResult, design
from rcopt.problem import load_problem
from rcopt.report import FIGURES, default_report_dir, write_report

SCHEMA = json.loads((ROOT / "docs" / "metrics.schema.json").read_text())
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: The learning of SMALL falls to about 0.23 of the first trial's RMS error in 3 trials, so
#: with this ratio three trials count as converged.
RATIO = {"iterations = 80\n": "iterations = 80\nconverged_ratio = 0.3\n"}
#: The joint-path workload of the ILC benchmark, shortened to two moves of 0.5 s.
JOINT_PATH = ROOT / "benchmarks" / "ilc_reference.toml"


class _Refs(HTMLParser):
    """Every resource an HTML page references: (tag, attribute, value)."""

    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("src", "href", "srcset", "poster", "data") and value is not None:
                self.refs.append((tag, name, value))


def html_refs(path: Path) -> list[tuple[str, str, str]]:
    parser = _Refs()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser.refs


def check_png(data: bytes) -> tuple[int, int]:
    """Check a PNG's header; return its width and height in pixels."""
    assert data.startswith(PNG_SIGNATURE) and len(data) > len(PNG_SIGNATURE) + 100
    # IHDR: width and height > 0
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 0 and height > 0
    return width, height


def drawn_fraction(data: bytes) -> float:
    """The fraction of a PNG's pixels that are not white (something was drawn)."""
    from matplotlib.image import imread

    rgb = imread(io.BytesIO(data), format="png")[..., :3]
    return float(np.mean(np.any(rgb < 0.95, axis=-1)))


def md_table(text: str, heading: str) -> list[list[str]]:
    """The rows (cells as text) of the first table after ``## heading`` in Markdown."""
    lines = text.split(f"## {heading}\n", 1)[1].lstrip("\n").splitlines()
    rows = lines[: next(k for k, line in enumerate(lines) if not line.startswith("|"))]
    return [[c.strip() for c in r.strip("|").split(" | ")] for r in rows[:1] + rows[2:]]


class _Text(HTMLParser):
    """The visible text of an HTML page, one string per element."""

    def __init__(self) -> None:
        super().__init__()
        self.chunks: list[str] = []
        self._skip = 0

    _BLOCKS = ("p", "li", "h1", "h2", "h3", "td", "th", "figcaption", "div", "ul", "tr")

    def handle_starttag(self, tag, attrs):
        self._skip += tag in ("style", "title")
        if tag in self._BLOCKS:
            self.chunks.append(" ")

    def handle_endtag(self, tag):
        self._skip -= tag in ("style", "title")
        if tag in self._BLOCKS:
            self.chunks.append(" ")

    def handle_data(self, data):
        if not self._skip:
            self.chunks.append(data)


def html_text(path: Path) -> str:
    parser = _Text()
    parser.feed(path.read_text(encoding="utf-8"))
    return " ".join("".join(parser.chunks).split())


def md_plain(path: Path) -> str:
    """report.md without its markup: what a reader sees."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if re.fullmatch(r"\|(-+\|)+", line):
            continue  # a table's rule
        if line.startswith("|"):  # a table row: its cells
            line = " ".join(c.replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line))
        line = re.sub(r"!\[[^\]]*\]\([^)]+\)", " ", line)  # images (HTML: <img>)
        line = re.sub(r"\[([^\]]*)\]\([^)]+\)", r"\1", line)  # links: their text
        line = re.sub(r"^#+ |^- (OK|ATTENTION): |^- ", "", line)
        out.append(line.replace("`", "").replace("*", ""))
    return " ".join(" ".join(out).split())


def leftovers(parent: Path, name: str) -> list[Path]:
    """Temporary folders of a report named ``name`` that were left beside it."""
    return [p for p in parent.iterdir() if p.name.startswith(f".{name}.")]


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> DesignResult:
    spec = load_problem(variant(tmp_path_factory.mktemp("spec"), {**SMALL, **RATIO}))
    return design(
        spec, methods=["cubic", "rational"], iterations=3, codegen=False, compare_placements=True
    )


@pytest.fixture(scope="module")
def folder(result, tmp_path_factory) -> Path:
    return write_report(result, tmp_path_factory.mktemp("rep") / "report")


def test_folder_contents(folder, result):
    names = {p.name for p in folder.iterdir()}
    expected = {"report.html", "report.md", "metrics.json", "stability", ".rcopt-output"}
    expected |= {name for name, _ in FIGURES}
    expected |= {f"reference_{m}.csv" for m in result.methods}
    assert names == expected  # nothing else (no codegen/: the stage was off)
    assert {p.name for p in (folder / "stability").iterdir()} == {
        "certificate.json", "stability.md", "ilc_condition.png"
    }
    # each figure at its size (the per-joint panels: 2 joints), with something drawn on it
    sizes = {"references.png": (800, 540), "derivatives.png": (900, 720),
             "task_space.png": (1000, 500), "tracking_error.png": (1000, 580),
             "rms.png": (700, 420), "torques.png": (800, 540)}
    for name, _ in FIGURES:
        png = (folder / name).read_bytes()
        assert check_png(png) == sizes[name], name
        assert drawn_fraction(png) > 0.02, name
    # the report's numbers are the design's
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["verdict"] == {
        "converged": result.converged, "certified": result.certified,
        "best_method": result.best_method,
        "best_final_rms_rad": result.methods[result.best_method].rms_last_rad,
        "smoothest_method": result.smoothest_method,
        "methods_converged": ["cubic", "rational"], "methods_diverged": [],
        "methods_exceeding_limits": [], "success": True,
    }
    assert metrics["settings"] == {"methods": ["cubic", "rational"], "placement": "nonuniform",
                                   "iterations": 3, "converged_ratio": 0.3, "codegen": False}
    for name, m in result.methods.items():
        got = metrics["methods"][name]
        assert got["verdict"] == m.verdict == "converged"
        assert got["ratio_last_first"] == m.ratio and got["n_trials"] == m.n_trials == 3
        assert got["design"]["objective"] == (None if m.reference.objective is None else {
            "path_error_m2": m.reference.objective.path_error,
            "jerk_rad2_s5": m.reference.objective.jerk,
            "duration_s": m.reference.objective.duration,
            "total": m.reference.objective.total,
            "max_waypoint_error_m": m.reference.objective.max_waypoint_error_m,
            "max_limit_ratio": m.max_limit_ratio,
        })
        np.testing.assert_array_equal(got["design"]["knot_times_s"], m.reference.knot_times)
    assert {k: v for k, v in metrics["timings_s"].items() if k != "report"} == dict(
        result.timings_s
    )
    assert not leftovers(folder.parent, folder.name)


def test_markdown_and_html_show_the_same_content(folder, result):
    md, page = md_plain(folder / "report.md"), html_text(folder / "report.html")
    assert md == page
    # and that content is the design's: every verdict sentence, the summary rows' numbers
    for _ok, sentence in result.verdict_lines():
        assert sentence in md
    rows = {r[0]: r for r in md_table((folder / "report.md").read_text(), "Summary")}
    cubic = result.methods["cubic"]
    assert float(rows["cubic"][2]) == pytest.approx(cubic.rms_last_rad, rel=1e-3)
    assert float(rows["cubic"][6]) == pytest.approx(cubic.max_limit_ratio, rel=1e-2)
    assert rows["rational"][5] == rows["rational"][6] == "-"  # no path error, not checked
    # the wording says what the columns mean, in the report itself
    assert "Path error: the design objective's path term" in md
    assert "per joint" in md and "% of the range of motion" in md


def test_figures_evaluate_each_reference_once_per_grid(result):
    from rcopt.report_figures import render_figures

    calls: dict[str, list[tuple[int, int]]] = {}

    def counting(name, trajectory):
        def wrapped(t, nu=0):
            calls.setdefault(name, []).append((np.size(t), nu))
            return trajectory(t, nu)
        return wrapped

    counted = dataclasses.replace(result, methods={
        k: dataclasses.replace(m, reference=dataclasses.replace(
            m.reference, trajectory=counting(k, m.reference.trajectory)))
        for k, m in result.methods.items()
    })
    figures = render_figures(counted)
    assert [f.name for f in figures] == [name for name, _ in FIGURES]
    for name, seen in calls.items():
        # every (grid, derivative order) once, all joints at once: the references, the three
        # derivatives and the task-space path, plus the best method's drawn poses
        assert len(seen) == len(set(seen)), (name, seen)
        assert len(seen) == 5 + (name == result.best_method), (name, seen)


def test_timings_total_covers_every_row(folder, result):
    rows = md_table((folder / "report.md").read_text(), "Timings")
    assert rows[0] == ["stage", "seconds"]
    body = {name: float(v) for name, v in rows[1:]}
    assert list(body)[-2:] == ["report", "total (design and report)"]
    metrics = json.loads((folder / "metrics.json").read_text())
    total = body.pop("total (design and report)")
    assert body["report"] == pytest.approx(metrics["timings_s"]["report"], abs=0.006)
    assert total == pytest.approx(result.timings_s["total"] + body["report"], abs=0.011)
    assert total >= sum(body.values()) - 0.01 * len(body)


def test_the_footer_says_where_the_docs_are(folder):
    """docs/ is not installed with the package: the report says it is in the source repository."""
    for name in ("report.md", "report.html"):
        text = html.unescape(" ".join((folder / name).read_text().split()))
        assert "docs/report.md in rcopt's source repository" in text, name


def test_html_is_self_contained_and_its_images_exist(folder):
    refs = html_refs(folder / "report.html")
    images = [v for tag, attr, v in refs if tag == "img"]
    assert len(images) == len(FIGURES) + 1  # + the ILC condition of the stability section
    files = [name for name, _ in FIGURES] + ["stability/ilc_condition.png"]
    for src, name in zip(images, files, strict=True):
        assert src.startswith("data:image/png;base64,"), src[:60]
        # the very figure of the folder, in the order of FIGURES
        assert base64.b64decode(src.split(",", 1)[1], validate=True) == (folder / name).read_bytes()
    for tag, attr, value in refs:
        # nothing is loaded from elsewhere: no http(s), protocol-relative or absolute URLs,
        # no scripts or stylesheets; links point to files of the folder that exist
        assert not re.match(r"^(https?:)?//|^/", value), (tag, attr, value)
        assert tag not in ("script", "link", "iframe"), tag
        if tag == "a":
            assert (folder / value).exists(), value
    text = (folder / "report.html").read_text(encoding="utf-8")
    assert 'class="verdict good"' in text and text.count("<table>") == 4


def test_markdown_links_files_that_exist(folder):
    text = (folder / "report.md").read_text(encoding="utf-8")
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert {name for name, _ in FIGURES} <= set(images)
    for target in images:
        check_png((folder / target).read_bytes())
    for target in re.findall(r"(?<!!)\[[^\]]*\]\(([^)]+)\)", text):
        assert (folder / target).exists() and (folder / target).stat().st_size > 0, target


def test_metrics_json_validates_against_the_schema(folder, result):
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    metrics = json.loads((folder / "metrics.json").read_text())
    jsonschema.validate(metrics, SCHEMA)
    for name, m in result.methods.items():
        got = metrics["methods"][name]
        np.testing.assert_allclose(got["rms_per_trial"], m.simulation.rms_rad, rtol=1e-15)
        assert got["final_rms_rad"] == pytest.approx(m.rms_last_rad)
        assert got["rms_falling"] is True and got["n_trials"] == 3
        np.testing.assert_allclose(got["final_rms_percent"], m.simulation.rms_percent[-1])
        np.testing.assert_allclose(got["jerk"]["rms_jerk"], m.metrics.rms_jerk)
    ipopt = metrics["methods"]["cubic"]["design"]["ipopt"]
    assert ipopt["status"] == "Solve_Succeeded" and ipopt["wall_s"] > 0
    assert metrics["methods"]["rational"]["design"]["ipopt"] is None
    assert metrics["stability"]["certified"] is True
    assert metrics["stability"]["decay"]["alpha_per_s"] > 0
    assert metrics["verdict"]["best_method"] == result.best_method


def test_placement_comparison_is_recorded(folder, result):
    metrics = json.loads((folder / "metrics.json").read_text())
    cubic = metrics["methods"]["cubic"]["placements"]
    assert list(cubic) == ["uniform", "nonuniform", "optimized"]
    for p in cubic.values():
        assert p["error"] is None and p["ipopt"]["status"] == "Solve_Succeeded"
        assert p["ipopt"]["wall_s"] > 0
    # the used (file's) placement is the one designed, and "optimized" beats both fixed ones
    used = metrics["methods"]["cubic"]["design"]["objective"]["total"]
    assert cubic["nonuniform"]["objective"]["total"] == pytest.approx(used)
    best = cubic["optimized"]["objective"]["total"]
    assert best < cubic["uniform"]["objective"]["total"] and best < used
    # rational has no NLP, hence no "optimized"
    assert list(metrics["methods"]["rational"]["placements"]) == ["uniform", "nonuniform"]
    assert "optimized" in (folder / "report.md").read_text()


def test_schema_rejects_what_it_should(folder):
    # the schema is not vacuous: a missing key, a wrong type and an unknown key all fail
    metrics = json.loads((folder / "metrics.json").read_text())
    broken = json.loads(json.dumps(metrics))
    del broken["methods"]["cubic"]["rms_per_trial"]
    wrong = json.loads(json.dumps(metrics))
    wrong["stability"]["certified"] = "yes"
    extra = json.loads(json.dumps(metrics))
    extra["methods"]["cubic"]["rms"] = [1.0]
    for bad in (broken, wrong, extra):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, SCHEMA)


def test_reference_csv(folder, result):
    m = result.methods["cubic"]
    header = (folder / "reference_cubic.csv").read_text().splitlines()[0].split(",")
    assert header == ["t_s", "q1_rad", "q2_rad", "dq1_rad_s", "dq2_rad_s", "ddq1_rad_s2",
                      "ddq2_rad_s2"]
    data = np.loadtxt(folder / "reference_cubic.csv", delimiter=",", skiprows=1)
    t = m.simulation.first.t
    assert data.shape == (t.size, 7)
    np.testing.assert_allclose(data[:, 0], t, atol=1e-12)
    np.testing.assert_allclose(data[:, 1:3], m.reference.trajectory(t, 0), rtol=1e-10)
    np.testing.assert_allclose(data[:, 1:3], m.simulation.first.q_r, rtol=1e-10, atol=1e-12)
    # rest at start and end (every method's end velocities are zero)
    np.testing.assert_allclose(data[[0, -1], 3:5], 0.0, atol=1e-9)


def test_default_folder_name():
    now = datetime(2026, 12, 13, 9, 17, 5, tzinfo=UTC)
    assert default_report_dir("painting", now=now) == Path("runs/painting-20261213T091705Z")
    assert default_report_dir("a b/c", root="x", now=now).name == "a_b_c-20261213T091705Z"


def test_refuses_non_empty_folder_and_force_replaces_it(result, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="not empty"):
        write_report(result, out)
    assert (out / "keep.txt").read_text() == "mine"
    with pytest.raises(OutputExistsError, match="not written by rcopt"):
        write_report(result, out, force=True)
    assert (out / "keep.txt").read_text() == "mine"
    (out / ".rcopt-output").write_text("")  # force replaces only a folder rcopt wrote
    write_report(result, out, force=True)
    assert not (out / "keep.txt").exists() and (out / "report.html").exists()
    assert not leftovers(tmp_path, "out")


def test_an_error_while_writing_leaves_nothing(result, tmp_path):
    def broken(t, nu=0):
        raise RuntimeError("boom")

    m = result.methods["cubic"]
    bad_ref = dataclasses.replace(m.reference, trajectory=broken)
    bad = dataclasses.replace(
        result, methods={**result.methods, "cubic": dataclasses.replace(m, reference=bad_ref)}
    )
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"):
        write_report(bad, out)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    # an existing folder is left as it was, even with force
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / ".rcopt-output").write_text("")  # an rcopt folder, which force may replace
    with pytest.raises(RuntimeError, match="boom"):
        write_report(bad, out, force=True)
    assert sorted(p.name for p in out.iterdir()) == [".rcopt-output", "keep.txt"]
    assert not leftovers(tmp_path, "out")


def test_a_method_over_the_limits_is_flagged_in_the_report(result, tmp_path):
    # cubic, given the lower error, exceeds [design.limits] by 8 % between sample points
    def replaced(m, rms, ratio=None):
        sim = dataclasses.replace(m.simulation, rms_rad=np.asarray(rms, dtype=float))
        ref = m.reference
        if ratio is not None:
            ref = dataclasses.replace(
                ref, objective=dataclasses.replace(ref.objective, max_limit_ratio=ratio)
            )
        return dataclasses.replace(m, simulation=sim, reference=ref)

    over = dataclasses.replace(result, methods={
        "cubic": replaced(result.methods["cubic"], [1.0, 0.5, 0.01], 1.08),
        "rational": replaced(result.methods["rational"], [1.0, 0.5, 0.02]),
    })
    out = write_report(over, tmp_path / "over")
    metrics = json.loads((out / "metrics.json").read_text())
    jsonschema.validate(metrics, SCHEMA)
    assert metrics["verdict"]["best_method"] == "rational"
    assert metrics["verdict"]["methods_exceeding_limits"] == ["cubic"]
    assert metrics["methods"]["cubic"]["design"]["objective"]["max_limit_ratio"] == 1.08
    md = (out / "report.md").read_text()
    assert ("- ATTENTION: Limits: cubic by 8 % exceeds [design.limits] between sample points; it "
            "is not chosen as the best method.") in md
    assert "- OK: Best method: rational" in md
    rows = {r[0]: r for r in md_table(md, "Summary")}
    assert rows["cubic"][6] == "1.08 (exceeds)"
    # converged, certified and the chosen method meets the limits: a success, with a warning
    assert metrics["verdict"]["success"] is True
    assert 'class="verdict good"' in (out / "report.html").read_text()


@pytest.fixture(scope="module")
def joint_path(tmp_path_factory) -> tuple[DesignResult, Path]:
    """design() and write_report on a [joint_path] problem: one method (rest_to_rest), three
    trials of two 0.5 s moves, no codegen."""
    tmp = tmp_path_factory.mktemp("joint_path")
    text = JOINT_PATH.read_text()
    assert "segment_durations_s = [2.0, 2.0]" in text
    path = tmp / "jp.toml"
    path.write_text(text.replace("segment_durations_s = [2.0, 2.0]",
                                 "segment_durations_s = [0.5, 0.5]"))
    res = design(load_problem(path), iterations=3, codegen=False)
    return res, write_report(res, tmp / "report")


def test_joint_path_design_and_report(joint_path):
    res, folder = joint_path
    assert list(res.methods) == ["rest_to_rest"]
    m = res.methods["rest_to_rest"]
    assert m.metrics is None and m.rms_jerk is None and m.reference.objective is None
    assert m.max_limit_ratio is None and m.limits_met and m.n_trials == 3
    assert m.reference.duration_s == pytest.approx(1.0)
    assert res.best_method == "rest_to_rest" and res.smoothest_method is None
    # the folder: every figure, drawn (the task-space figure without a desired path)
    names = {p.name for p in folder.iterdir()}
    assert {name for name, _ in FIGURES} | {"reference_rest_to_rest.csv", "metrics.json"} <= names
    for name, _ in FIGURES:
        png = (folder / name).read_bytes()
        check_png(png)
        assert drawn_fraction(png) > 0.02, name
    assert check_png((folder / "task_space.png").read_bytes()) == (650, 500)  # one panel
    md = (folder / "report.md").read_text()
    assert "there is no desired path to compare with" in md
    assert "the [joint_path] reference as given" in md and "shaded" not in md
    assert "Limits:" not in md  # nothing was checked, so nothing is claimed
    rows = {r[0]: r for r in md_table(md, "Summary")}
    assert rows["rest_to_rest"][4:7] == ["-", "-", "-"]  # jerk, path error, limit ratio
    metrics = json.loads((folder / "metrics.json").read_text())
    jsonschema.validate(metrics, SCHEMA)
    got = metrics["methods"]["rest_to_rest"]
    assert got["jerk"] is None and got["design"]["objective"] is None
    assert got["design"]["solved"] is False and metrics["task"]["part_durations_s"] is None
    np.testing.assert_allclose(got["rms_per_trial"], m.simulation.rms_rad, rtol=1e-15)
    assert metrics["verdict"]["best_method"] == "rest_to_rest"
    # the CSV is the reference on the trials' sample times
    data = np.loadtxt(folder / "reference_rest_to_rest.csv", delimiter=",", skiprows=1)
    t = m.simulation.first.t
    np.testing.assert_allclose(data[:, 0], t, atol=1e-12)
    for nu in range(3):
        np.testing.assert_allclose(data[:, 1 + 2 * nu : 3 + 2 * nu], m.reference.trajectory(t, nu),
                                   rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(data[:, 1:3], m.simulation.first.q_r, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(data[len(t) // 2, 1:3], [1.0, -0.8], atol=1e-12)  # the waypoint


# --------------------------------------------------------------------------------------------
# rcopt design
# --------------------------------------------------------------------------------------------


def test_cli_exit_1_when_not_converged_and_the_text_says_so(result, tmp_path, capsys,
                                                          monkeypatch):
    # as with `--iterations 2`: the error fell but not to [ilc].converged_ratio; the summary
    # says "NOT converged", and the exit code agrees (it was 0)
    slow = {k: dataclasses.replace(m, simulation=dataclasses.replace(
        m.simulation, rms_rad=np.array([1.0, 0.8, 0.6]))) for k, m in result.methods.items()}
    monkeypatch.setattr("rcopt.pipeline.design",
                        lambda spec, **kw: dataclasses.replace(result, methods=slow))
    out = tmp_path / "slow"
    code = main(["design", "--task", str(result.spec.source), "--out", str(out)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert code == 1 and lines[-1] == str(out)
    assert "learning NOT converged (3 trials)" in lines[0]
    assert any(line.startswith("ATTENTION: Learning: 0 of 2 methods converged") for line in lines)
    assert json.loads((out / "metrics.json").read_text())["verdict"]["success"] is False


def test_cli_design_writes_the_folder_and_ends_with_its_path(tmp_path, capsys):
    spec = variant(tmp_path, {**SMALL, **RATIO})
    out = tmp_path / "runs" / "painting"
    code = main(["design", "--task", str(spec), "--methods", "cubic,rational", "--iterations",
                 "3", "--out", str(out)])
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    # 3 trials improve the error but do not converge: the exit code says so, as the text does
    assert code == (0 if "learning converged" in lines[0] else 1), captured.err
    assert lines[-1] == str(out)
    assert "stability CERTIFIED" in lines[0]
    assert {line.split()[0] for line in lines[3:-1]} == {"cubic", "rational"}
    for stage in ("reference cubic", "simulation rational", "stability", "report"):
        assert f"[{stage}] done" in captured.err
    metrics = json.loads((out / "metrics.json").read_text())
    jsonschema.validate(metrics, SCHEMA)
    assert metrics["settings"]["iterations"] == 3 and metrics["verdict"]["success"] is True
    assert not leftovers(out.parent, out.name)
    assert metrics["codegen"]["status"] == ("checked" if find_compiler() else "not compiled")
    assert metrics["codegen"]["method"] == metrics["verdict"]["best_method"]
    for rel in metrics["codegen"]["files"]:
        assert (out / rel).stat().st_size > 0
    # a second run into the same folder is refused at once (exit 2), the folder untouched
    before = sorted(p.name for p in out.iterdir())
    code = main(["design", "--task", str(spec), "--out", str(out), "--no-codegen"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.mark.parametrize(
    ("replacements", "message"),
    [
        # torque limits far too low for the path: IPOPT cannot meet them
        ({"torque_Nm = [400.0, 200.0]": "torque_Nm = [20.0, 10.0]",
          "control_points = [3, 20, 3]": "control_points = [2, 8, 2]"}, "torque"),
        # a process waypoint beyond the arm's reach (l1 + l2 = 2 m)
        ({"[1.4, 1.0],": "[1.9, 1.0],"}, r"waypoints 4 = \(1.9, 1\) m"),
    ],
    ids=["torque-limit", "waypoint-outside"],
)
def test_cli_infeasible_design_exits_2_without_a_folder(tmp_path, capsys, replacements, message):
    spec = variant(tmp_path, replacements)
    out = tmp_path / "runs" / "x"
    code = main(["design", "--task", str(spec), "--methods", "cubic", "--iterations", "3",
                 "--no-codegen", "--out", str(out)])
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert code == 2 and last.startswith("rcopt design: error: ")
    assert re.search(message, last), last
    assert not out.exists()
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_cli_bad_methods_exit_2_in_a_fresh_interpreter(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "rcopt", "design", "--task", "painting", "--methods",
         "cubic,bspline", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("rcopt design: error: --methods = ")
    assert not (tmp_path / "o").exists()


def test_cli_exit_1_when_a_method_diverges_and_the_report_says_so(tmp_path, capsys):
    # learning gains far too large: the trials diverge, the design is not certified; the report
    # is still written (a diverging design is a result), and the exit code is 1
    spec = variant(tmp_path, {
        **SMALL,
        "kp = [100.0, 100.0]     # 1/s^2": "kp = [100000.0, 100000.0]",
        "kd = [20.0, 20.0]       # 1/s\nDelta_s": "kd = [3000.0, 3000.0]\nDelta_s",
    })
    out = tmp_path / "diverged"
    code = main(["design", "--task", str(spec), "--methods", "rational", "--iterations", "5",
                 "--no-codegen", "--out", str(out)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert code == 1 and lines[-1] == str(out)
    assert "NOT converged" in lines[0] and "NOT CERTIFIED" in lines[0]
    metrics = json.loads((out / "metrics.json").read_text())
    jsonschema.validate(metrics, SCHEMA)
    m = metrics["methods"]["rational"]
    assert m["verdict"] == "diverged" and m["diverged_at_trial"] == m["n_trials"] < 5
    assert metrics["verdict"]["best_method"] is None
    assert metrics["verdict"]["methods_diverged"] == ["rational"]
    assert 'class="verdict bad"' in (out / "report.html").read_text()


def _with_trial_cover(result: DesignResult, *, leaves: bool) -> DesignResult:
    """``result`` as a gradient design whose plant condition is proven over the cubic trial's
    cover, the cubic trials checked against it (trial 2 of 3 leaving when ``leaves``): the
    certificate's law part as law_conditions and pipeline._trials_in_cover write it."""
    from rcopt.law_comparison import LATER_TRIALS_NOT_CHECKED
    from rcopt.pipeline import _trials_in_cover
    from rcopt.simulation import CoverCheck, trial_cover
    from rcopt.trial import trial_setup

    m = result.methods["cubic"]
    cover = trial_cover(trial_setup(result.spec, m.reference.trajectory))
    check = CoverCheck(cover=cover, trials=3, first_left=2 if leaves else None,
                       left_t_s=1.5 if leaves else None, left_theta2_rad=-2.5 if leaves else None,
                       left_error_rad=0.12 if leaves else None, n_left=2 if leaves else 0,
                       largest_error_rad=0.13 if leaves else 1e-3)
    m = dataclasses.replace(m, simulation=dataclasses.replace(m.simulation, cover_check=check))
    law = {"name": "gradient", "certified": False, "holds": True, "conditions": [],
           "checked": [], "jacobian_norm": None, "pd_analysis": "-",
           "not_checked": [f"{LATER_TRIALS_NOT_CHECKED} (theta2 error below 0.1 rad)", "other"],
           "cover": {"theta2_min_rad": cover.theta2_min_rad,
                     "theta2_max_rad": cover.theta2_max_rad, "cos_range": list(cover.cos_range),
                     "margin_rad": cover.margin_rad, "label": cover.label}}
    stab = _trials_in_cover(dataclasses.replace(result.stability, law=law), m)
    return dataclasses.replace(result, stability=stab,
                               methods={**result.methods, "cubic": m})


@pytest.mark.parametrize("leaves", [False, True])
def test_the_report_says_which_trials_the_plant_conditions_proof_covers(result, tmp_path,
                                                                        leaves):
    """A gradient design's certificate, report and metrics.json carry the check of the
    simulated trials against the cover its plant condition is proven over: all trials, or
    "trials 1..k" and what that means, with the first trial that left and where."""
    res = _with_trial_cover(result, leaves=leaves)
    law = res.stability.law
    tc = law["trials_in_cover"]
    assert tc["method"] == "cubic" and tc["covered_trials"] == (1 if leaves else 3)
    assert law["not_checked"] == ["other"]  # the later trials are checked now
    assert law["checked"][-1].startswith("the simulated trials of cubic against")
    summary = res.stability.summary()
    assert f"simulated trials (cubic): {tc['text']}" in summary
    folder = write_report(res, tmp_path / "report")
    metrics = json.loads((folder / "metrics.json").read_text())
    jsonschema.validate(metrics, SCHEMA)
    assert metrics["stability"]["law"]["trials_in_cover"]["first_left"] == (2 if leaves else None)
    assert metrics["methods"]["cubic"]["simulation"]["trial_cover"]["text"] == tc["text"]
    assert metrics["methods"]["rational"]["simulation"]["trial_cover"] is None  # the PD law's
    rows = {r[0]: r for r in md_table((folder / "report.md").read_text(), "Stability")}
    row = rows["learning law gradient, trials in its plant condition's cover"]
    if leaves:
        assert row[2] == "trials 1..1 of 3"
        assert "trial 2 of 3 left the plant condition's trial cover (theta2 in" in row[3]
        assert "at t = 1.5 s (theta2 = -2.5000 rad, theta2 error 0.12 rad" in row[3]
        assert "covers trial 1 only; it does not cover trial 2 nor trial 3 after it" in row[3]
    else:
        assert row[2] == "all 3 trials" and "all 3 trials stayed in" in row[3]
    assert tc["text"] in (folder / "stability" / "stability.md").read_text()
    verdict = dict((text.split(":")[0], text) for _, text in res.verdict_lines())["Stability"]
    assert ("which cubic's trial 2 of 3 left: the proof covers its trials 1..1 only" in verdict
            ) is leaves
