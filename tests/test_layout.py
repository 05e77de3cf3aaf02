"""The layout shows the architecture: every folder one role, dependencies pointing one way
(`cli -> experiments, analysis, diagnostics -> controllers -> sim`, `controllers -> solvers`),
no import cycle, read from the source's import statements (those inside functions too)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("coord", "solvers")
# a layer may import only the layers listed for it (and itself)
ALLOWED = {
    "coord.sim": {"coord.errors", "coord.config"},
    "coord.controllers": {"coord.sim", "coord.errors", "coord.config", "coord.presets",
                          "solvers"},
    "coord.experiments": {"coord.sim", "coord.controllers", "coord.errors", "coord.config",
                          "coord.presets", "coord"},
    "coord.analysis": {"coord.sim", "coord.controllers", "coord.experiments", "coord.errors",
                       "coord.config", "coord.presets", "coord"},
    "coord.diagnostics": {"coord.sim", "coord.controllers", "coord.errors", "coord.config",
                          "coord.presets", "solvers", "coord"},
    "solvers": set(),
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The project modules `name` imports, resolved to modules (a name imported from a
    package is the submodule when there is one), with every package on the way."""
    found: set[str] = set()
    is_pkg = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and ast.unparse(block.test).endswith("TYPE_CHECKING")
                   for n in ast.walk(block)}  # `if TYPE_CHECKING:` imports run never
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".")[: len(name.split(".")) - node.level + is_pkg]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                       for a in node.names]
        for target in targets:
            parts = target.split(".")
            for i in range(1, len(parts) + 1):
                mod = ".".join(parts[:i])
                if mod in modules and mod != name:
                    found.add(mod)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    graph = {name: _imports(path, name, modules) for name, path in modules.items()}
    for name, deps in graph.items():  # a package's own __init__ is run before its modules:
        deps -= {d for d in deps if name.startswith(d + ".")}  # not an edge of the module
    return graph


def _layer(name: str) -> str:
    for layer in sorted(ALLOWED, key=len, reverse=True):
        if name == layer or name.startswith(layer + "."):
            return layer
    return name


def test_no_module_imports_in_a_cycle():
    graph = _graph()
    names = sorted(graph)
    index = {n: i for i, n in enumerate(names)}
    rows = [index[a] for a in names for b in graph[a]]
    cols = [index[b] for a in names for b in graph[a]]
    adj = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(names), len(names)))
    _, label = connected_components(adj, directed=True, connection="strong")
    cycles = [sorted(names[i] for i in np.flatnonzero(label == c))
              for c in np.unique(label) if np.count_nonzero(label == c) > 1]
    assert cycles == []


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_each_layer_imports_only_the_layers_below_it(layer):
    bad = sorted(f"{a} -> {b}" for a, deps in _graph().items() if _layer(a) == layer
                 for b in deps if _layer(b) != layer and _layer(b) not in ALLOWED[layer])
    assert bad == []


def test_the_import_graph_is_read_correctly():
    """The reader sees what a planted upward import would add (a check of the check)."""
    graph = _graph()
    assert "coord.sim.protocol" in graph["coord.sim.loop"]
    assert "coord.experiments.executors.ray_executor" in graph[
        "coord.experiments.executors.registry"]  # an import inside a function
    assert "coord.controllers.base" in graph["coord.experiments.run"] or \
        "coord.controllers" in graph["coord.experiments.run"]


def test_results_holds_no_code():
    assert sorted((ROOT / "results").rglob("*.py")) == []


def test_the_diagnostics_find_the_shipped_scenarios_in_a_checkout_or_an_install(tmp_path):
    """A wheel puts the scenario files under the environment's share/coord/scenarios
    (pyproject data-files); the checkout's come first; neither: one clear error."""
    from coord.diagnostics.shipped import scenario_file
    from coord.errors import CoordError

    assert scenario_file("antipodal.toml") == ROOT / "scenarios" / "antipodal.toml"
    installed = tmp_path / "share" / "coord" / "scenarios"
    installed.mkdir(parents=True)
    (installed / "antipodal.toml").write_text("x")
    assert scenario_file("antipodal.toml", places=(tmp_path / "none", installed)) == \
        installed / "antipodal.toml"
    with pytest.raises(CoordError, match="shipped scenario"):
        scenario_file("antipodal.toml", places=(tmp_path / "none",))
    import tomllib

    files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert files["data-files"] == {"share/coord/scenarios": ["scenarios/*.toml"]}
