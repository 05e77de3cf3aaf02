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
