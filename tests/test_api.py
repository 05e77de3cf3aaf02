"""The Python API: the README's example runs as written, `coord.results` holds the store's
rows, and plugins of the user's own register, run in sweeps on every executor, and key their
episodes by their source."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import coord
from coord.experiments.store.results import ResultStore

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def _readme_block() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.search(r"```python\n(.*?)```", text, re.DOTALL).group(1)


def test_the_readme_api_example_is_the_example_file_and_runs(tmp_path):
    script = (EXAMPLES / "api.py").read_text(encoding="utf-8")
    assert _readme_block() in script
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    run = subprocess.run([sys.executable, str(EXAMPLES / "api.py")], cwd=tmp_path, env=ENV,
                         capture_output=True, text=True, timeout=240, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines()[0] in ("converged", "deadlock", "collision")
    assert "vpfm" in run.stdout and "vpf" in run.stdout


def test_results_has_one_row_per_stored_episode(tmp_path):
    exp = coord.Experiment(name="api", scenario=str(ROOT / "scenarios/antipodal.toml"),
                           methods=["vpfm", "vpf"], runs=2, seed=3,
                           grid={"radius": [0.3], "t_max": [20.0]})
    db = tmp_path / "api.db"
    res = coord.sweep(exp, db=db, progress=False)
    assert res.run == 4
    df = coord.results(db)
    with ResultStore(db, create=False) as store:
        rows = store.records()
    assert len(df) == len(rows) == 4
    for (_, got), row in zip(df.sort_values(["method", "run"]).iterrows(),
                             sorted(rows, key=lambda r: (r["method"], r["run"]))):
        assert (got["method"], got["run"], got["seed"], got["key"]) == \
            (row["method"], row["run"], row["seed"], row["key"])
        assert got["outcome"] == row["record"]["outcome"]
        assert got["steps"] == row["record"]["steps"]
        assert got["param.radius"] == row["params"]["radius"]
        assert got["platform.class"] == row["record"]["platform"]["class"]
    assert coord.sweep(exp, db=db, progress=False).stored == 4  # the same keys as a file's


def test_run_episode_resolves_keys_as_the_cli_does():
    sc = coord.load_scenario(ROOT / "scenarios/antipodal.toml", radius=0.3, n_robots=4,
                             t_max=2.0)
    ep = coord.run_episode(sc, "vpfm", seed=2, preset="public_code", accel_max=5.0)
    assert ep.world.accel_max == 5.0  # an explicit scenario key wins over the preset's 10
    assert coord.run_episode(sc, "vpfm", seed=2, preset="public_code").world.accel_max == 10.0
    with pytest.raises(coord.CoordError, match="unknown key 'nope'"):
        coord.run_episode(sc, "vpfm", seed=2, nope=1)


def _plugin_tree(tmp_path: Path) -> Path:
    for name in ("straight.py", "straight.toml"):
        shutil.copy(EXAMPLES / "plugins" / name, tmp_path / name)
    text = (tmp_path / "straight.toml").read_text()
    (tmp_path / "straight.toml").write_text(
        text.replace('"../../scenarios/antipodal.toml"', f'"{ROOT}/scenarios/antipodal.toml"'))
    return tmp_path / "straight.toml"


def _sweep(exp: Path, db: Path, *extra: str) -> str:
    run = subprocess.run([sys.executable, "-m", "coord.cli", "sweep", str(exp), "--db", str(db),
                          "--no-table", *extra], env=ENV, capture_output=True, text=True,
                         timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    return run.stderr


def test_a_plugin_controller_runs_in_a_sweep_and_its_edit_reruns_only_its_episodes(tmp_path):
    exp = _plugin_tree(tmp_path)
    db = tmp_path / "p.db"
    assert "6 episodes run, 0 already stored" in _sweep(exp, db, "--jobs", "2")
    assert "0 episodes run, 6 already stored" in _sweep(exp, db, "--jobs", "2")
    module = tmp_path / "straight.py"
    module.write_text(module.read_text().replace("gain * error", "gain * 0.5 * error"))
    assert "3 episodes run, 3 already stored" in _sweep(exp, db, "--jobs", "2")
    with ResultStore(db, create=False) as store:
        keyed = [r["settings"].get("plugins") for r in store.records(method="straight")]
        plain = [r["settings"].get("plugins") for r in store.records(method="vpfm")]
    assert all(k and set(k) == {"straight"} for k in keyed) and plain == [None] * 3
    assert len({k["straight"] for k in keyed}) == 2  # the old source and the edited one


@pytest.mark.parametrize("example", ["lateral", "line_swap"])
def test_the_block_and_family_examples_run(tmp_path, example):
    db = tmp_path / "e.db"
    assert "2 episodes run" in _sweep(EXAMPLES / "plugins" / f"{example}.toml", db)


def test_a_plugin_that_fails_or_registers_twice_is_one_line(tmp_path, capsys):
    from coord import cli

    (tmp_path / "broken_plugin.py").write_text("raise RuntimeError('broken on purpose')\n")
    (tmp_path / "twice_plugin.py").write_text(
        "import coord\nfrom coord.controllers.ds.vpfm import VPFMConfig\n\n"
        "@coord.register_controller('vpfm', VPFMConfig)\nclass Again:\n    pass\n")
    for name, words in (("broken_plugin", "broken on purpose"),
                        ("twice_plugin", "already registered")):
        exp = tmp_path / f"{name}.toml"
        exp.write_text(f'name = "x"\nscenario = "{ROOT}/scenarios/antipodal.toml"\n'
                       f'plugins = ["{name}"]\nmethods = ["vpfm"]\nruns = 1\nseed = 1\n')
        assert cli.main(["sweep", str(exp), "--db", str(tmp_path / "r.db")]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and words in err and "plugins" in err, err
