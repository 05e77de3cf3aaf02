"""The README's promises: its example is the file a test runs, its test command is CI's, its
links resolve, and no project file points at material a clone does not have."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from coord import cli

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEST_COMMAND = 'pip install -e ".[dev]" && OPENBLAS_NUM_THREADS=1 python -m pytest -q'


def _blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.DOTALL)


def test_the_first_experiment_in_the_readme_is_the_example_file_and_runs(tmp_path, capsys):
    example = ROOT / "scenarios" / "examples" / "first.toml"
    assert _blocks(README.read_text(), "toml") == [example.read_text()]
    db = tmp_path / "first.db"
    assert cli.main(["sweep", str(example), "--db", str(db), "--runs", "2"]) == 0
    out = capsys.readouterr().out
    assert "| VPFM (radius=0.3) | 2 |" in out and "| VPF (radius=0.6) | 2 |" in out


def test_the_readme_test_command_is_what_ci_runs():
    assert TEST_COMMAND in _blocks(README.read_text(), "bash")[1]
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text()
    assert len(README.read_bytes()) <= 12_000


def test_relative_links_of_the_docs_resolve():
    for doc in (README, ROOT / "results" / "README.md", ROOT / "scenarios" / "paper" / "README.md"):
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", doc.read_text()):
            if "://" not in target:
                assert (doc.parent / target).exists(), f"{doc.name}: {target}"


def test_no_project_file_cites_material_outside_the_repository():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    needle = "FACTS" + ".md"
    hits = [f for f in files if (ROOT / f).is_file() and not f.endswith((".db", ".png"))
            and needle in (ROOT / f).read_text(errors="ignore")]
    assert hits == []


def test_the_constraint_block_of_the_docs_works_as_shown():
    """The complete block the constraint README shows (examples/plugins/lateral.py), loaded
    as a plugin, bounds the sideways speed of every robot's command."""
    import numpy as np

    from coord.controllers import make_controller
    from coord.experiments import plugins
    from coord.sim import scenarios

    text = (ROOT / "coord/controllers/qp/constraints/README.md").read_text(encoding="utf-8")
    assert "examples/plugins/lateral.py" in text
    entry = re.search(r'\{name = "lateral", v_side = ([0-9.]+)\}', text)
    plugins.load(["lateral"], ROOT / "examples" / "plugins")
    v_side = float(entry.group(1))
    sc = scenarios.load(ROOT / "scenarios/antipodal.toml", {"radius": 0.5})
    world = scenarios.build(sc, np.random.default_rng(0))
    world.dt = sc.dt
    ctrl = make_controller("vpfm_qp", {"constraints": [
        "robots", "omega", "speed", {"name": "lateral", "v_side": v_side}]})
    ctrl.reset(world, np.random.default_rng(0))
    free = make_controller("vpfm_qp")
    free.reset(world, np.random.default_rng(0))
    phi = world.poses[:, 2]

    def side(v):
        return np.abs(-np.sin(phi) * v[:, 0] + np.cos(phi) * v[:, 1])

    assert side(ctrl.command(world, 0.0).velocities).max() <= v_side + 1e-6
    assert side(free.command(world, 0.0).velocities).max() > 2 * v_side  # the block binds


def test_the_readme_method_table_lists_exactly_the_registered_methods(capsys):
    """The README's Methods table and `coord methods --json` name the same methods, and each
    row's module holds the registered controller (no drift)."""
    import json
    import re

    from coord import cli
    from coord.controllers import base

    assert cli.main(["methods", "--json"]) == 0
    listed = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    names = {m["name"] for m in listed}
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = readme[readme.index("## Methods"):readme.index("## A first experiment")]
    rows = dict(re.findall(r"^\| `(\w+)` \|.*\| `([^`]+)` \|$", table, re.MULTILINE))
    assert set(rows) == names == set(base.known())
    for name, module in rows.items():
        where = ROOT / "coord" / "controllers" / module.removesuffix("/")
        source = base.controller_class(name).__module__.replace(".", "/")
        assert str(ROOT / source).startswith(str(where.with_suffix(""))), (name, module, source)


def test_each_doc_keeps_to_its_reader():
    """The findings stay short; no doc narrates runs (timestamps, machine load); solvers'
    README is about the solver package, the controllers' QP and NLP notes beside them."""
    docs = [README, ROOT / "results" / "README.md", ROOT / "solvers" / "README.md",
            ROOT / "scenarios" / "paper" / "README.md",
            ROOT / "coord" / "controllers" / "qp" / "README.md",
            ROOT / "coord" / "controllers" / "cbf_mpc" / "README.md"]
    for doc in docs:
        text = doc.read_text(encoding="utf-8")
        assert not re.search(r"\d\d:\d\d UTC|load average", text), doc
    assert len((ROOT / "results" / "README.md").read_bytes()) <= 12_500
    solvers_text = (ROOT / "solvers" / "README.md").read_text(encoding="utf-8")
    assert "## The QPs of VPFM-QP" not in solvers_text and "CBF-MPC" not in solvers_text


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_the_docs_anchors_name_headings_of_their_targets():
    for doc in (README, ROOT / "results" / "README.md", ROOT / "scenarios" / "paper" / "README.md"):
        for target, anchor in re.findall(r"\]\(([^)#\s]*\.md)#([^)]+)\)", doc.read_text()):
            text = (doc.parent / target).read_text(encoding="utf-8")
            slugs = {_slug(h) for h in re.findall(r"^#+ (.+)$", text, re.MULTILINE)}
            assert anchor in slugs, f"{doc.name}: {target}#{anchor}"
