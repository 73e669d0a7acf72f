"""The house-style import rule: a module imports only modules below it in the layer order of
docs/architecture.md (dynamics knows nothing of ILC; only the CLI knows about argv).

A subpackage (``rcopt/codegen/``) counts as one module: its files may import each other, and
its rank is the package's."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The five layers of docs/architecture.md, bottom to top. A module imports only modules of
#: its own layer or below, and the imports have no cycle (so within a layer they point one way).
LAYER_MODULES = {
    "foundations": [
        "_version", "errors", "_validation", "_json", "_interrupt", "_heartbeat", "_output",
        "_native", "_background",
    ],
    "mathematics": [
        "friction", "dynamics", "robot", "urdf", "interval", "corrections", "splines", "ilc",
    ],
    "methods": [
        "problem", "arms", "ik", "scenario", "path", "trajectory", "observer", "controller",
        "ilc_convergence", "learning", "trial", "simulation", "sampled_loop", "plant_ilc",
        "plant_ilc_bound", "plant_margins", "stability", "plant_lmi", "set_lmi", "set_gain_lmi",
        "box_certificate", "_verify_figure", "certificate", "codegen",
    ],
    "composition": [
        "preflight", "law_comparison", "q_filter", "pipeline", "report_figures", "report", "sweep",
    ],
    "entry": ["cli"],
}
LAYER_OF = {m: i for i, mods in enumerate(LAYER_MODULES.values()) for m in mods}
LAYERS = list(LAYER_OF)


def _exports() -> dict[str, str]:
    """``rcopt.__init__``'s table of public names -> defining module, read from its source."""
    tree = ast.parse((ROOT / "rcopt" / "__init__.py").read_text())
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(target, ast.Name) and target.id == "_EXPORTS":
            return ast.literal_eval(node.value)
    raise AssertionError("rcopt/__init__.py has no _EXPORTS table")


def _sources() -> list[tuple[str, Path]]:
    """(module, file) for every source file of rcopt; a subpackage's files carry its name."""
    out = []
    for path in sorted((ROOT / "rcopt").rglob("*.py")):
        rel = path.relative_to(ROOT / "rcopt").parts
        if len(rel) == 1 and path.stem in ("__init__", "__main__"):
            continue
        out.append((rel[0] if len(rel) > 1 else path.stem, path))
    return out


def _rcopt_imports(path: Path) -> set[str]:
    """The rcopt modules a file imports; ``from rcopt import X`` counts as X's module."""
    exports = _exports()
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and (
            node.module == "rcopt" or node.module.startswith("rcopt.")
        ):
            parts = node.module.split(".")
            if len(parts) > 1:
                found.add(parts[1])
            else:
                for alias in node.names:
                    if alias.name == "__version__":
                        found.add("_version")
                    else:  # a public name (its module) or a submodule
                        found.add(exports.get(alias.name, alias.name))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "rcopt" and len(parts) > 1:
                    found.add(parts[1])
    return found


def test_from_rcopt_import_is_seen(tmp_path):
    """``from rcopt import X`` counts as X's defining module, so a back-edge shows."""
    exports = _exports()
    assert exports["design"] == "pipeline" and exports["load_problem"] == "problem"
    probe = tmp_path / "probe.py"
    probe.write_text("from rcopt import design, __version__, codegen\nfrom . import sibling\n")
    assert _rcopt_imports(probe) == {"pipeline", "_version", "codegen"}


def test_exports_name_real_modules():
    import rcopt

    layer = set(LAYERS)
    for name, module in _exports().items():
        assert module in layer, f"rcopt.{name}: module {module!r} has no layer"
        assert name in rcopt.__all__


def test_every_module_has_a_layer():
    modules = {name for name, _ in _sources()}
    missing = modules - set(LAYERS)
    assert not missing, f"add {sorted(missing)} to LAYERS and docs/architecture.md"
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for name in modules:
        shown = f"{name}/" if (ROOT / "rcopt" / name).is_dir() else f"{name}.py"
        assert shown in doc, f"docs/architecture.md does not mention {shown}"


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for module, path in _sources():
        graph.setdefault(module, set()).update(_rcopt_imports(path) - {module})
    return graph


def test_imports_point_down():
    names = list(LAYER_MODULES)
    for module, path in _sources():
        for target in _rcopt_imports(path) - {module}:
            if target in LAYER_OF:
                assert LAYER_OF[target] <= LAYER_OF[module], (
                    f"{path.relative_to(ROOT)} ({names[LAYER_OF[module]]}) imports rcopt.{target}"
                    f" ({names[LAYER_OF[target]]}), a layer above it"
                )


def test_imports_have_no_cycle():
    graph = _graph()
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle = trail[trail.index(nxt):] + [nxt] if nxt in trail else [node, nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt in graph and state.get(nxt) is None:
                visit(nxt, trail + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if state.get(node) is None:
            visit(node, [node])


def test_the_layers_are_few_and_the_doc_names_them():
    assert len(LAYER_MODULES) == 5
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for name in LAYER_MODULES:
        assert name in doc, name


def test_only_the_cli_reads_argv_or_exits():
    for path in sorted((ROOT / "rcopt").rglob("*.py")):
        if path.parent == ROOT / "rcopt" and path.stem in ("cli", "__main__"):
            continue
        text = path.read_text()
        assert "sys.argv" not in text, path
        assert "sys.exit(" not in text, path
