"""The outputs of a study: ``sweep.json``, the figures, ``report.md`` and ``report.html``.

Examples
--------
>>> [name for name, _ in FIGURES]
['rms_vs_parameters.png', 'divergence_map.png', 'worst_case.png']
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import binomtest, spearmanr

from rcopt._json import json_ready
from rcopt.sweep._store import _atomic_write
from rcopt.sweep._study import SampleResult, SweepResult

__all__ = ["sweep_dict", "write_sweep_outputs", "SWEEP_SCHEMA_VERSION", "FIGURES"]

#: Version of the sweep.json layout (``"rcopt_sweep"`` in the file).
SWEEP_SCHEMA_VERSION = 1

#: Figures of the report: file name and caption.
FIGURES = (
    ("rms_vs_parameters.png", "Last-trial RMS error of each sample against each sampled "
     "parameter (log scale); red crosses: diverged samples, drawn at the top."),
    ("divergence_map.png", "The samples over the two most influential parameters (largest "
     "|Spearman rank correlation| with the last-trial RMS error), coloured by that error; red "
     "crosses: diverged."),
    ("worst_case.png", "RMS error per trial of the worst case found, beside the median sample."),
)

#: Stems of the quantities the certificate over the set covers (rcopt.plant_ilc).
_CERTIFIED_STEMS = ("mass_scale", "inertia_scale", "payload_kg")



#: Fewer samples than this: the report says the influence column (a rank correlation) means
#: little.
MIN_INFLUENCE_SAMPLES = 20


def _influence(result: SweepResult) -> dict[str, float]:
    """|Spearman rank correlation| of each parameter with the score (diverged = largest)."""
    s = np.array([r.score for r in result.samples])
    finite = s[np.isfinite(s)]
    top = (finite.max() if finite.size else 0.0) * 10 + 1.0
    s = np.where(np.isfinite(s), s, top)
    out = {}
    for d in result.dims:
        x = np.array([r.values[d.name] for r in result.samples])
        if s.size < 3 or np.ptp(s) == 0 or np.ptp(x) == 0:
            out[d.name] = 0.0
            continue
        rho = spearmanr(x, s).statistic
        out[d.name] = 0.0 if not np.isfinite(rho) else abs(float(rho))
    return out


def _certificate(result: SweepResult) -> dict[str, Any]:
    """What the plant certificate claims for the same set, and any sample that contradicts it."""
    from rcopt.plant_ilc import plant_ilc_analysis

    try:
        a = plant_ilc_analysis(result.spec, scope="uncertainty set")
    except Exception as err:  # the certificate's own limits (e.g. not a two-link arm)
        return {"analysed": False, "verdict": "not analysed", "reason": " ".join(str(err).split())}
    outside = sorted({d.stem for d in result.dims if d.stem not in _CERTIFIED_STEMS})
    flagged = []
    if a.certified:
        flagged = [r.id for r in result.samples + result.search if r.diverged]
    return {
        "flag": _flag(flagged, outside),
        "analysed": a.analysed,
        "certified": a.certified,
        "verdict": a.verdict,
        "reason": a.reason,
        "rho_range": None if a.rho_range is None else [a.rho_range.rho_min, a.rho_range.rho_max],
        "covers": list(_CERTIFIED_STEMS),
        "sampled_outside_its_scope": outside,
        "diverged_inside_certified_set": flagged,
    }


def _flag(flagged: Sequence[int | str], outside: Sequence[str]) -> str | None:
    """One line on the samples that diverged although the set is certified (None: none did)."""
    if not flagged:
        return None
    ids = ", ".join(map(str, flagged[:10])) + (", ..." if len(flagged) > 10 else "")
    if not outside:
        return (f"{len(flagged)} sample(s) diverged inside the certified set ({ids}): the "
                "certificate or the simulation is wrong; report it.")
    return (f"{len(flagged)} sample(s) diverged although the set's masses, inertias and payload "
            f"are certified ({ids}); they also vary {', '.join(outside)}, outside the "
            "certificate's scope, which may explain it: rerun them with those at the file's "
            "values to tell.")


def _worst(result: SweepResult, k: int = 5) -> list[dict[str, Any]]:
    pool = [("sample", r) for r in result.samples] + [("search", r) for r in result.search]
    pool.sort(key=lambda p: (-p[1].score, p[1].diverged_at or 10**9, str(p[1].id)))
    out, seen = [], set()
    for src, r in pool:
        key = tuple(round(r.values[d.name], 12) for d in result.dims)
        if key in seen:
            continue
        seen.add(key)
        out.append({
            "source": src, "id": r.id, "final_rms_rad": r.final_rms_rad,
            "first_rms_rad": r.first_rms_rad, "diverged": r.diverged,
            "diverged_at": r.diverged_at or None, "parameters": dict(r.values),
            "rms_rad": list(r.rms_rad),
        })
        if len(out) == k:
            break
    return out


def sweep_dict(result: SweepResult, *, certificate: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every number of ``sweep.json`` (non-finite values as null).

    ``convergence`` holds the probability that a plant of the set converges (ran every trial
    without the divergence guard and ended below its first trial's RMS error), with the exact
    (Clopper-Pearson) 95 % interval over the samples; ``final_rms_rad`` the quantiles of the last
    trial's RMS error over the samples that did not diverge; ``worst_cases`` the worst five
    points found (samples and search) with their parameters.
    """
    n = len(result.samples)
    k = sum(r.converged for r in result.samples)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    fin = np.array([r.final_rms_rad for r in result.samples if not r.diverged])
    qs = (0.0, 0.05, 0.5, 0.9, 0.95, 0.99, 1.0)
    quant = {f"q{int(round(q * 100)):02d}": float(np.quantile(fin, q)) for q in qs} if fin.size \
        else {}
    div = [r for r in result.samples if r.diverged]
    doc = {
        "rcopt_sweep": SWEEP_SCHEMA_VERSION,
        "task": result.spec.task.name,
        "source": str(result.spec.source),
        "scope": "the sampled set of [uncertainty], simulated on the plant model of rcopt "
                 f"(RK4 at h = {result.spec.simulation.sample_time_s:g} s), "
                 f"{result.n_trials} trials per sample",
        "samples": n,
        "trials": result.n_trials,
        "dimensions": [
            {"name": d.name, "low": d.low, "high": d.high, "unit": d.unit, "key": d.key}
            for d in result.dims
        ],
        "fixed": result.fixed,
        "convergence": {
            "converged": k, "probability": k / n, "ci95": [ci.low, ci.high],
            "method": "Clopper-Pearson (exact binomial)",
        },
        "diverged": {
            "count": len(div),
            "trials": sorted(r.diverged_at for r in div if r.diverged_at),
        },
        "final_rms_rad": quant,
        "influence": _influence(result),
        "worst_cases": _worst(result),
        "search": {"evaluations": len(result.search)},
        "certificate": certificate,
        "engine": result.engine,
    }
    return json_ready(doc)


# -- figures ------------------------------------------------------------------------------------


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _figure(w: float, h: float) -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.figure(figsize=(w, h), layout="constrained")


def _plot_rms_vs(result: SweepResult) -> bytes:
    d = len(result.dims)
    cols = min(3, d)
    rows = math.ceil(d / cols)
    fig = _figure(4.0 * cols, 2.8 * rows)
    ok = [r for r in result.samples if not r.diverged]
    bad = [r for r in result.samples if r.diverged]
    top = max([r.final_rms_rad for r in ok], default=1.0) * 2.0
    for i, dim in enumerate(result.dims):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.scatter([r.values[dim.name] for r in ok], [r.final_rms_rad for r in ok], s=10)
        if bad:
            ax.scatter([r.values[dim.name] for r in bad], [top] * len(bad), marker="x", c="red")
        ax.set_yscale("log")
        ax.set_xlabel(f"{dim.name} [{dim.unit}]")
        ax.set_ylabel("last-trial RMS [rad]")
    return _png(fig)


def _plot_map(result: SweepResult, influence: dict[str, float]) -> bytes:
    names = sorted(influence, key=lambda k: -influence[k])[:2]
    fig = _figure(5.5, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    ok = [r for r in result.samples if not r.diverged]
    bad = [r for r in result.samples if r.diverged]

    def xy(rs: Sequence[SampleResult]) -> tuple[list[float], list[float]]:
        x = [r.values[names[0]] for r in rs]
        y = [r.values[names[1]] for r in rs] if len(names) > 1 else [0.0] * len(rs)
        return x, y

    x, y = xy(ok)
    sc = ax.scatter(x, y, c=np.log10([r.final_rms_rad for r in ok]), s=16, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="log10 last-trial RMS [rad]")
    if bad:
        bx, by = xy(bad)
        ax.scatter(bx, by, marker="x", c="red", s=30, label="diverged")
        ax.legend(loc="best")
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1] if len(names) > 1 else "-")
    return _png(fig)


def _plot_worst(result: SweepResult, worst: dict[str, Any]) -> bytes:
    fig = _figure(5.5, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    w = np.array(worst["rms_rad"], dtype=float)
    ax.semilogy(np.arange(1, w.size + 1), w, "o-", ms=3, c="C3",
                label=f"worst ({worst['source']} {worst['id']})")
    fin = [r for r in result.samples if not r.diverged]
    if fin:
        med = sorted(fin, key=lambda r: r.final_rms_rad)[len(fin) // 2]
        m = np.array(med.rms_rad)
        ax.semilogy(np.arange(1, m.size + 1), m, "-", c="C0", label=f"median (sample {med.id})")
    ax.set_xlabel("trial i")
    ax.set_ylabel("RMS error [rad]")
    ax.legend(loc="best")
    return _png(fig)


# -- pages --------------------------------------------------------------------------------------


def _g(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, list | tuple):  # a range: [low, high], each to 4 digits
        return "[" + ", ".join(_g(v) for v in x) + "]"
    return str(x)


def _tables(doc: dict[str, Any]) -> list[tuple[str, list[str], list[list[str]]]]:
    c = doc["convergence"]
    out = [(
        "Summary",
        ["quantity", "value"],
        [
            ["samples", _g(doc["samples"])], ["trials per sample", _g(doc["trials"])],
            ["converged", f"{c['converged']} of {doc['samples']}"],
            ["convergence probability (95 % CI)",
             f"{c['probability']:.4f} [{_g(c['ci95'][0])}, {_g(c['ci95'][1])}]"],
            ["diverged", _g(doc["diverged"]["count"])],
            *[[f"last-trial RMS {k} [rad]", _g(v)] for k, v in doc["final_rms_rad"].items()],
        ],
    ), (
        "The set",
        ["parameter", "low", "high", "unit",
         f"influence (|Spearman rank correlation| with the score over {doc['samples']} samples"
         + ("; too few to mean much" if doc["samples"] < MIN_INFLUENCE_SAMPLES else "") + ")"],
        [[d["name"], _g(d["low"]), _g(d["high"]), d["unit"], _g(doc["influence"][d["name"]])]
         for d in doc["dimensions"]],
    )]
    wc = doc["worst_cases"]
    if wc:
        names = [d["name"] for d in doc["dimensions"]]
        out.append((
            "Worst cases",
            ["source", "id", "last RMS [rad]", "diverged at", *names],
            [[w["source"], _g(w["id"]), _g(w["final_rms_rad"]), _g(w["diverged_at"]),
              *[_g(w["parameters"][k]) for k in names]] for w in wc],
        ))
    cert = doc.get("certificate")
    if cert:
        rows = [["verdict", cert.get("verdict", "-")], ["reason", cert.get("reason", "-")]]
        if cert.get("analysed"):
            rows += [
                ["rho range", _g(cert["rho_range"])],
                ["covers", ", ".join(cert["covers"])],
                ["sampled outside its scope", ", ".join(cert["sampled_outside_its_scope"]) or
                 "nothing"],
                ["diverged inside the certified set",
                 ", ".join(map(str, cert["diverged_inside_certified_set"])) or "none"],
            ]
        out.append(("The certificate for the same set (rcopt.plant_ilc)", ["", ""], rows))
    e = doc["engine"]
    out.append(("Engine", ["quantity", "value"], [[k, _g(v)] for k, v in e.items()]))
    return out


def _markdown(doc: dict[str, Any]) -> str:
    lines = [f"# Sweep: {doc['task']}", "", f"Scope: {doc['scope']}.", ""]
    flag = (doc.get("certificate") or {}).get("flag")
    if flag:
        lines += [f"**Flag:** {flag}", ""]
    for title, cols, rows in _tables(doc):
        lines += [f"## {title}", "", "| " + " | ".join(cols) + " |",
                  "|" + "---|" * len(cols)]
        # a | inside a cell (a norm in the certificate's reason) escaped, not rewritten
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
        lines.append("")
    lines.append("## Figures")
    lines.append("")
    for name, caption in FIGURES:
        lines += [f"![{caption}](figures/{name})", "", caption, ""]
    return "\n".join(lines)


def _html(doc: dict[str, Any], pngs: dict[str, bytes]) -> str:
    e = html.escape
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>Sweep: {e(doc['task'])}"
             "</title><style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}"
             "</style></head><body>", f"<h1>Sweep: {e(doc['task'])}</h1>",
             f"<p>Scope: {e(doc['scope'])}.</p>"]
    flag = (doc.get("certificate") or {}).get("flag")
    if flag:
        parts.append(f"<p style='color:#b00'><b>Flag:</b> {e(flag)}</p>")
    for title, cols, rows in _tables(doc):
        parts.append(f"<h2>{e(title)}</h2><table><tr>"
                     + "".join(f"<th>{e(c)}</th>" for c in cols) + "</tr>")
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows]
        parts.append("</table>")
    parts.append("<h2>Figures</h2>")
    for name, caption in FIGURES:
        uri = "data:image/png;base64," + base64.b64encode(pngs[name]).decode()
        parts.append(f"<figure><img src='{uri}' alt='{e(caption)}' style='max-width:100%'>"
                     f"<figcaption>{e(caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _unchanged_outputs(out: Path, doc: dict[str, Any]) -> dict[str, Any] | None:
    """The folder's ``sweep.json`` if it and the report's files are there and say what ``doc``
    says (its ``engine`` aside: the run that computed), else None."""
    names = ["sweep.json", "report.md", "report.html", *(f"figures/{n}" for n, _ in FIGURES)]
    if not all((out / n).is_file() for n in names):
        return None
    try:
        stored = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(stored, dict):
        return None
    same = ({k: v for k, v in stored.items() if k != "engine"}
            == json.loads(json.dumps({k: v for k, v in doc.items() if k != "engine"})))
    return stored if same else None


def write_sweep_outputs(result: SweepResult, *, certificate: bool = True) -> dict[str, Any]:
    """Write ``sweep.json``, ``figures/*.png``, ``report.md`` and ``report.html`` into the study
    folder (each replaced atomically) and return the content of ``sweep.json``.

    A rerun that computed nothing (``result.computed`` and ``result.search_computed`` 0) whose
    folder holds these files with the same content (``engine`` aside) leaves them as they are:
    the figures are not drawn again, and ``engine`` stays that of the run that computed.

    Parameters
    ----------
    result : SweepResult
    certificate : bool
        Put beside the samples what the plant certificate (:func:`rcopt.plant_ilc.
        plant_ilc_analysis`, scope "uncertainty set") claims for the same set.
    """
    cert = _certificate(result) if certificate else None
    doc = sweep_dict(result, certificate=cert)
    out = Path(result.out)
    stored = _unchanged_outputs(out, doc) if result.computed == result.search_computed == 0 \
        else None
    if stored is not None:  # a rerun that computed nothing: the files of the last run stand
        return stored
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    worst = doc["worst_cases"][0] if doc["worst_cases"] else None
    pngs = {
        "rms_vs_parameters.png": _plot_rms_vs(result),
        "divergence_map.png": _plot_map(result, doc["influence"]),
        "worst_case.png": _plot_worst(result, worst) if worst else _png(_figure(2, 2)),
    }
    for name, data in pngs.items():
        _atomic_write(figs / name, data)
    _atomic_write(out / "sweep.json", (json.dumps(doc, indent=2) + "\n").encode())
    _atomic_write(out / "report.md", _markdown(doc).encode())
    _atomic_write(out / "report.html", _html(doc, pngs).encode())
    return doc
