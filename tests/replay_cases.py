"""The stored episodes of results/results.db that the replay tests run again, and how.

Run as a script (`python tests/replay_cases.py`) it adds this machine class's records of these
episodes to `tests/data/replay_records.json`, the reference that `test_replay.py` compares
with exactly on a machine of that class (`coord.experiments.provenance`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from coord.sim.record import TIMING_KEYS

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = Path(__file__).resolve().parent / "data" / "replay_records.json"
TIMING = set(TIMING_KEYS)
# DSM under preset public_code at r = 0.1 (the code's emergency push), its keys spelled out
DSM_CODE = {"radius": 0.1, "accel_max": 10.0, "alpha_max": 10.0, "omega_max": 1.5,
            "dsm.distance": "public_code", "dsm.accel_in_output": True,
            "dsm.code_output_filter": True, "dsm.combine": "angle", "dsm.emergency_gamma": 1.01,
            "dsm.emergency_push": "public_code", "dsm.fusion_weights": "public_code",
            "dsm.modulation_cutoff": 1.5, "dsm.neighbor_velocity": "public_code",
            "dsm.no_tail_effect": True, "dsm.radial_basis": True, "dsm.stop_tolerance": 0.03,
            "dsm.stop_when_converged": True}
SAFE_HDSM_CODE = {"radius": 0.4, "accel_max": 10.0, "alpha_max": 10.0, "omega_max": 1.5,
                  "safe_hdsm.distance": "public_code",
                  "safe_hdsm.accel_in_output": True, "safe_hdsm.code_output_filter": True,
                  "safe_hdsm.fusion_weights": "public_code", "safe_hdsm.stop_tolerance": 0.03,
                  "safe_hdsm.combine": "angle", "safe_hdsm.modulation_cutoff": 1.5,
                  "safe_hdsm.neighbor_velocity": "public_code", "safe_hdsm.no_tail_effect": True,
                  "safe_hdsm.radial_basis": True, "safe_hdsm.safety": "public_code",
                  "safe_hdsm.stop_when_converged": True}
CASES = [("table1", "vpfm", {"radius": 0.1}, "antipodal.toml"),
         ("table2", "vpfm", {"radius": 0.1}, "dense_hexagons.toml"),
         ("table2", "vpf", {"radius": 0.1}, "dense_hexagons.toml"),
         ("table2", "vpfm", {"radius": 0.4}, "dense_hexagons.toml"),
         ("table2", "safe_hdsm", SAFE_HDSM_CODE, "dense_hexagons.toml"),
         ("table1", "dsm", DSM_CODE, "antipodal.toml"),
         ("table2", "dsm", DSM_CODE, "dense_hexagons.toml"),
         ("table3", "vpfm", {}, "auto_assembly.toml"),
         ("table2", "vpfm_qp", {"radius": 0.4}, "dense_hexagons.toml"),
         ("table4", "vpfm_qp", {"attractors": "dynamic", "vpfm_qp.constraints": [
             "robots", "walls", "user", {"look_ahead": 2.0, "name": "user_lane"}, "omega",
             "speed"]}, "clear_way.toml")]


def explicit(params: dict[str, Any]) -> dict[str, Any]:
    """Stored parameters without the preset's name (its keys are stored spelled out)."""
    return {k: v for k, v in params.items() if not k.endswith(".preset")}


def stored_rows(store: Any, case: tuple) -> list[dict[str, Any]]:
    """The case's stored episodes (one configuration of one experiment table), one row per
    episode key, by experiment and run index."""
    experiment, method, params, _ = case
    rows = sorted((r for r in store.records(method=method, table=experiment)
                   if explicit(r["params"]) == params),
                  key=lambda r: (r["experiment"], r["run"]))
    return list({r["key"]: r for r in reversed(rows)}.values())[::-1]


def replay(case: tuple, seed: int) -> dict[str, Any]:
    """The case's episode of `seed` run again, as a sweep's worker runs it."""
    from coord.experiments.run import run_episode
    from coord.sim import scenarios

    _, method, params, scenario = case
    prefix = f"{method}."
    ctrl = {k.removeprefix(prefix): v for k, v in params.items() if k.startswith(prefix)}
    scen = {k: v for k, v in params.items() if not k.startswith(prefix)}
    sc = scenarios.load(ROOT / "scenarios" / scenario, scen)
    return run_episode(sc, method, seed, ctrl).record


def comparable(record: dict[str, Any]) -> dict[str, Any]:
    """A record without what varies between two runs of one episode on one machine class
    (timings, the solver's times, the provenance)."""
    out = {k: v for k, v in record.items() if k not in TIMING and k != "platform"}
    if isinstance(out.get("solver"), dict):
        out["solver"] = {k: v for k, v in out["solver"].items() if not k.endswith("_s")}
    return out


def main() -> int:
    from coord.experiments.provenance import platform_info
    from coord.experiments.store.results import ResultStore

    info = platform_info()
    reference = json.loads(REFERENCE.read_text()) if REFERENCE.is_file() else {}
    records = {}
    with ResultStore(ROOT / "results" / "results.db", create=False) as store:
        for case in CASES:
            row = stored_rows(store, case)[0]
            records[row["key"]] = comparable(replay(case, row["seed"]))
            print(case[0], case[1], row["key"][:12], records[row["key"]]["outcome"], flush=True)
    reference[info["class"]] = {"platform": info, "records": records}
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps(reference, indent=1, sort_keys=True) + "\n")
    print(f"machine class {info['class']} written to {REFERENCE}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
