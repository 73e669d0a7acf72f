"""Tests of rcopt.certificate: the certificate of a problem file (its scope, caveats, rejections and
``[verify]`` settings), certificate.json (the one serialiser, re-checked with numpy alone by the
script of docs/stability.md, and the same as metrics.json's stability section), stability.md,
the figure, the folder writer and the ``rcopt verify`` command."""

from __future__ import annotations

import dataclasses
import functools
import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from helpers import (
    GAINS_100_35,
    GAINS_150_30,
    GAINS_190_25,
    Q50,
    SMALL,
    heavy,
    painting_spec,
    painting_variant,
)

from rcopt import certificate as cert
from rcopt.cli import main
from rcopt.errors import InputError, OutputExistsError
from rcopt.problem import load_problem, resolve_task

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "docs" / "metrics.schema.json").read_text())
#: docs/metrics.schema.json's ``$defs/certificate``: the schema of certificate.json.
CERTIFICATE_SCHEMA = {
    "$schema": SCHEMA["$schema"],
    "$defs": SCHEMA["$defs"],
    "$ref": "#/$defs/certificate",
}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: A three-link arm with a joint-space reference: everything but the certificate accepts it.
THREE_LINK = """
[task]
name = "three_link"
description = "A three-link arm, which the configuration cover does not handle"

[robot]
masses = [5.0, 3.0, 1.0]
lengths = [1.0, 1.0, 0.5]

[joint_path]
waypoints_rad = [[0.0, 0.0, 0.0], [0.5, -0.5, 0.2]]
segment_durations_s = [1.0]

[controller]
Kp = 100.0
Kd = 20.0

[observer]
form = "A"
gain = 40.0

[ilc]
kp = 100.0
kd = 20.0
"""


@functools.lru_cache(maxsize=1)
def _painting_report() -> cert.StabilityReport:
    return cert.certify_problem(load_problem(resolve_task("painting")))


def _docs_recheck():
    text = (ROOT / "docs" / "stability.md").read_text()
    block = re.search(r"```python\n(import json\n.*?def recheck.*?)```", text, re.S)
    assert block, "docs/stability.md lost its re-check script"
    namespace: dict = {}
    exec(block.group(1), namespace)  # noqa: S102 - our own documentation
    return namespace["recheck"]


def _no_phrase_twice(line: str) -> None:
    """No run of three or more words appears twice in ``line`` ("ILC: not convergent: ILC: ...")."""
    words = re.findall(r"[A-Za-z]+", line)
    seen: set[tuple[str, ...]] = set()
    for k in range(len(words) - 2):
        tri = tuple(w.lower() for w in words[k : k + 3])
        assert tri not in seen, f"{' '.join(tri)!r} repeats in: {line}"
        seen.add(tri)


# ----------------------------------------------------------------------------------------------
# The certificate of a problem file
# ----------------------------------------------------------------------------------------------


def test_theta_range_from_the_problem_limits():
    spec = load_problem(resolve_task("painting"))
    assert cert._theta_range(spec) is None  # no position limits: all of [-pi, pi]
    limits = dataclasses.replace(
        spec.design.limits, position_min_rad=(-3.0, 0.1), position_max_rad=(3.0, 2.5)
    )
    inside = dataclasses.replace(spec, design=dataclasses.replace(spec.design, limits=limits))
    assert cert._theta_range(inside) == (0.1, 2.5)
    limits = dataclasses.replace(limits, position_max_rad=(3.0, 5.0))  # beyond pi: all of it
    beyond = dataclasses.replace(spec, design=dataclasses.replace(spec.design, limits=limits))
    assert cert._theta_range(beyond) is None


def test_theta_range_covers_a_joint_path_outside_the_limits(tmp_path):
    """A joint-space reference is not held within [design.limits]: the cover includes it."""
    text = (ROOT / "benchmarks" / "ilc_reference.toml").read_text()
    text += "\n[design.limits]\nposition_min_rad = [-3.0, 0.5]\nposition_max_rad = [3.0, 1.0]\n"
    path = tmp_path / "jp.toml"
    path.write_text(text)
    lo, hi = cert._theta_range(load_problem(path))
    assert lo <= -0.8 and hi >= 1.0  # the reference's theta2 runs from 0 to -0.8


def test_a_three_link_arm_is_refused_by_the_api_and_by_rcopt_verify(tmp_path, capsys):
    path = tmp_path / "three_link.toml"
    path.write_text(THREE_LINK)
    spec = load_problem(path)  # a valid problem file ...
    assert spec.n_joints == 3
    with pytest.raises(InputError) as err:  # ... that the certificate does not cover
        cert.certify_problem(spec)
    message = str(err.value)
    assert message.startswith(f"{path}: [robot] has 3 joints; expected 2")
    assert "rcopt.ilc_convergence.ilc_convergence" in message  # where to go instead
    capsys.readouterr()
    assert main(["verify", "--task", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "[robot] has 3 joints; expected 2" in captured.err
    assert len(captured.err.strip().splitlines()) == 1 and "Traceback" not in captured.err


def test_torque_limit_carries_the_saturation_caveat_and_verify_settings_are_used(
    tmp_path, capsys
):
    """A torque limit: the summary, certificate.json and stability.md say that the certificate
    covers the unsaturated loop only; without one there is no caveat. [verify] reaches the LMIs."""
    text = (ROOT / "benchmarks" / "ilc_reference.toml").read_text()
    # the reference needs about 110 N m on joint 1 (gravity of the outstretched arm)
    text = text.replace("[controller]\n", "[controller]\ntorque_limit = [100.0, 60.0]\n")
    text += "\n[verify]\ngrid_step_deg = 10.0\nmax_condition = 1000.0\ngain_margin = 1e-6\n"
    path = tmp_path / "limited.toml"
    path.write_text(text)
    out = tmp_path / "v"
    code = main(["verify", "--task", str(path), "--out", str(out)])
    assert code in (0, 1)
    stdout = capsys.readouterr().out
    caveat_lines = [line for line in stdout.splitlines() if line.strip().startswith("caveat:")]
    assert len(caveat_lines) == 1 and cert.SATURATION_CAVEAT in caveat_lines[0]
    assert "[controller].torque_limit = [100.0, 60.0] N m is reached" in caveat_lines[0]
    data = json.loads((out / "certificate.json").read_text())
    assert len(data["caveats"]) == 1 and cert.SATURATION_CAVEAT in data["caveats"][0]
    assert data["scope"] == cert.PLANT_SCOPE and data["scope_key"] == "plant"
    assert data["saturation"]["reaches_limit"] is True
    md = (out / "stability.md").read_text()
    assert f"Caveat: {data['caveats'][0]}." in md
    jsonschema.validate(data, CERTIFICATE_SCHEMA)
    # [verify] is what the LMIs used: a 10-degree grid over [-pi, pi], the margins, the cap
    lmi = data["settings"]["lmi"]
    assert (lmi["grid_step_deg"], lmi["max_condition"], lmi["gain_margin"]) == (10.0, 1e3, 1e-6)
    assert lmi["decay_margin"] == 1e-6  # not set: the default
    assert len(data["configuration"]["grid_rad"]) == 37
    assert data["gain_block"]["solve_margin"] == 1e-6
    assert data["decay"]["stats"]["max_condition"] == 1e3
    # the same problem without the limit has no caveat
    spec = load_problem(path)
    free = dataclasses.replace(
        spec, controller=dataclasses.replace(spec.controller, torque_limit=None)
    )
    assert cert._caveats(free, cert._saturation(free)) == ()
    assert cert._caveats(spec, cert._saturation(spec)) == tuple(data["caveats"])
    # a limit the design does not reach: no caveat, but the comparison is reported
    high = dataclasses.replace(
        spec, controller=dataclasses.replace(spec.controller, torque_limit=(250.0, 60.0))
    )
    sat = cert._saturation(high)
    assert sat["reaches_limit"] is False and 0.3 < float(np.max(sat["ratio"])) < 1.0
    assert cert._caveats(high, sat) == ()
    assert "stays below the limit" in sat["text"]


def test_verify_section_errors_name_the_key(tmp_path, capsys):
    text = (ROOT / "benchmarks" / "ilc_reference.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n[verify]\nmax_condition = 0.5\n")
    assert main(["verify", "--task", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: [verify].max_condition = 0.5; expected a number >= 1" in err
    path.write_text(text + "\n[verify]\ngrid_step = 1.0\n")  # a typo
    assert main(["check", "--task", str(path)]) == 2
    assert "[verify].grid_step = 1.0; expected a known key of [verify]" in capsys.readouterr().err
    path.write_text(text + "\n[verify]\ndecay_margin = -1e-6\n")
    assert main(["check", "--task", str(path)]) == 2
    assert "[verify].decay_margin = -1e-06; expected a positive number" in capsys.readouterr().err


def test_summary_has_every_joint_scope_and_no_repeated_phrase():
    report = _painting_report()
    text = report.summary()
    lines = text.splitlines()
    assert lines[0] == f"stability of painting ({cert.PLANT_SCOPE}):"
    for k in (1, 2):
        (row,) = [line for line in lines if f"ILC (scaled), joint {k} " in line]
        assert "||Q(I - S H)||_2 = 0.9900 < 1: monotonic convergence in l2" in row
    # the verdict names its scope; every part covers the plant of the file
    assert lines[-1] == report.verdict_line()
    assert lines[-1] == f"CERTIFIED for {cert.PLANT_SCOPE}"
    assert dict(report.coverage)["gain LMI"] == f"plant of the file ({cert.PLANT_GAIN_INPUTS})"
    assert dict(report.coverage)["learning law"].startswith("plant of the file (proven")
    assert all(line.startswith("stability") or "CERTIFIED" not in line for line in lines[:-1])
    for line in lines:
        _no_phrase_twice(line)


# ----------------------------------------------------------------------------------------------
# certificate.json, stability.md, the figure and the folder
# ----------------------------------------------------------------------------------------------


def test_painting_report_and_certificate_recheck_with_numpy_alone(tmp_path):
    report = _painting_report()
    assert report.certified, report.reasons
    assert report.caveats == () and report.scope == cert.PLANT_SCOPE
    assert report.plant_ilc.certified and report.plant_decay.certified
    assert report.ilc.verdict == "monotonic" and report.ilc.n_samples == 6000
    assert report.ilc.joints[0].rho == pytest.approx(0.980, abs=1e-3)
    out = cert.write_verification(report, tmp_path / "v")
    assert sorted(p.name for p in out.iterdir()) == [
        ".rcopt-output",
        "certificate.json",
        "ilc_condition.png",
        "stability.md",
    ]
    data = json.loads((out / "certificate.json").read_text())
    jsonschema.validate(data, CERTIFICATE_SCHEMA)
    assert data["certified"] and data["gain_block"]["gamma"] == pytest.approx(0.02501, abs=1e-5)
    assert [j["joint"] for j in data["ilc"]["joints"]] == [1, 2]  # as rcopt verify prints them
    assert data["configuration"]["joint"] == 2  # M depends on theta2
    recheck = _docs_recheck()
    assert recheck(out / "certificate.json") == []
    # tamper: a smaller gamma than the P supports, and a decay rate that is too fast
    data["gain_block"]["gamma"] *= 0.8
    data["decay"]["alpha_per_s"] *= 1.5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    failures = recheck(bad)
    assert any("gain_block" in f for f in failures) and any("decay" in f for f in failures)
    # the file carries the parameters it was computed for: M(q) is rebuilt from them, so a
    # changed link mass of the robot (with the matrices left as they were) is caught, and so is
    # a plant that is not the one the plant decay LMI was solved for, or a too fast plant decay
    good = json.loads((out / "certificate.json").read_text())
    assert good["parameters"]["robot"]["masses_kg"] == [5.0, 3.0]
    assert good["parameters"]["plant"]["masses_kg"] == [5.0, 3.3]
    for change, needle in (
        (lambda d: d["parameters"]["robot"]["masses_kg"].__setitem__(1, 3.1), "M0, M1"),
        (lambda d: d["parameters"]["plant"]["masses_kg"].__setitem__(1, 4.5), "plant decay"),
        (lambda d: d["plant"]["decay"].__setitem__("alpha_per_s", 2.5 * 4.46), "plant decay"),
    ):
        data = json.loads((out / "certificate.json").read_text())
        change(data)
        bad.write_text(json.dumps(data))
        failures = recheck(bad)
        assert failures and needle in failures[0], failures
    assert "CERTIFIED" in (out / "stability.md").read_text()


def test_a_skipped_rho_is_null_with_its_reason_in_json_markdown_and_summary(tmp_path):
    """With a Q-filter and norm < 1 rho is not computed (it cannot change the verdict):
    certificate.json has rho = null and the reason, stability.md and the summary say so."""
    qf = {"Delta_s = 0.001": "Delta_s = 0.001\nq_filter_cutoff_hz = 20.0"}
    path = painting_variant(tmp_path, qf)
    report = cert.certify_problem(load_problem(path))
    data = cert.certificate_dict(report)
    jsonschema.validate(data, CERTIFICATE_SCHEMA)
    for j in data["ilc"]["joints"]:
        assert j["rho"] is None and j["rho_method"] == "not computed"
        assert "decides the verdict" in j["rho_reason"] and j["verdict"] == "monotonic"
    hi = report.ilc.joints[0].norm_upper_bound  # the proven bound, not the Lanczos value
    assert report.ilc.joints[0].norm == pytest.approx(0.8594, abs=1e-4) and hi < 1.0
    row = f"| 1 | - | not computed: ||Q(I - S H)||_2 <= {hi:.4f} < 1"
    assert row in cert.render_markdown(report)
    assert "rho = -" not in report.summary() and "rho = None" not in report.summary()
    painting = cert.certificate_dict(_painting_report())
    assert all(j["rho_reason"] == "" for j in painting["ilc"]["joints"])  # computed (exact)


def test_the_figure_is_png_bytes_and_the_writer_writes_exactly_them(tmp_path):
    report = _painting_report()
    png = cert.plot_ilc_condition(report.ilc)
    assert isinstance(png, bytes) and png.startswith(PNG_SIGNATURE)
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (width, height) == (700, 400)
    files = cert.verification_files(report)
    assert set(files) == {"certificate.json", "stability.md", "ilc_condition.png"}
    out = cert.write_verification(report, tmp_path / "v")
    for name, content in files.items():
        written = (out / name).read_bytes()
        if name == "certificate.json":  # the timings are the same object: the same text
            assert json.loads(written) == json.loads(content)
        else:
            assert written == content, name
    assert (out / "ilc_condition.png").read_bytes() == png


def test_non_finite_numbers_are_null_and_the_dict_is_strict_json():
    report = _painting_report()
    decay = dataclasses.replace(report.decay, stats={**report.decay.stats, "x": float("nan")})
    ver = dataclasses.replace(report.gain_block.verification, P_condition=float("inf"))
    odd = dataclasses.replace(
        report,
        decay=decay,
        gain_block=dataclasses.replace(report.gain_block, verification=ver),
    )
    d = cert.certificate_dict(odd)
    assert d["decay"]["stats"]["x"] is None
    assert d["gain_block"]["verification"]["P_condition"] is None
    json.dumps(d, allow_nan=False)  # raises on NaN or infinity
    jsonschema.validate(d, CERTIFICATE_SCHEMA)


def test_write_verification_is_atomic_and_protects_existing_output(tmp_path, monkeypatch):
    report = _painting_report()
    out = tmp_path / "v"
    out.mkdir()
    (out / "keep.txt").write_text("previous run")
    with pytest.raises(OutputExistsError, match="not empty"):
        cert.write_verification(report, out)
    (out / ".rcopt-output").write_text("")  # force replaces only a folder rcopt wrote

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(cert, "certificate_dict", boom)
    with pytest.raises(RuntimeError):
        cert.write_verification(report, out, force=True)
    assert (out / "keep.txt").read_text() == "previous run"  # untouched
    assert [p.name for p in tmp_path.iterdir()] == ["v"]  # no temporary left behind
    monkeypatch.undo()
    cert.write_verification(report, out, force=True)
    assert not (out / "keep.txt").exists() and (out / "certificate.json").exists()


def test_cli_verify_exit_codes(tmp_path, capsys, monkeypatch):
    painting = _painting_report()  # before the patch (it calls certify_problem)
    monkeypatch.setattr(cert, "certify_problem", lambda spec, **kw: painting)
    out = tmp_path / "v"
    assert main(["verify", "--task", "painting", "--out", str(out)]) == 0
    assert (out / "certificate.json").exists()
    stdout = capsys.readouterr().out
    assert "CERTIFIED" in stdout
    assert "ILC (scaled), joint 1" in stdout and "ILC (scaled), joint 2" in stdout
    assert main(["verify", "--task", "painting", "--out", str(out)]) == 2  # exists
    assert "--force" in capsys.readouterr().err
    assert main(["verify", "--task", "painting", "--out", str(out), "--force"]) == 0
    assert main(["verify", "--task", "no_such_task"]) == 2
    monkeypatch.undo()
    capsys.readouterr()
    # the observer switched off: certified with tau_d as the input (issue 13 item 5; it was
    # refused with "tau_tilde = tau_d is an integrator", which does not hold for the loop)
    text = (ROOT / "rcopt" / "problems" / "painting.toml").read_text()
    text = text.replace('[observer]\nform = "A"', '[observer]\nenabled = false\nform = "A"')
    assert "enabled = false" in text
    path = tmp_path / "no_observer.toml"
    path.write_text(text)
    nominal_out = tmp_path / "nominal"
    assert main(["verify", "--task", str(path), "--scope", "nominal", "--out",
                 str(nominal_out)]) == 0
    stdout = capsys.readouterr().out
    data = json.loads((nominal_out / "certificate.json").read_text())
    jsonschema.validate(data, CERTIFICATE_SCHEMA)
    assert data["scope_key"] == "nominal" and data["plant"] is None
    assert data["verdict"] == f"CERTIFIED for {cert.NOMINAL_SCOPE}"
    assert len(data["decay"]["P"]) == 4  # x = [e; edot] without observer
    assert _docs_recheck()(nominal_out / "certificate.json") == []  # the docs' script knows it
    assert "gamma = 0.05025 (from M^-1 tau_d)" in stdout and "is an integrator" not in stdout
    assert stdout.splitlines()[-2] == f"CERTIFIED for {cert.NOMINAL_SCOPE}"  # then "wrote"
    # a real run that is refused: learning gains that diverge on the plant of the file -> 1
    text = text.replace("kp = [100.0, 100.0]", "kp = [300.0, 300.0]")
    path.write_text(text)
    assert main(["verify", "--task", str(path)]) == 1
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith(f"NOT CERTIFIED for {cert.PLANT_SCOPE}")


# ----------------------------------------------------------------------------------------------
# One serialiser: certificate.json is metrics.json's stability section
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def troubled(tmp_path_factory):
    """A cheap design that is not certified for three reasons at once: the observer is off (the
    LMIs fail, with non-finite numbers in the certificate), the learning law does not converge
    (Delta = 5 samples) and the joints have different learning gains (two ILC reasons)."""
    from rcopt.pipeline import design
    from rcopt.report import write_report

    replacements = {
        **SMALL,
        '[observer]\nform = "A"': '[observer]\nenabled = false\nform = "A"',
        "Delta_s = 0.001": "Delta_s = 0.005",
        "kp = [100.0, 100.0]": "kp = [100.0, 60.0]",
    }
    spec = load_problem(painting_variant(tmp_path_factory.mktemp("spec"), replacements))
    result = design(spec, methods=["rational"], iterations=2, codegen=False)
    return result, write_report(result, tmp_path_factory.mktemp("rep") / "report")


def test_certificate_json_is_metrics_json_stability_section(troubled):
    result, folder = troubled
    certificate = json.loads((folder / "stability" / "certificate.json").read_text())
    metrics = json.loads((folder / "metrics.json").read_text())
    stability = dict(metrics["stability"])
    assert stability.pop("certificate") == "stability/certificate.json"
    assert stability == certificate  # the same numbers, joint numbers and nulls
    jsonschema.validate(certificate, CERTIFICATE_SCHEMA)
    jsonschema.validate(metrics, SCHEMA)
    assert [j["joint"] for j in certificate["ilc"]["joints"]] == [1, 2]
    # the observer is off: the loop is certified with tau_d as the input (issue 13 item 5)
    assert certificate["error_system"]["observer_form"] == "none"
    assert certificate["decay"]["certified"] and certificate["decay"]["alpha_per_s"] > 9.0
    assert certificate["gain_full"]["certified"] and len(certificate["decay"]["P"]) == 4
    for name in ("certificate.json", "metrics.json"):
        text = (folder / ("stability/" + name if name == "certificate.json" else name)).read_text()
        assert not re.search(r"\b(NaN|-?Infinity)\b|\"-?inf\"|\"nan\"", text), name


def test_reasons_name_each_joint_once_and_verdicts_do_not_repeat(troubled, capsys, monkeypatch):
    result, folder = troubled
    report = result.stability
    assert not report.certified
    # the plant analysis does not cover different gains on the joints: it says so, and the
    # nominal lifted analysis gives one line per joint, marked as the nominal model's
    plant = [r for r in report.reasons if r.startswith("learning law for the plant")]
    assert len(plant) == 1 and "not analysed" in plant[0] and "differs between joints" in plant[0]
    ilc_reasons = [r for r in report.reasons if r.startswith("learning law, joint")]
    assert len(ilc_reasons) == 2  # different gains: one line per joint
    assert ilc_reasons[0].startswith("learning law, joint 1 [nominal model]: rho = ")
    assert ilc_reasons[1].startswith("learning law, joint 2 [nominal model]: rho = ")
    assert all("the iteration does not converge" in r for r in ilc_reasons)
    for r in report.reasons:
        _no_phrase_twice(r)
    # rcopt verify prints every joint, each once
    monkeypatch.setattr(cert, "certify_problem", lambda spec, **kw: report)
    assert main(["verify", "--task", "painting"]) == 1
    stdout = capsys.readouterr().out
    for k in (1, 2):
        assert len(re.findall(rf"ILC \(scaled\), joint {k} \[nominal\] +rho = ", stdout)) == 1
    for line in stdout.splitlines():
        _no_phrase_twice(line)
    for line in (folder / "stability" / "stability.md").read_text().splitlines():
        _no_phrase_twice(line)
    # the report's verdict names the ILC verdict once ("ILC not convergent: ILC: not
    # convergent: ..." before); its LMI reasons may share words, having one cause
    md = (folder / "report.md").read_text()
    verdicts = [line for line in md.splitlines() if "NOT CERTIFIED" in line]
    assert verdicts
    for line in verdicts:
        assert line.count("not convergent") == 1 and line.count("ILC") == 1, line


def test_docstring_examples_run():
    import doctest

    result = doctest.testmod(cert, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 2 and result.failed == 0


# ----------------------------------------------------------------------------------------------
# Scopes against the simulator: the audit's table through rcopt verify (issue 13 item 7)
# ----------------------------------------------------------------------------------------------

NO_OBSERVER = {'[observer]\nform = "A"': '[observer]\nenabled = false\nform = "A"'}



def _uncertainty(e: float) -> dict[str, str]:
    return {"[simulation]": (
        f"[uncertainty]\nmass_scale_min = {1 - e!r}\nmass_scale_max = {1 + e!r}\n"
        f"inertia_scale_min = {1 - e!r}\ninertia_scale_max = {1 + e!r}\n\n[simulation]")}


def _variant(tmp_path, *reps, name="v.toml"):
    merged: dict[str, str] = {}
    for r in reps:
        merged.update(r)
    return painting_variant(tmp_path, merged, name)


@pytest.mark.parametrize(("case", "reps", "code"), [
    # the audit's table: certified for the nominal model, diverging in simulation
    ("c2: 150/30, plant x1.3", (GAINS_150_30, heavy(1.3)), 1),
    ("c13: 150/30, plant x1.15", (GAINS_150_30, heavy(1.15)), 1),
    ("q4: 150/30 + Q 50 Hz, plant x1.3", (GAINS_150_30, heavy(1.3), Q50), 1),
    ("c3: shipped gains, plant x1.4", (heavy(1.4),), 1),
    # measured conservatism: these converge over 600 trials on the shipped plant, but their
    # plant symbol peaks at 1.0169 and 1.0101: not monotone, so not certified (docs/stability.md)
    ("100/35, shipped plant", (GAINS_100_35,), 1),
    ("190/25, shipped plant", (GAINS_190_25,), 1),
])
def test_audit_cases_are_refused_by_rcopt_verify_for_the_plant(tmp_path, capsys, case, reps, code):
    path = _variant(tmp_path, *reps)
    if case.startswith("c2"):  # the table's "certified": the nominal scope passes, as before
        assert main(["verify", "--task", str(path), "--scope", "nominal"]) == 0, case
        capsys.readouterr()
    assert main(["verify", "--task", str(path)]) == code, case  # default scope: the plant
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1].startswith(f"NOT CERTIFIED for {cert.PLANT_SCOPE}")
    (row,) = [line for line in lines if line.lstrip().startswith("ILC, mismatched")]
    assert "not certified" in row and "grows by about" in row and "(plant of the file," in row


def test_observer_gain_past_the_integrator_limit_is_refused_by_rcopt_verify(tmp_path, capsys):
    path = _variant(tmp_path, {"gain = [40.0, 40.0]": "gain = [3000.0, 3000.0]"})
    assert main(["verify", "--task", str(path)]) == 2
    err = capsys.readouterr().err
    assert "[observer].gain" in err and "2.785" in err


def test_uncertainty_set_scope(capsys):
    """--scope set needs [uncertainty]: exit 2 naming the section."""
    assert main(["verify", "--task", "painting", "--scope", "set"]) == 2
    err = capsys.readouterr().err
    assert "no [uncertainty] section" in err and "--scope plant" in err


@pytest.mark.slow
def test_uncertainty_set_scope_decides_the_decay_lmi_over_the_set(tmp_path, capsys):
    """--scope set: the learning law, the decay LMI (rcopt.set_lmi's exact polytope of W) and
    the gain LMI over [uncertainty] all hold for +-10 % masses and inertias, so the verdict is
    CERTIFIED for the set; a set beyond the learning law's robustness margin is refused.

    The refused set is the nominal plant up to 30 % heavier masses and inertias (it was
    +-30 %: over 15 min on a quiet machine, nearly all of it the decay LMI splitting the
    light side of the box, rho up to 1.43, into sub-boxes; the learning law refuses the heavy
    side, rho = 1 / 1.3 .. 0.81, in either set, and the decay LMI of this one needs no split)."""
    small = cert.certify_problem(load_problem(_variant(tmp_path, _uncertainty(0.1), name="s.toml")),
                                 scope="set")
    assert small.certified, small.reasons
    assert small.scope == cert.SET_SCOPE
    assert small.plant_ilc.scope == "uncertainty set" and small.plant_ilc.certified
    assert small.set_decay is not None and small.set_decay.certified
    assert small.set_decay.sampled_max_eig < 0
    assert small.set_gain is not None and small.set_gain.certified
    assert small.set_gain.sampled_max_eig < 0 and small.set_gain.gain.scope == "uncertainty set"
    assert small.verdict_line().startswith(f"CERTIFIED for {cert.SET_SCOPE}")
    assert "only for the plant of the file" not in small.verdict_line()
    d = cert.certificate_dict(small)
    assert d["scope_key"] == "set" and d["parameters"]["uncertainty"]["mass_scale_max"] == [1.1,
                                                                                           1.1]
    assert d["plant"]["set_decay"]["certified"] is True
    assert d["plant"]["set_gain"]["certified"] is True
    jsonschema.validate(d, CERTIFICATE_SCHEMA)
    # a set beyond the robustness margin of the shipped design (about 22 %) is refused, by
    # the learning law over the set: its heavy plants' error band near 50 rad/s grows
    heavy_side = {"[simulation]": (
        "[uncertainty]\nmass_scale_min = 1.0\nmass_scale_max = 1.3\n"
        "inertia_scale_min = 1.0\ninertia_scale_max = 1.3\n\n[simulation]")}
    path = _variant(tmp_path, heavy_side, name="l.toml")
    assert main(["verify", "--task", str(path), "--scope", "set"]) == 1
    out = capsys.readouterr().out
    assert out.splitlines()[-1].startswith(f"NOT CERTIFIED for {cert.SET_SCOPE}")
    (row,) = [line for line in out.splitlines() if line.lstrip().startswith("ILC, mismatched")]
    assert "not certified" in row and "(uncertainty set," in row
    assert "grows by about" in row and "rho = 0.7" in row  # the heavy side, rho near 1 / 1.3


def _rms(spec, iterations):
    from rcopt.errors import DivergenceError
    from rcopt.simulation import simulate

    try:
        return simulate(spec, iterations=iterations, progress=False).rms_rad
    except DivergenceError as err:
        return err.result.rms_rad


@pytest.mark.parametrize("reps", [(), (NO_OBSERVER,)], ids=["shipped", "observer off"])
def test_certified_for_the_plant_and_the_simulated_error_never_grows(tmp_path, reps):
    """Short version of the slow test: certified for the plant, the RMS error falls at every
    one of 25 trials (monotone learning)."""
    spec = load_problem(_variant(tmp_path, *reps))
    report = cert.certify_problem(spec)
    assert report.certified, report.reasons
    rms = _rms(spec, 25)
    assert np.all(rms[1:] < rms[:-1]) and rms[-1] < 0.05 * rms[0]


@pytest.mark.slow
@pytest.mark.parametrize(("reps", "certified"), [
    ((), True),
    ((NO_OBSERVER,), True),
    ((heavy(1.4),), False),
    ((GAINS_150_30, heavy(1.15)), False),
    ((GAINS_150_30, heavy(1.3)), False),
])
def test_several_hundred_trials_agree_with_the_plant_certificate(tmp_path, reps, certified):
    """Certified for the plant: the RMS error never grows over 400 trials. Refused: it grows."""
    spec = load_problem(_variant(tmp_path, *reps))
    assert cert.certify_problem(spec).certified is certified
    rms = _rms(spec, 400)
    grows = bool(np.any(rms[1:] > rms[:-1] * (1 + 1e-3)))
    assert grows is not certified


@pytest.mark.slow
def test_robustness_margins_reach_the_certificate_and_the_report_rows():
    """rcopt design (and verify --robustness): the largest uniform mass/inertia error and payload
    with monotone learning, in certificate.json, stability.md and the report's rows."""
    report = cert.certify_problem(load_problem(resolve_task("painting")), robustness=True)
    rb = report.robustness
    assert 0.2 < rb.uniform_scale_error.certified_at < rb.uniform_scale_error.refused_at < 0.25
    assert 0.9 < rb.payload_kg.certified_at < 1.1
    d = cert.certificate_dict(report)
    e = rb.uniform_scale_error.certified_at
    assert d["robustness"]["uniform_scale_error"]["certified_at"] == e
    jsonschema.validate(d, CERTIFICATE_SCHEMA)
    assert "Robustness (monotone learning, proven)" in cert.render_markdown(report)
    (row,) = [r for r in report.plant_rows() if r[0] == "robustness of learning"]
    assert f"{100 * rb.uniform_scale_error.certified_at:.1f} %" in row[2]


def test_design_skips_the_lifted_margins_and_says_so(tmp_path):
    """rcopt design's certificate (robustness_lifted=False) gives no margins for a delta >= 2
    design, whose sizes can need the lifted bound (minutes), and says why in its rows,
    summary and certificate.json; rcopt verify --robustness (the default True) computes them."""
    spec = painting_spec(tmp_path, {"Delta_s = 0.001": "Delta_s = 0.002"})
    skipped = cert.certify_problem(spec, robustness=True, robustness_lifted=False)
    assert skipped.robustness is None
    why = skipped.margins["robustness_not_computed"]
    assert "rcopt verify --robustness" in why
    (row,) = [r for r in skipped.plant_rows() if r[0] == "robustness of learning"]
    assert row[3] == why and why in skipped.summary()
    d = cert.certificate_dict(skipped)
    assert d["margins"]["robustness_not_computed"] == why
    jsonschema.validate(d, CERTIFICATE_SCHEMA)
    full = cert.certify_problem(spec, robustness=True)
    assert full.robustness is not None and "robustness_not_computed" not in full.margins


# --------------------------------------------------------------------------------------------
# Speed without a change of number (issue 14): threads, parts computed ahead, the quick
# reference, the figure drawn while the LMIs are solved
# --------------------------------------------------------------------------------------------


def _without_times(report: cert.StabilityReport) -> str:
    """certificate.json of ``report`` without its wall times (every number else, as text)."""

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items()
                    if k not in ("timings_s", "solve_time_s", "elapsed_s")}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return json.dumps(strip(cert.certificate_dict(report)), sort_keys=True)


@pytest.fixture
def solves(monkeypatch):
    """Count Clarabel's solves (the SDP solution cache off)."""
    from rcopt import stability

    monkeypatch.setenv("RCOPT_SDP_CACHE", "0")
    calls = []
    real = stability._clarabel_solve

    def counted(*args):
        calls.append(args[4])  # the cone sizes
        return real(*args)

    monkeypatch.setattr(stability, "_clarabel_solve", counted)
    return calls


def test_threads_and_parts_prepared_ahead_give_the_same_certificate(
        monkeypatch, solves, tmp_path):
    spec = load_problem(resolve_task("painting"))
    threaded = cert.certify_problem(spec, scope="nominal")
    n_solves = len(solves)
    assert n_solves == threaded.decay.stats["n_solves"] + 2
    monkeypatch.setattr(cert, "MAX_THREADS", 1)  # one after the other, as before
    serial = cert.certify_problem(spec, scope="nominal")
    assert _without_times(threaded) == _without_times(serial)
    # parts computed ahead (rcopt design's background process) are taken, once, bit for bit
    monkeypatch.setattr(cert, "MAX_THREADS", 4)
    cert.prepare_certificate(spec, scope="nominal")
    assert len(cert._PREPARED) == 3 and len(solves) == 3 * n_solves
    prepared = cert.certify_problem(spec, scope="nominal")
    assert len(solves) == 3 * n_solves and not cert._PREPARED
    assert _without_times(prepared) == _without_times(serial)
    # the timings say so: the parts' own times, and their sum as computed before
    assert "prepared" not in serial.timings_s
    assert prepared.timings_s["prepared"] == pytest.approx(sum(
        prepared.timings_s[k] for k in ("decay_lmi", "gain_lmi_full", "gain_lmi_block")))
    # another problem's parts are not taken; the next prepare drops those not taken
    other = {"Kd = [20.0, 20.0]       # 1/s": "Kd = [21.0, 21.0]"}  # other nominal LMIs
    cert.prepare_certificate(painting_spec(tmp_path, other), scope="nominal")
    assert len(cert._PREPARED) == 3
    before = len(solves)
    again = cert.certify_problem(spec, scope="nominal")
    assert len(solves) == before + n_solves and len(cert._PREPARED) == 3
    assert _without_times(again) == _without_times(serial)
    cert._PREPARED.clear()


def test_an_error_in_a_threaded_part_is_raised(monkeypatch):
    from rcopt import stability

    def broken(*args, **kwargs):
        raise InputError("broken decay LMI")

    monkeypatch.setattr(cert, "certify_decay", broken)
    spec = load_problem(resolve_task("painting"))
    with pytest.raises(InputError, match="broken decay LMI"):
        cert.certify_problem(spec, scope="nominal")
    assert stability.certify_decay is not broken


def test_quick_reference_is_design_reference_without_the_nlp_bit_for_bit():
    from rcopt.trajectory import design_reference, reference_for

    spec = load_problem(resolve_task("painting"))
    t = np.linspace(0.0, spec.duration_s, 1201)
    for method in spec.trajectory.methods:
        quick = reference_for(spec, method)
        full = design_reference(spec, method, placement=spec.trajectory.placement,
                                solve=False).trajectory
        for nu in (0, 1, 2):
            np.testing.assert_array_equal(np.asarray(quick(t, nu)), np.asarray(full(t, nu)))


def test_figure_drawn_beside_the_lmis_is_the_one_written(monkeypatch, tmp_path):
    spec = load_problem(resolve_task("painting"))
    report = cert.certify_problem(spec, scope="nominal", figure=True)
    assert report.figure is not None and report.figure[0] is report.ilc
    png = cert.plot_ilc_condition(report.ilc)
    assert report.figure[1] == png

    def not_again(ilc):
        raise AssertionError("the figure was drawn again")

    monkeypatch.setattr(cert, "plot_ilc_condition", not_again)
    cert.write_verification(report, tmp_path / "v")
    assert (tmp_path / "v" / cert.FIGURE).read_bytes() == png
    # a report whose ilc was replaced does not carry the old figure into the folder
    other = dataclasses.replace(report, ilc=dataclasses.replace(report.ilc))
    with pytest.raises(AssertionError, match="drawn again"):
        cert.verification_files(other)
