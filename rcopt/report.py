"""The design report: metrics.json, reference CSVs, PNG figures, report.md and report.html.

:func:`write_report` turns the outcome of :func:`rcopt.pipeline.design` into one folder::

    report.html            self-contained: every figure embedded as a base64 PNG data URI
    report.md              the same content, linking the PNG files
    metrics.json           every number, in the layout of docs/metrics.schema.json
    reference_<method>.csv t, q, dq, ddq per joint at the simulation's sample times
    references.png         joint references, the three parts shaded
    derivatives.png        velocity, acceleration and jerk of each method, with the limits
    task_space.png         the arm drawn stroboscopically along the path, desired path, waypoints
    tracking_error.png     tracking error over time in the first and the last trial
    rms.png                RMS error against trial number (log scale)
    torques.png            applied torques in the last trial, with the limits
    stability/             certificate.json, stability.md, ilc_condition.png (as ``rcopt verify``)
    codegen/               the C package, when it was generated

docs/report.md says how to read it. The folder is built in a temporary folder beside the target
and renamed into place at the end, so it is either complete or absent.

This module sits above :mod:`rcopt.pipeline` and reads its :class:`~rcopt.pipeline.DesignResult`
directly; the verdict sentences and the summary rows come from there (one place for the
terminal, the report and the exit code). The report's content is one list of sections
(:func:`_sections`: headings, paragraphs, the verdict box, tables, figures, lists), which
:func:`_render_markdown` and :func:`_render_html` each turn into their format. The figures are
drawn by :mod:`rcopt.report_figures`.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rcopt._background import start_beside
from rcopt._json import json_ready
from rcopt._output import atomic_output_dir, check_output_dir
from rcopt.box_certificate import BoxCertificate
from rcopt.certificate import StabilityReport, certificate_dict, verification_files
from rcopt.errors import InputError
from rcopt.pipeline import DesignResult, MethodResult
from rcopt.report_figures import FIGURES, RenderedFigure, render_figures
from rcopt.trajectory import ReferenceDesign

if TYPE_CHECKING:  # pragma: no cover
    from rcopt._background import Worker

__all__ = [
    "METRICS_SCHEMA_VERSION",
    "FIGURES",
    "default_report_dir",
    "check_report_out",
    "metrics_dict",
    "reference_table",
    "write_report",
]

#: Version of the metrics.json layout (``"rcopt_report"`` in the file; docs/metrics.schema.json).
METRICS_SCHEMA_VERSION = 1


# --------------------------------------------------------------------------------------------
# Folders
# --------------------------------------------------------------------------------------------


def default_report_dir(
    task: str, *, root: str | Path = "runs", now: datetime | None = None
) -> Path:
    """The default output folder ``runs/<task>-<UTC time>``.

    Parameters
    ----------
    task : str
        The task's name (``[task].name``).
    root : path
        The folder that holds the runs.
    now : datetime, optional
        The time to use (default: now, UTC).

    Examples
    --------
    >>> from datetime import datetime, UTC
    >>> default_report_dir("painting", now=datetime(2026, 12, 13, 9, 17, tzinfo=UTC)).as_posix()
    'runs/painting-20261213T091700Z'
    """
    stamp = (now or datetime.now(UTC)).astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in task) or "design"
    return Path(root) / f"{safe}-{stamp}"


#: The one output-folder check (:func:`rcopt._output.check_output_dir`), under its old name.
check_report_out = check_output_dir


# --------------------------------------------------------------------------------------------
# Numbers
# --------------------------------------------------------------------------------------------



_JERK_FIELDS = (
    "rms_jerk", "peak_jerk", "integrated_squared_jerk", "max_jerk_jump", "max_acceleration_jump",
    "max_velocity_jump", "peak_acceleration",
)


def _objective(obj: Any) -> dict[str, Any] | None:
    if obj is None:
        return None
    return {
        "path_error_m2": obj.path_error,
        "jerk_rad2_s5": obj.jerk,
        "duration_s": obj.duration,
        "total": obj.total,
        "max_waypoint_error_m": obj.max_waypoint_error_m,
        "max_limit_ratio": obj.max_limit_ratio,
    }


def _solver(s: Any) -> dict[str, Any] | None:
    if s is None:
        return None
    return {
        "success": s.success,
        "status": s.status,
        "iterations": s.iterations,
        "wall_s": s.wall_s,
        "initial_objective": s.initial_objective,
    }


def _method_dict(m: MethodResult) -> dict[str, Any]:
    ref, sim, tm = m.reference, m.simulation, m.metrics
    return {
        "placement": ref.placement,
        "verdict": m.verdict,
        "reference_csv": f"reference_{m.method}.csv",
        "design": {
            "solved": ref.solver is not None,
            "knot_times_s": ref.knot_times,
            "objective": _objective(ref.objective),
            "ipopt": _solver(ref.solver),
            **({"not_solved_because": m.reference_note} if m.reference_note else {}),
        },
        "jerk": None if tm is None else {f: getattr(tm, f) for f in _JERK_FIELDS},
        "rms_per_trial": sim.rms_rad,
        "first_rms_rad": m.rms_first_rad,
        "final_rms_rad": m.rms_last_rad,
        "first_rms_percent": sim.rms_percent[0],
        "final_rms_percent": sim.rms_percent[-1],
        "ratio_last_first": m.ratio,
        "rms_falling": m.rms_falling,
        "n_trials": sim.n_trials,
        "diverged_at_trial": m.diverged_at,
        "divergence_message": m.divergence_message,
        "final_peak_error_rad": sim.peak_error_rad[-1],
        "final_rms_torque_Nm": sim.rms_torque_Nm[-1],
        "range_of_motion_rad": sim.range_of_motion_rad,
        "simulation": {
            "backend": sim.backend,
            "learning": sim.learning,
            "sample_time_s": sim.sample_time_s,
            "build_s": sim.build_s,
            "wall_s": sim.wall_s,
            "trial_cover": None if sim.cover_check is None else sim.cover_check.as_dict(),
        },
        "placements": {
            p: {
                "objective": _objective(o.objective),
                "ipopt": _solver(o.solver),
                "error": o.error,
                "wall_s": o.wall_s,
            }
            for p, o in m.placements.items()
        },
        "timings_s": dict(m.timings_s),
    }


def _stability_dict(r: StabilityReport | BoxCertificate | None, note: str = "") -> dict[str, Any]:
    """metrics.json's stability section: certificate.json's content, plus where that file is;
    without a certificate (a file the certificate refuses), ``certified: false`` and the
    reason. A URDF arm's is its joint-box certificate (:meth:`BoxCertificate.as_dict`)."""
    if r is None:
        return {"certified": False, "reasons": [note], "certificate": None}
    if isinstance(r, BoxCertificate):
        return {**r.as_dict(), "certificate": "stability/certificate.json"}
    return {**certificate_dict(r), "certificate": "stability/certificate.json"}


def _verdict_dict(result: DesignResult) -> dict[str, Any]:
    methods = list(result.methods.values())
    best = result.best_method
    return {
        "converged": result.converged,
        "certified": result.certified,
        "best_method": best,
        "best_final_rms_rad": None if best is None else result.methods[best].rms_last_rad,
        "smoothest_method": result.smoothest_method,
        "methods_converged": [m.method for m in methods if m.verdict == "converged"],
        "methods_diverged": [m.method for m in methods if m.verdict == "diverged"],
        "methods_exceeding_limits": result.methods_exceeding_limits,
        "success": result.success,
    }


def metrics_dict(result: DesignResult, *, report_s: float | None = None) -> dict[str, Any]:
    """The content of metrics.json (layout: docs/metrics.schema.json, explained in
    docs/report.md). Non-finite numbers become ``null``.

    Parameters
    ----------
    result : DesignResult
        From :func:`rcopt.pipeline.design`.
    report_s : float, optional
        Time spent writing the report so far, s (recorded as ``timings_s.report``).
    """
    from rcopt import __version__

    spec = result.spec
    cg = result.codegen
    timings = dict(result.timings_s)
    if report_s is not None:
        timings["report"] = report_s
    return json_ready({
        "rcopt_report": METRICS_SCHEMA_VERSION,
        "rcopt_version": __version__,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "started_utc": result.started_utc,
        "task": {
            "name": spec.task.name,
            "description": spec.task.description,
            "source": str(spec.source),
            "n_joints": spec.n_joints,
            "duration_s": spec.duration_s,
            "part_durations_s": None if spec.path is None else list(spec.path.durations_s),
        },
        "settings": {
            "methods": list(result.methods),
            "placement": result.placement,
            "iterations": result.iterations,
            "converged_ratio": result.converged_ratio,
            "codegen": cg is not None,
        },
        "verdict": _verdict_dict(result),
        "methods": {name: _method_dict(m) for name, m in result.methods.items()},
        "stability": _stability_dict(result.stability, result.stability_note),
        "codegen": None if cg is None else {
            "status": cg.status,
            "message": cg.message,
            "method": cg.method,
            "files": sorted(f"codegen/{k}" for k in cg.files),
            "wall_s": cg.wall_s,
        },
        "timings_s": timings,
    })


def reference_table(
    reference: ReferenceDesign, t: np.ndarray
) -> tuple[list[str], np.ndarray]:
    """Column names and values of a reference's CSV: t, then q, dq, ddq of every joint.

    Parameters
    ----------
    reference : ReferenceDesign
    t : numpy.ndarray, shape (m,)
        Sample times, s.

    Returns
    -------
    names : list of str
        ``t_s, q1_rad, ..., dq1_rad_s, ..., ddq1_rad_s2, ...``.
    values : numpy.ndarray, shape (m, 1 + 3 n_joints)
    """
    blocks = [np.asarray(t, dtype=float)[:, None]]
    cols = ["t_s"]
    for nu, (name, unit) in enumerate((("q", "rad"), ("dq", "rad_s"), ("ddq", "rad_s2"))):
        y = np.asarray(reference.trajectory(t, nu), dtype=float)
        y = y.reshape(len(t), -1)
        cols += [f"{name}{j + 1}_{unit}" for j in range(y.shape[1])]
        blocks.append(y)
    return cols, np.hstack(blocks)


# --------------------------------------------------------------------------------------------
# The report's content: one list of sections, rendered to Markdown and to HTML
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Code:
    """Inline code (a file name, a key)."""

    text: str


@dataclass(frozen=True)
class _Link:
    """An inline link to a file of the report folder."""

    text: str
    href: str


#: Inline text: plain strings, code and links, in order.
_Text = tuple[str | _Code | _Link, ...]


@dataclass(frozen=True)
class _Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class _Paragraph:
    text: _Text
    note: bool = False
    """A secondary line (smaller, grey in HTML)."""


@dataclass(frozen=True)
class _Verdict:
    lines: tuple[tuple[bool, str], ...]
    state: str
    """``"good"``, ``"mixed"`` or ``"bad"`` (the box's colour in HTML)."""


@dataclass(frozen=True)
class _Table:
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    verdict_column: int | None = None
    """The column whose first word colours the cell in HTML."""


@dataclass(frozen=True)
class _Figure:
    src: str
    """Path of the PNG in the report folder."""
    alt: str
    caption: str


@dataclass(frozen=True)
class _List:
    items: tuple[_Text, ...]


_Section = _Heading | _Paragraph | _Verdict | _Table | _Figure | _List


def _g(x: Any, spec: str = ".3g") -> str:
    if x is None:
        return "-"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return format(v, spec) if math.isfinite(v) else "-"


_SUMMARY_COLS = (
    "method", "first RMS, rad", "last RMS, rad", "ratio", "RMS jerk, rad/s^3",
    "path error, m^2", "limit ratio", "IPOPT", "IPOPT s", "verdict",
)


def _summary_rows(result: DesignResult) -> tuple[tuple[str, ...], ...]:
    rows = []
    for r in result.summary_rows():
        status = r["ipopt_status"]
        rows.append((
            r["method"],
            _g(r["rms_first_rad"], ".4g"),
            _g(r["rms_last_rad"], ".4g"),
            _g(r["ratio"]),
            _g(r["rms_jerk"], ".4g"),
            _g(r["path_error"]),
            _g(r["max_limit_ratio"]) + ("" if r["limits_met"] else " (exceeds)"),
            "not solved" if status is None else f"{status} ({r['ipopt_iterations']} it.)",
            "-" if r["ipopt_s"] is None else f"{r['ipopt_s']:.2f}",
            r["verdict"] + ("" if r["diverged_at"] is None else f" at trial {r['diverged_at']}"),
        ))
    return tuple(rows)


def _summary_note(result: DesignResult) -> _Text:
    return (
        "RMS errors are over all joints and samples of a trial; ratio = last / first; a method "
        f"has converged when its ratio is at most {result.converged_ratio:g} (",
        _Code("[ilc].converged_ratio"),
        "). RMS jerk: the largest per-joint RMS jerk of the reference. Path error: the design "
        "objective's path term, the importance-weighted mean squared distance of the tool tip "
        "from the timed path over each part, m^2 (- when not evaluated: a reference "
        "interpolated without the design NLP, or given as a joint path). "
        "Limit ratio: the largest |value| / limit of joint velocity, acceleration and nominal "
        "torque (",
        _Code("[design.limits]"),
        ") on the simulation's sample grid; above 1 a limit is exceeded between the design "
        "NLP's sample points (- when not checked).",
    )


_DESIGN_COLS = (
    "method", "placement", "objective", "path error, m^2", "jerk, rad^2/s^5",
    "max waypoint error, m", "IPOPT status", "IPOPT s",
)


def _design_rows(result: DesignResult) -> tuple[tuple[str, ...], ...]:
    rows = []
    for m in result.methods.values():
        ref = m.reference
        o = ref.objective
        for place, po in (m.placements.items() if m.placements else [(ref.placement, None)]):
            obj = o if po is None else po.objective
            sol = ref.solver if po is None else po.solver
            rows.append((
                m.method,
                place + (" (used)" if place == ref.placement and m.placements else ""),
                _g(None if obj is None else obj.total, ".5g"),
                _g(None if obj is None else obj.path_error),
                _g(None if obj is None else obj.jerk),
                _g(None if obj is None else obj.max_waypoint_error_m),
                "-" if sol is None else (po.error if po is not None and po.error else sol.status),
                "-" if sol is None else f"{sol.wall_s:.2f}",
            ))
    return tuple(rows)


_DESIGN_NOTE: _Text = (
    "Objective: the weighted sum of the terms (",
    _Code("[design.weights]"),
    "); jerk: the integrated squared jerk, summed over joints; max waypoint error: the largest "
    "distance of the tool tip from a process waypoint at its time.",
)


def _stability_rows(result: DesignResult) -> tuple[tuple[str, ...], ...]:
    s = result.stability
    if s is None:
        return (("certificate", "no", "-", f"not certified: {result.stability_note}"),)
    if isinstance(s, BoxCertificate):
        return _box_stability_rows(s)
    rows = [
        ("decay rate (full P)", "yes" if s.decay.certified else "no",
         f"alpha = {_g(s.decay.alpha, '.4g')} 1/s", s.decay.reason),
        ("ISS gain, P = blkdiag(P1, P2)", "yes" if s.gain_block.certified else "no",
         f"gamma = {_g(s.gain_block.gamma, '.4g')}", s.gain_block.reason),
        ("ISS gain, full P", "yes" if s.gain_full.certified else "no",
         f"gamma = {_g(s.gain_full.gamma, '.4g')}", s.gain_full.reason),
    ]
    for j in s.ilc.joints:
        rows.append((
            f"ILC joint {j.joint + 1}", "yes" if j.verdict in ("monotonic", "asymptotic") else "no",
            f"rho = {'not computed' if j.rho is None else f'{j.rho:.4f}'}, norm = {j.norm:.4f}",
            j.verdict,
        ))
    if not s.ilc.joints:
        rows.append(("ILC", "no", "-", s.ilc.reason))
    # the plant (or set) parts, robustness, observer, torque limit
    rows += [tuple(r) for r in s.plant_rows()]
    # the learning law that runs, when it is not the PD law: its conditions, its trials' cover
    rows += [tuple(r) for r in s.law_rows()]
    return tuple(rows)


def _box_stability_rows(s: BoxCertificate) -> tuple[tuple[str, ...], ...]:
    """A URDF arm's rows (docs/stability.md §7): the rho range over the joint box, the decay
    LMI of every mode, the learning symbol's bound, and the ISS gains (not covered)."""
    rows: list[tuple[str, ...]] = []
    r, d, le = s.rho, s.decay, s.learning
    if r is not None:
        rows.append((f"rho = eig(M_p^-1 M_n) over {r.box.label.split(' (')[0]}",
                     "yes" if r.proven else "no",
                     f"[{r.rho_min:.4g}, {r.rho_max:.4g}] (attained [{r.attained_min:.4g}, "
                     f"{r.attained_max:.4g}])", f"{r.box.describe()}; {r.reason or r.method}"))
    if d is not None:
        rows.append(("decay rate (every mode)",
                     "yes" if d.certified and (r is None or r.proven) else "no",
                     f"alpha = {_g(d.alpha, '.4g')} 1/s",
                     d.reason or ("" if r is None or r.proven else
                                  "computed over the bound of rho, which is not proven")))
    if le:
        rows.append(("ILC, every mode", "yes" if le.get("certified") else "no",
                     f"bound {le['bound']['upper']:.4g}", f"{le['verdict']}: {le['reason']}"))
    covered = {p for p, _ in s.coverage}
    if "ISS-gain LMIs" in covered:
        rows.append(("ISS gain", "no", "-", dict(s.coverage)["ISS-gain LMIs"]))
    if not rows:
        rows.append(("certificate", "no", "-", "; ".join(s.reasons)))
    return tuple(rows)


def _timing_rows(result: DesignResult, report_s: float) -> tuple[tuple[str, ...], ...]:
    rows = [(k, f"{v:.2f}") for k, v in result.timings_s.items() if k != "total"]
    rows.append(("report", f"{report_s:.2f}"))
    total = result.timings_s.get("total", float("nan")) + report_s
    rows.append(("total (design and report)", f"{total:.2f}"))
    return tuple(rows)


def _timing_note(result: DesignResult, report_s: float) -> _Text:
    """What the timings table's rows add up to against its total, and why (from the numbers:
    a background stage overlaps the others, the figures drawn meanwhile are in no row)."""
    rows = sum(v for k, v in result.timings_s.items() if k != "total") + report_s
    total = result.timings_s.get("total", float("nan")) + report_s
    # the table's own rounding: rows within 0.01 s each count as equal
    slack = 0.01 * (len(result.timings_s) + 1)
    compare = ("more than" if rows > total + slack else
               "less than" if rows < total - slack else "about")
    if not result.background_stages:
        why = "the total also counts the time between the stages"
    else:
        why = (
            "the " + " and ".join(result.background_stages) + " stage ran in a background "
            "process beside the stages of the main process (its row is its own wall time "
            "there, which overlaps theirs), and rcopt design draws the figures while it runs, "
            "in no row (the report's row is the rest of the report)"
        )
    return (
        "Wall time per stage, summed over the methods. The total is the whole design plus the "
        f"report (figures, CSVs and the stability folder). Here the rows add up to {rows:.2f} "
        f"s, {compare} the total of {total:.2f} s: {why}.",
    )


def _state(result: DesignResult) -> str:
    if result.success:
        return "good"
    return "bad" if not (result.converged or result.certified) else "mixed"


def _sections(
    result: DesignResult, figures: Sequence[RenderedFigure], report_s: float, version: str
) -> list[_Section]:
    """The report's content, in order: what both report.md and report.html show."""
    spec = result.spec
    placement = (f"placement {result.placement}" if spec.joint_path is None
                 else "the [joint_path] reference as given")
    out: list[_Section] = [
        _Heading(f"Design report: {spec.task.name}", level=1),
        _Paragraph((
            f"{spec.task.description}. Problem file ", _Code(str(spec.source)),
            f", {placement}, {result.iterations} trials per method; started "
            f"{result.started_utc}. The notes under the tables say what the columns mean; "
            "docs/report.md in rcopt's source repository says more.",
        ), note=True),
        _Heading("Verdict"),
        _Verdict(tuple(result.verdict_lines()), _state(result)),
        _Heading("Summary"),
        _Table(_SUMMARY_COLS, _summary_rows(result), verdict_column=len(_SUMMARY_COLS) - 1),
        _Paragraph(_summary_note(result), note=True),
        _Heading("Figures"),
    ]
    out += [
        _Figure(f.name, f.name.removesuffix(".png").replace("_", " "), f.caption) for f in figures
    ]
    if result.laws is not None:  # rcopt design --laws
        out += _law_sections(result)
    out += [
        _Heading("Reference design"),
        _Table(_DESIGN_COLS, _design_rows(result)),
        _Paragraph(_DESIGN_NOTE, note=True),
        *[_Paragraph((f"{m.method}: inverse kinematics of the timed path at the knots, "
                      f"interpolated; no design NLP: {m.reference_note}",))
          for m in result.methods.values() if m.reference_note],
        _Heading("Stability"),
        _Table(("check", "certified", "numbers", "detail"), _stability_rows(result)),
    ]
    if isinstance(result.stability, BoxCertificate):
        out += [_Paragraph((
            "Scope: ", result.stability.verdict_line(), ". Details: ",
            _Link("stability/stability.md", "stability/stability.md"), ", ",
            _Link("stability/certificate.json", "stability/certificate.json"),
            " (as rcopt verify writes them; the method: docs/stability.md, section 7).",
        ))]
    elif result.stability is not None:
        out += [
            _Figure(
                "stability/ilc_condition.png", "ILC frequency-domain condition",
                "ILC convergence condition |Q| |1 - e^{jw Delta} H| against frequency; below 1 "
                "means monotonic convergence.",
            ),
            _Paragraph((
                "Details: ", _Link("stability/stability.md", "stability/stability.md"), ", ",
                _Link("stability/certificate.json", "stability/certificate.json"), ".",
            )),
        ]
    out += [
        _Heading("Timings"),
        _Table(("stage", "seconds"), _timing_rows(result, report_s)),
        _Paragraph(_timing_note(result, report_s), note=True),
        _Heading("Files"),
    ]
    files: list[_Text] = [
        (_Link("metrics.json", "metrics.json"), ": every number (docs/metrics.schema.json)"),
    ]
    files += [
        (_Link(f"reference_{m}.csv", f"reference_{m}.csv"),
         f": t, q, dq, ddq of the {m} reference, per joint")
        for m in result.methods
    ]
    files.append((_Link("report.md", "report.md"), " and ", _Link("report.html", "report.html"),
                  ": this report"))
    if result.codegen is not None and result.codegen.files:
        files.append((_Link("codegen/", "codegen/"), ": the generated C package"))
    if result.laws is not None:
        files.append((_Link("laws.json", "laws.json"), ": the learning-law comparison"))
    out += [_List(tuple(files)), _Paragraph((f"Written by rcopt {version}.",), note=True)]
    return out


def _law_sections(result: DesignResult) -> list[_Section]:
    """The learning-law comparison: one figure, one table (:mod:`rcopt.law_comparison`)."""
    from rcopt.law_comparison import LAW_COLUMNS, law_table

    cmp = result.laws
    assert cmp is not None
    return [
        _Heading("Learning laws"),
        _Figure("laws_rms.png", "laws rms",
                f"RMS error per trial of each learning law on the {cmp.method} reference "
                "(log scale); dotted: 1e-5 and 1e-6 rad."),
        _Table(LAW_COLUMNS, law_table(cmp)),
        _Paragraph((
            f"The same {cmp.iterations} trials (plant, reference, non-repeating draws) per "
            "law; trials to a level: the first trial with RMS at or below it (-: not reached); "
            "error floor: the median RMS of the last 20 % of the trials (\"still falling\" "
            "where the least-squares trend of log RMS over them fell by more than 10 % and by "
            "more than 3 standard errors: then it is no floor, only where the error has "
            "been); update: median wall "
            "time of one learning update between trials on this machine; trial: mean wall time "
            "of one plant trial (compiled rollout and metrics); build: compiling the "
            "law's trial map and solver (cached on disk). Every number: laws.json; "
            "docs/learning.md explains the laws (its tables run them on rcopt simulate's "
            "reference, the file's first method, not on this one: their trials differ).",
        ), note=True),
    ]


# ---- Markdown


def _md_text(text: _Text) -> str:
    out = []
    for part in text:
        if isinstance(part, _Code):
            out.append(f"`{part.text}`")
        elif isinstance(part, _Link):
            out.append(f"[{part.text}]({part.href})")
        else:
            out.append(part)
    return "".join(out)


def _md_table(table: _Table) -> list[str]:
    def cell(x: str) -> str:
        return str(x).replace("|", r"\|")

    out = ["| " + " | ".join(table.columns) + " |", "|" + "---|" * len(table.columns)]
    out += ["| " + " | ".join(cell(c) for c in r) + " |" for r in table.rows]
    return out


def _render_markdown(sections: Sequence[_Section]) -> str:
    blocks: list[list[str]] = []
    for s in sections:
        if isinstance(s, _Heading):
            blocks.append(["#" * s.level + " " + s.text])
        elif isinstance(s, _Paragraph):
            blocks.append([_md_text(s.text)])
        elif isinstance(s, _Verdict):
            blocks.append([f"- {'OK' if ok else 'ATTENTION'}: {text}" for ok, text in s.lines])
        elif isinstance(s, _Table):
            blocks.append(_md_table(s))
        elif isinstance(s, _Figure):
            blocks.append([f"![{s.alt}]({s.src})", "", f"*{s.caption}*"])
        elif isinstance(s, _List):
            blocks.append([f"- {_md_text(item)}" for item in s.items])
    return "\n\n".join("\n".join(b) for b in blocks) + "\n"


# ---- HTML

_CSS = r"""
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 1100px;
       margin: 2em auto; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { margin-bottom: 0.2em; } .sub { color: #666; margin-top: 0; font-size: 0.92em; }
.verdict { border: 2px solid; border-radius: 8px; padding: 0.8em 1.2em; margin: 1.2em 0; }
.verdict.good { border-color: #2e7d32; background: #edf7ee; }
.verdict.mixed { border-color: #b26a00; background: #fff6e5; }
.verdict.bad { border-color: #c62828; background: #fdecea; }
.verdict ul { list-style: none; padding-left: 0; margin: 0; }
.verdict li { margin: 0.35em 0; font-size: 1.05em; }
.ok::before { content: "\2714  "; color: #2e7d32; font-weight: bold; }
.no::before { content: "\2718  "; color: #c62828; font-weight: bold; }
table { border-collapse: collapse; margin: 0.6em 0 0.6em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
td.v-converged { color: #2e7d32; font-weight: bold; }
td.v-diverged, td.v-not { color: #c62828; font-weight: bold; }
td.v-improving { color: #b26a00; font-weight: bold; }
figure { margin: 1.4em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.92em; }
code { background: #f5f5f5; padding: 0 0.2em; }
"""


def _html_text(text: _Text) -> str:
    e = html.escape
    out = []
    for part in text:
        if isinstance(part, _Code):
            out.append(f"<code>{e(part.text)}</code>")
        elif isinstance(part, _Link):
            out.append(f'<a href="{e(part.href)}">{e(part.text)}</a>')
        else:
            out.append(e(part))
    return "".join(out)


def _html_table(table: _Table) -> str:
    e = html.escape
    head = "".join(f"<th>{e(c)}</th>" for c in table.columns)
    body = []
    for r in table.rows:
        cells = []
        for i, c in enumerate(r):
            cls = ""
            if i == table.verdict_column:
                cls = f' class="v-{e(str(c).split()[0])}"'
            cells.append(f"<td{cls}>{e(str(c))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _render_html(sections: Sequence[_Section], images: Mapping[str, bytes], title: str) -> str:
    e = html.escape
    parts = []
    for s in sections:
        if isinstance(s, _Heading):
            parts.append(f"<h{s.level}>{e(s.text)}</h{s.level}>")
        elif isinstance(s, _Paragraph):
            cls = ' class="sub"' if s.note else ""
            parts.append(f"<p{cls}>{_html_text(s.text)}</p>")
        elif isinstance(s, _Verdict):
            items = "".join(
                f'<li class="{"ok" if ok else "no"}">{e(text)}</li>' for ok, text in s.lines
            )
            parts.append(f'<div class="verdict {s.state}"><ul>{items}</ul></div>')
        elif isinstance(s, _Table):
            parts.append(_html_table(s))
        elif isinstance(s, _Figure):
            parts.append(
                f'<figure><img src="{_data_uri(images[s.src])}" alt="{e(s.alt)}">'
                f"<figcaption>{e(s.caption)}</figcaption></figure>"
            )
        elif isinstance(s, _List):
            parts.append("<ul>" + "".join(f"<li>{_html_text(i)}</li>" for i in s.items) + "</ul>")
    body = "\n".join(parts)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>rcopt design report: {e(title)}</title>
<style>{_CSS}</style>
</head>
<body>
{body}
</body>
</html>
"""


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _csv(reference: ReferenceDesign, t: np.ndarray) -> bytes:
    cols, data = reference_table(reference, t)
    buf = io.BytesIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(cols), comments="", fmt="%.12g")
    return buf.getvalue()


def _build(
    result: DesignResult, tmp: Path, worker: Worker | None = None,
    figures: Sequence[RenderedFigure] | None = None,
) -> None:
    from rcopt import __version__

    t0 = time.perf_counter()
    # the stability files (and figure) in the worker when it is idle, beside the figures here
    stab_files = (None if result.stability is None
                  else start_beside(worker, verification_files, result.stability))
    if figures is None:
        figures = render_figures(result, worker=worker)
    files: dict[str, bytes] = {f.name: f.png for f in figures}
    for name, m in result.methods.items():
        # each method on its own trials' sample times (a free duration differs per method)
        files[f"reference_{name}.csv"] = _csv(m.reference, np.asarray(m.simulation.first.t))
    if stab_files is not None:
        for name, content in stab_files().items():
            files[f"stability/{name}"] = content  # as `rcopt verify` writes them
    if result.codegen is not None:
        for rel, content in result.codegen.files.items():
            files[f"codegen/{rel}"] = content
    if result.laws is not None:  # rcopt design --laws
        from rcopt.law_comparison import plot_law_rms

        files["laws_rms.png"] = plot_law_rms(result.laws)
        files["laws.json"] = (json.dumps(json_ready(result.laws.metrics()), indent=1)
                              + "\n").encode()
    for rel, content in files.items():
        target = tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(content)
    images = {rel: content for rel, content in files.items() if rel.endswith(".png")}
    report_s = time.perf_counter() - t0
    metrics = metrics_dict(result, report_s=report_s)
    (tmp / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n", encoding="utf-8")
    sections = _sections(result, figures, report_s, __version__)
    (tmp / "report.md").write_text(_render_markdown(sections), encoding="utf-8")
    (tmp / "report.html").write_text(
        _render_html(sections, images, result.spec.task.name), encoding="utf-8"
    )


def write_report(
    result: DesignResult, out_dir: str | Path, *, force: bool = False,
    worker: Worker | None = None, figures: Sequence[RenderedFigure] | None = None,
) -> Path:
    """Write the design report into ``out_dir``, atomically.

    Everything is built in a temporary folder beside ``out_dir`` and renamed into place at the
    end (:func:`rcopt._output.atomic_output_dir`); on any error the temporary folder is removed,
    so ``out_dir`` is either complete or as it was. An existing non-empty ``out_dir`` is
    replaced only with ``force=True``, and the old one is kept until the new one is in place.

    Parameters
    ----------
    result : DesignResult
        From :func:`rcopt.pipeline.design`.
    out_dir : str or pathlib.Path
        The folder to create (it may exist if empty).
    force : bool
        Replace an existing non-empty folder.
    worker : rcopt._background.Worker, optional
        A background process that draws some figures whenever it is idle; the files are the
        same.
    figures : sequence of RenderedFigure, optional
        The figures of :func:`rcopt.report_figures.render_figures` for this design, drawn
        already (``rcopt design`` draws them while the certificate is computed); default:
        draw them now.

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    OutputExistsError
        If ``out_dir`` exists and is not empty and ``force`` is False, or is not a folder.
    """
    if not result.methods:
        raise InputError(
            "result has no methods; expected the DesignResult of rcopt.pipeline.design."
        )
    with atomic_output_dir(out_dir, force=force) as tmp:
        _build(result, tmp, worker, figures)
    return Path(out_dir)
