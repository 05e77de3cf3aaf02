"""Tests for coord.analysis.tables: paper tables, Markdown layout, CSV."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from coord.analysis.labels import method_display
from coord.analysis.metrics import aggregate
from coord.analysis.paper_tables import PAPER_TABLES_PATH, load_paper_tables
from coord.analysis.tables import group_records, markdown_table, write_csv
from coord.errors import CoordError
from coord.sim.record import episode_metrics

VERSIONS = {"python": "3.11.9", "numpy": "2.0.0", "scipy": "1.14.0", "shapely": "2.0.6",
            "python-fcl": "0.7.0.6", "coord": "0.1.0"}


def _rec(outcome: str, steps: int, ratio: float = 1.2, tpi: float = 0.0008) -> dict:
    return episode_metrics(outcome=outcome, steps=steps, dt=0.1,
                           converged_final=np.array([outcome == "converged"] * 2),
                           path_length=np.array([ratio, 2 * ratio]),
                           straight_distance=np.array([1.0, 2.0]),
                           first_arrival_step=np.array([steps - 1, steps - 1]),
                           controller_seconds=np.full(steps, tpi), min_clearance=0.01)


def _rows(method: str, params: dict, recs: list[dict]) -> list[dict]:
    return [{"experiment": "t", "method": method, "params": params, "run": i, "seed": i,
             "record": r, "versions": VERSIONS, "git_rev": "abc1234"}
            for i, r in enumerate(recs)]


@pytest.fixture(scope="module")
def paper() -> dict:
    return load_paper_tables(PAPER_TABLES_PATH)


def test_paper_tables_file(paper: dict) -> None:
    assert set(paper) == {"table1", "table2", "table3", "table4", "table5"}
    vpfm = [r for r in paper["table1"]["row"] if r["method"] == "vpfm" and r["radius_m"] == 0.1]
    assert vpfm == [{"radius_m": 0.1, "density_pct": 0.22, "method": "vpfm", "scr": 100,
                     "coll": 0, "dead": 0, "t_conv": [20.2, 1.5], "dist_ratio": [123, 4],
                     "tpi": [0.141, 0.007]}]
    assert paper["table3"].get("key") is None and len(paper["table3"]["row"]) == 4


def test_table1(paper: dict) -> None:
    vpfm = [_rec("converged", s, ratio=1.2 + 0.01 * (s % 5)) for s in range(190, 215)]
    vpfm += [_rec("collision", 50)]
    rows = _rows("vpfm", {"radius": 0.1, "n_robots": 10}, vpfm)
    rows += _rows("vpfm_qp", {"radius": 0.1, "n_robots": 10}, [_rec("converged", 100)] * 3)
    rows += _rows("my_method", {"radius": 0.5}, [_rec("deadlock", 30)])
    groups = group_records(rows)
    agg = aggregate(vpfm)
    md = markdown_table("table1", groups, paper, date="2024-01-02")
    lines = md.splitlines()
    assert lines[0] == "### Table I: Antipodal position switching of 10 regular polygons"
    head = next(ln for ln in lines if ln.startswith("| Radius"))
    assert head.split(" | ")[:4] == ["| Radius [m]", "Density [%]", "Method", "n"]
    assert "SCR [%]" in head and "RCR [%]" not in head and "TPI [s]" in head
    row = next(ln for ln in lines if "| VPFM |" in ln and ln.startswith("| 0.1 "))
    cells = [c.strip() for c in row.strip("|").split("|")]
    lo, hi = agg["scr_ci"]
    assert cells[:4] == ["0.1", "0.22", "VPFM", "26"]
    assert cells[4] == f"{100 * 25 / 26:.0f} [{100 * lo:.0f}-{100 * hi:.0f}] (100)"
    assert cells[5].endswith("(0)") and cells[6] == "0 [0-13] (0)"
    t_mean, t_std = agg["t_conv"]
    assert cells[7] == f"{t_mean:.1f} ± {t_std:.1f} (20.2 ± 1.5)"
    d_mean, d_std = agg["dist_ratio"]
    assert cells[8] == f"{100 * d_mean:.0f} ± {100 * d_std:.0f} (123 ± 4)"
    assert cells[9] == "0.0008 (0.141)"
    # paper rows of methods we did not run are left out; ours-only rows and unknown methods
    assert not any("| Polytopic-VO |" in ln for ln in lines)
    qp = next(ln for ln in lines if "| VPFM-QP |" in ln)
    assert qp.startswith("| 0.1 | 0.22 | VPFM-QP | 3 | 100 [44-100] (-) |")
    mine = next(ln for ln in lines if "| my_method |" in ln)
    assert mine.startswith("| 0.5 | - | my_method | 1 | 0 [0-79] (-) | 0 [0-79] (-) |")
    assert "- (-)" in mine
    # ordering: paper order within radius 0.1, ours-only after paper methods, then 0.9, 0.5
    order = [ln.split(" | ")[2] for ln in lines if ln.startswith("| 0.")]
    assert order == ["VPFM", "VPFM-QP", "VPFM", "my_method"]  # VPFM at 0.9: paper only
    footer = lines[-1]
    assert "2024-01-02" in footer and "abc1234" in footer and "CPU" in footer
    assert "numpy 2.0.0" in footer and "python-fcl 0.7.0.6" in footer


def test_table2_and_table3(paper: dict) -> None:
    recs = [_rec("converged", 110), _rec("deadlock", 300)]
    groups = group_records(_rows("vpfm", {"radius": 0.4}, recs))
    md = markdown_table("table2", groups, paper["table2"], date="x")
    head = next(ln for ln in md.splitlines() if ln.startswith("| Radius"))
    assert head.index("RCR [%]") < head.index("SCR [%]")
    row = next(ln for ln in md.splitlines() if ln.startswith("| 0.4 | 21.94 | VPFM |"))
    assert "| 2 | 50.0 (96.6) | 50 [9-91] (-) | 0 [0-66] (1) | 50 [9-91] (4) |" in row
    assert "11.0 ± 0.0 (22.0 ± 7.8)" in row
    groups3 = group_records(_rows("vpfm", {"scene": "assembly"}, recs)
                            + _rows("vpfm", {"scene": "assembly2"}, recs[:1]))
    md3 = markdown_table("table3", groups3, paper, date="x")
    assert md3.startswith("### Table III: Auto-assembly")
    vp = [ln for ln in md3.splitlines() if ln.startswith("| VPFM")]
    assert [ln.split(" | ")[0] for ln in vp] == ["| VPFM (scene=assembly)",
                                                 "| VPFM (scene=assembly2)"]
    assert "(96.1)" in vp[0] and "(28.0 ± 13.6)" in vp[0]
    named = group_records(_rows("vpfm", {"accel_max": 10.0, "vpfm.combine": "angle",
                                         "vpfm.radial_basis": True}, recs)
                          + _rows("vpfm", {}, recs))
    labels = [ln.split(" | ")[0] for ln in markdown_table("table3", named, paper, date="x")
              .splitlines() if ln.startswith("| VPFM")]
    # the method's own keys lose their prefix, a switch that is on is named alone
    assert sorted(labels) == ["| VPFM", "| VPFM (accel_max=10.0, combine=angle, radial_basis)"]
    clash = group_records(_rows("cbf_mpc", {"dt": 0.05, "cbf_mpc.dt": 0.1}, recs)
                          + _rows("cbf_mpc", {}, recs))
    label = next(ln for ln in markdown_table("table3", clash, paper, date="x").splitlines()
                 if "CBF-MPC (" in ln).split(" | ")[0]
    assert label.endswith("(cbf_mpc.dt=0.1, dt=0.05)")  # a scenario key of that name: kept
    md4 = markdown_table("table4", group_records(
        _rows("vpfm", {"attractors": "dynamic"}, recs)), paper, date="x")
    head4 = next(ln for ln in md4.splitlines() if ln.startswith("| Attractors"))
    assert head4.endswith("| SCR [%] | Coll. [%] | Dead. [%] |")
    assert "| dynamic | VPFM | 2 | 50 [9-91] (91) |" in md4


def test_method_display() -> None:
    assert method_display("safe_hdsm") == "Safe-HDSM"
    assert method_display("cbf_mpc") == "CBF-MPC"
    assert method_display("whatever") == "whatever"


def test_write_csv(tmp_path: Path) -> None:
    rows = _rows("vpfm", {"radius": 0.1}, [_rec("converged", 100), _rec("collision", 40)])
    rows += _rows("dsm", {"radius": 0.9, "k": 2}, [_rec("deadlock", 10)])
    path = tmp_path / "out" / "table.csv"
    write_csv(group_records(rows), path)
    with open(path, newline="") as fh:
        got = list(csv.DictReader(fh))
    assert [g["method"] for g in got] == ["dsm", "vpfm"]
    assert got[1]["params"] == '{"radius":0.1}' and got[1]["param_radius"] == "0.1"
    assert got[1]["param_k"] == "" and got[0]["param_k"] == "2"
    assert float(got[1]["scr"]) == 0.5 and got[1]["n"] == "2"
    assert float(got[1]["t_conv_mean"]) == pytest.approx(10.0) and got[0]["t_conv_mean"] == ""
    assert float(got[0]["dead_lo"]) == pytest.approx(0.2065, abs=1e-3)
    assert float(got[0]["dead_hi"]) == 1.0


BAD_TOML = {
    "syntax": ("[table1\ntitle = 'x'\n", None),
    "no_title": ("[table1]\nkey = 'radius_m'\n", "table1.title"),
    "rate": ("[t]\ntitle='x'\n[[t.row]]\nmethod='vpfm'\nscr=150\n", "t.row[0].scr"),
    "stat": ("[t]\ntitle='x'\n[[t.row]]\nmethod='vpfm'\ntpi=[0.1]\n", "t.row[0].tpi"),
    "method": ("[t]\ntitle='x'\n[[t.row]]\nscr=10\n", "t.row[0].method"),
    "key": ("[t]\ntitle='x'\nkey='radius_m'\n[[t.row]]\nmethod='a'\n", "t.row[0].radius_m"),
    "row": ("[t]\ntitle='x'\nrow=3\n", "t.row"),
    "table": ("t = 3\n", "t"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_malformed_paper_tables(tmp_path: Path, case: str) -> None:
    text, field = BAD_TOML[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(CoordError) as err:
        load_paper_tables(path)
    assert err.value.file == str(path) and err.value.field == field


def test_missing_paper_tables(tmp_path: Path) -> None:
    with pytest.raises(CoordError) as err:
        load_paper_tables(tmp_path / "nope.toml")
    assert err.value.file == str(tmp_path / "nope.toml")


def test_table5_rows_are_the_use_case_of_the_runs_parameters(paper: dict) -> None:
    recs = [_rec("converged", 100), _rec("collision", 40)]
    groups = group_records(_rows("vpfm", {"layout": "random", "disturbances": "random"}, recs)
                           + _rows("vpfm", {"layout": "random", "disturbances": "none"}, recs)
                           + _rows("vpfm", {"attractors": "dynamic"}, recs[:1]))
    md = markdown_table("table5", groups, paper, date="x")
    head = next(ln for ln in md.splitlines() if ln.startswith("| Use case"))
    assert head.endswith("| SCR [%] | TPI [s] |")  # the paper's columns
    lines = [ln for ln in md.splitlines() if ln.startswith(("| room", "| clear"))]
    assert [ln.split(" | ")[0] for ln in lines] == [
        "| room_reconfiguration", "| room_reconfiguration_disturbed", "| clearing_the_way"]
    assert "| 50 [9-91] (100) |" in lines[1] and "| 100 [21-100] (100) |" in lines[2]


def test_a_list_setting_is_labelled_by_its_change_from_the_default():
    from coord.analysis.labels import config_default, list_change

    default = config_default("vpfm_qp", "constraints")
    assert "robots" in default
    lane = [*default[:3], {"name": "user_lane", "look_ahead": 2.0}, *default[3:]]
    assert list_change(lane, default) == "+user_lane(look_ahead=2.0)"
    assert list_change([e for e in default if e != "walls"] + ["accel"], default) == \
        "+accel -walls"
    assert list_change(list(reversed(default)), default) is None  # order only: full list shown
    assert list_change("robots", default) is None
    assert config_default("vpfm_qp", "no_such_key") is None
