"""`coord report`: tables, figures and README.md's generated section, from the store alone."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from coord import cli
from coord.analysis import figures, labels, tables
from coord.analysis.reproduction import BEGIN, END, header, splice
from coord.experiments.store.results import ResultStore
from coord.sim.record import episode_metrics

ROOT = Path(__file__).resolve().parents[1]


def _rec(outcome: str, steps: int, seed: int, ratio: float = 1.3) -> dict:
    rec = episode_metrics(outcome=outcome, steps=steps, dt=0.1,
                          converged_final=np.array([outcome == "converged"] * 2),
                          path_length=np.array([ratio, 2 * ratio]),
                          straight_distance=np.array([1.0, 2.0]),
                          first_arrival_step=np.array([steps - 1, steps - 1]),
                          controller_seconds=np.full(steps, 1e-3), min_clearance=0.01)
    return {**rec, "seed": seed}


def _fill(db: Path) -> None:
    outcomes = ["converged"] * 7 + ["deadlock"] * 2 + ["collision"]
    with ResultStore(db) as st:
        for run, outcome in enumerate(outcomes):
            for method, params in (("vpfm", {"radius": 0.9}), ("vpf", {"radius": 0.9}),
                                   ("vpfm", {"radius": 0.9, "accel_max": 10.0,
                                             "alpha_max": 10.0})):
                settings = {"method": method, "scenario": params, "config": {}}
                st.put("table1", "table1", f"{method}-{sorted(params.items())}-{run}", method,
                       params, settings, run, 100 + run,
                       _rec(outcome if method != "vpf" else "converged", 200 + run, 100 + run))
        st.put("table3", "table3", "vpfm-table3-0", "vpfm", {},
               {"method": "vpfm", "scenario": {}, "config": {}}, 0, 5, _rec("deadlock", 50, 5))


def test_report_writes_tables_figures_and_keeps_the_hand_written_readme(tmp_path, capsys):
    db, out = tmp_path / "r.db", tmp_path / "out"
    _fill(db)
    out.mkdir()
    (out / "README.md").write_text("# Findings\n\nhand-written\n")
    assert cli.main(["report", "--db", str(db), "--out", str(out)]) == 0
    for tid in ("table1", "table3"):
        assert (out / f"{tid}.md").read_text().startswith("### Table I")
        for name in figures.FIGURES:
            png = out / "figures" / f"{tid}_{name}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    text = (out / "README.md").read_text()
    assert text.startswith("# Findings\n\nhand-written\n") and text.count(BEGIN) == 1
    assert "![table1 outcomes](figures/table1_outcomes.png)" in text
    assert "10 distinct episode seeds" in text
    assert cli.main(["report", "--db", str(db), "--out", str(out)]) == 0  # idempotent
    assert (out / "README.md").read_text() == text
    # the CSV's numbers are the store's
    with open(out / "table1.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    vpfm = next(r for r in rows if r["method"] == "vpfm" and r["param_accel_max"] == "")
    assert (int(vpfm["n"]), float(vpfm["scr"]), float(vpfm["dead"])) == (10, 0.7, 0.2)


def test_report_on_a_missing_db_is_one_error_line(tmp_path, capsys):
    assert cli.main(["report", "--db", str(tmp_path / "none.db"), "--out", str(tmp_path)]) == 2
    assert "no such results database" in capsys.readouterr().err


def test_splice_replaces_only_the_generated_section():
    old = f"head\n{BEGIN}\nold\n{END}\ntail\n"
    assert splice(old, f"{BEGIN}\nnew\n{END}") == f"head\n{BEGIN}\nnew\n{END}\ntail\n"
    assert splice("head\n", "GEN") == "head\n\nGEN\n"


def test_config_tags_and_paired_seeds():
    key = "radius_m"
    assert labels.config_tag({"radius": 0.4}, key) == "paper eqs"
    assert labels.config_tag({"radius": 0.4, "accel_max": 10.0, "alpha_max": 10.0},
                              key) == "accel 10"
    code = {"accel_max": 10.0, "alpha_max": 10.0, "vpf.code_output_filter": True,
            "vpf.stop_when_converged": True, "vpf.repulsion_from": "nearest"}
    assert labels.config_tag(code, key) == "public code"
    conv = [{"outcome": "converged", "seed": s} for s in range(30)]
    other = [{"outcome": "converged" if s % 2 else "deadlock", "seed": s} for s in range(30)]
    few = [{"outcome": "converged", "seed": 1}]
    seeds, chosen = figures.paired_seeds([{"records": conv}, {"records": other},
                                          {"records": few}])
    assert seeds == set(range(1, 30, 2)) and len(chosen) == 2  # 1 run: left out
    seeds, chosen = figures.paired_seeds([{"records": conv}, {"records": conv[:20]}])
    assert seeds == set(range(30)) and len(chosen) == 1  # fewer runs than the most: left out
    shares = figures.outcome_shares(other)
    assert shares["converged"][0] == 0.5 and shares["collision"][:2] == (0.0, 0.0)
    assert figures.paper_shares({"coll": 1, "dead": 4}) == pytest.approx(
        {"converged": 0.95, "deadlock": 0.04, "collision": 0.01})


def test_committed_tables_equal_the_stores_numbers(tmp_path):
    """results/table*.csv is what `coord report` makes of results/results.db (rerun it after
    a sweep)."""
    db = tmp_path / "results.db"
    shutil.copy(ROOT / "results" / "results.db", db)
    with ResultStore(db) as st:
        for tid in st.tables():
            groups = tables.group_records(st.records(table=tid))
            with open(ROOT / "results" / f"{tid}.csv", encoding="utf-8") as fh:
                committed = list(csv.DictReader(fh))
            assert len(committed) == len(groups), f"{tid}: rerun coord report"
            for g, row in zip(groups, committed):
                ours = tables.csv_row(g)
                assert row["params"] == ours["params"]
                for field in ("n", "scr", "coll", "dead", "rcr", "dist_ratio_mean",
                              "t_conv_mean"):
                    if ours[field] is None:
                        assert row[field] == ""
                    else:
                        assert float(row[field]) == pytest.approx(float(ours[field]), rel=1e-12)


def test_rows_from_a_modified_or_unknown_tree_are_flagged_per_table():
    rows = [{"method": "vpfm", "params": {"radius": 0.1}, "key": f"k{i}", "git_rev": rev,
             "record": _rec("converged", 100, i)}
            for i, rev in enumerate(["1f0a05a", "1f0a05a+dirty", None])]
    groups = tables.group_records(rows)
    assert groups[0]["n_dirty"] == 2
    assert "**2 rows from a modified or unknown tree**" in header({"table1": groups})
    assert "modified" not in header({"table1": tables.group_records(rows[:1])})


def test_variants_get_their_own_figures_beside_the_papers_configuration(tmp_path):
    db, out = tmp_path / "r.db", tmp_path / "out"
    _fill(db)
    assert cli.main(["report", "--db", str(db), "--out", str(out)]) == 0
    groups = tables.group_records(ResultStore(db, create=False).records(table="table1"))
    sets = figures.figure_sets(groups, "radius_m")
    main = {(g["method"], labels.config_tag(g["params"], "radius_m")) for g in sets[""]}
    assert main == {("vpfm", "paper eqs"), ("vpf", "paper eqs")}  # the accel variant is out
    variants = {(g["method"], labels.config_tag(g["params"], "radius_m"))
                for g in sets[figures.VARIANTS]}
    assert variants == {("vpfm", "paper eqs"), ("vpfm", "accel 10")}  # beside its reference
    for name in figures.FIGURES:
        assert (out / "figures" / f"table1_{name}_variants.png").stat().st_size > 5000
        assert not (out / "figures" / f"table3_{name}_variants.png").exists()  # none there
    text = (out / "README.md").read_text()
    assert "[outcomes](figures/table1_outcomes_variants.png)" in text
    assert "table3_outcomes_variants" not in text
