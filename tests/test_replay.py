"""`coord` behaves as before on the same inputs: stored episodes of results/results.db run
again give the same record (timing fields aside)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from coord.harness.store import ResultStore
from coord.sim import scenarios
from coord.sim.loop import run_episode

ROOT = Path(__file__).resolve().parents[1]
TIMING = {"tpi_s", "tpi_std_s"}
# DSM under preset public_code at r = 0.1 (the code's emergency push), its keys spelled out
DSM_CODE = {"radius": 0.1, "accel_max": 10.0, "alpha_max": 10.0, "dsm.accel_in_output": True,
            "dsm.code_output_filter": True, "dsm.combine": "angle", "dsm.emergency_gamma": 1.01,
            "dsm.emergency_push": "code", "dsm.fusion_weights": "code",
            "dsm.modulation_cutoff": 1.5, "dsm.neighbor_velocity": "code",
            "dsm.no_tail_effect": True, "dsm.radial_basis": True, "dsm.stop_tolerance": 0.03,
            "dsm.stop_when_converged": True}
CASES = [("table1", "vpfm", {"radius": 0.1}, "antipodal.toml"),
         ("table2", "vpfm", {"radius": 0.1}, "dense_hexagons.toml"),
         ("table2", "vpf", {"radius": 0.1}, "dense_hexagons.toml"),
         ("table2", "vpfm", {"radius": 0.4}, "dense_hexagons.toml"),
         ("table2", "safe_hdsm", {"radius": 0.4, "accel_max": 10.0, "alpha_max": 10.0,
                                  "safe_hdsm.accel_in_output": True,
                                  "safe_hdsm.code_output_filter": True,
                                  "safe_hdsm.fusion_weights": "code",
                                  "safe_hdsm.stop_tolerance": 0.03,
                                  "safe_hdsm.combine": "angle",
                                  "safe_hdsm.modulation_cutoff": 1.5,
                                  "safe_hdsm.neighbor_velocity": "code",
                                  "safe_hdsm.no_tail_effect": True,
                                  "safe_hdsm.radial_basis": True, "safe_hdsm.safety": "code",
                                  "safe_hdsm.stop_when_converged": True}, "dense_hexagons.toml"),
         ("table1", "dsm", DSM_CODE, "antipodal.toml"),
         ("table2", "dsm", DSM_CODE, "dense_hexagons.toml"),
         ("table3", "vpfm", {}, "auto_assembly.toml"),
         ("table2", "vpfm_qp", {"radius": 0.4}, "dense_hexagons.toml"),
         ("table4", "vpfm_qp", {"attractors": "dynamic", "vpfm_qp.constraints": [
             "robots", "walls", "user", {"look_ahead": 2.0, "name": "user_lane"}, "omega",
             "speed"]}, "clear_way.toml")]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    db = tmp_path_factory.mktemp("replay") / "results.db"
    shutil.copy(ROOT / "results" / "results.db", db)  # read-only use of the committed store
    with ResultStore(db) as st:
        yield st


def explicit(params: dict) -> dict:
    """Stored parameters without the preset's name (its keys are stored spelled out)."""
    return {k: v for k, v in params.items() if not k.endswith(".preset")}


@pytest.mark.parametrize("experiment,method,params,scenario", CASES)
def test_a_stored_episode_runs_again_to_the_same_record(store, experiment, method, params,
                                                        scenario):
    row = next(r for r in store.records(method=method, table=experiment)
               if explicit(r["params"]) == params)
    prefix = f"{method}."
    ctrl = {k.removeprefix(prefix): v for k, v in params.items() if k.startswith(prefix)}
    scen = {k: v for k, v in params.items() if not k.startswith(prefix)}
    sc = scenarios.load(ROOT / "scenarios" / scenario, scen)
    record = run_episode(sc, method, row["seed"], ctrl).record
    stored = row["record"]
    assert set(stored) <= set(record)  # fields added later are fine
    for key, value in stored.items():
        if key in TIMING:
            continue
        if key == "solver":  # the solver calls' summary, its times (keys *_s) aside
            value = {k: v for k, v in value.items() if not k.endswith("_s")}
            assert {k: v for k, v in record[key].items() if not k.endswith("_s")} == value
        elif isinstance(value, float):
            assert record[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        else:
            assert record[key] == value, key
