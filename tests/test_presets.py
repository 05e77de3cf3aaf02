"""Named presets: expansion to explicit keys (controller and scenario), explicit keys winning,
stored parameters explicit, table labels naming the preset, bad names; and `coord methods`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coord import cli, presets
from coord.analysis import tables
from coord.controllers import base as controllers
from coord.controllers import make_controller
from coord.errors import CoordError
from coord.experiments.store.results import ResultStore
from coord.experiments.sweep import jobs, load_experiment, sweep

ROOT = Path(__file__).resolve().parents[1]

# The 26 lines table2_public_code.toml and table3_public_code.toml repeated before the preset
# (the public code's departures per method and its acceleration limits), plus DSM's push and
# the code's Gamma and the angular speed limit, found running the code side by side.
CODE_MODULATION = {"no_tail_effect": True, "modulation_cutoff": 1.5, "radial_basis": True,
                   "neighbor_velocity": "public_code", "combine": "angle"}
CODE_OUTPUT = {"fusion_weights": "public_code", "code_output_filter": True, "accel_in_output": True,
               "stop_when_converged": True, "stop_tolerance": 0.03}
WRITTEN_OUT = {
    "vpfm": {**CODE_MODULATION, "repulsion_from": "nearest", **CODE_OUTPUT,
             "distance": "public_code"},
    "vpf": {"repulsion_from": "nearest", **CODE_OUTPUT, "distance": "public_code"},
    "dsm": {**CODE_MODULATION, **CODE_OUTPUT, "emergency_gamma": 1.01, "emergency_push": "public_code",
            "distance": "public_code"},
    "safe_hdsm": {**CODE_MODULATION, "safety": "public_code", **CODE_OUTPUT,
                  "distance": "public_code"},
}
SCENARIO = {"accel_max": 10.0, "alpha_max": 10.0, "omega_max": 1.5}


@pytest.mark.parametrize("method", sorted(WRITTEN_OUT))
def test_public_code_expands_to_the_keys_the_experiment_files_wrote_out(method):
    keys, scen = presets.expand(method, {"preset": "public_code"})
    assert presets.strip(keys) == WRITTEN_OUT[method]
    assert scen == SCENARIO
    cfg = make_controller(method, {"preset": "public_code"}).cfg
    for k, v in WRITTEN_OUT[method].items():
        assert getattr(cfg, k) == v


def test_an_explicit_key_beside_a_preset_wins():
    keys, _ = presets.expand("dsm", {"preset": "public_code", "combine": "linear"})
    assert keys["combine"] == "linear" and keys["no_tail_effect"] is True
    assert make_controller("dsm", {"preset": "public_code", "emergency_gamma": None}
                           ).cfg.emergency_gamma is None


def test_the_experiment_files_use_the_preset():
    for table in ("table2", "table3"):
        exp, scen = load_experiment(ROOT / f"scenarios/paper/{table}_public_code.toml")
        assert all(p == {"preset": "public_code"} for p in exp.method_params.values())
        for job in jobs(exp, scen, runs=1):
            assert all(job.overrides[k] == v for k, v in SCENARIO.items())
            assert job.method_params == {"preset": "public_code",
                                         **WRITTEN_OUT[job.method]}


def _experiment(tmp_path, body):
    path = tmp_path / "exp.toml"
    path.write_text(f'name = "tiny"\nscenario = "{ROOT / "scenarios/antipodal.toml"}"\n'
                    f'runs = 1\nseed = 3\n{body}')
    return path


def test_stored_parameters_are_explicit_and_the_label_names_the_preset(tmp_path):
    path = _experiment(tmp_path, 'methods = ["dsm"]\n[grid]\nt_max = [0.5]\n'
                       'accel_max = [5.0]\n[method_params.dsm]\npreset = "public_code"\n'
                       'combine = "linear"\n')
    with ResultStore(tmp_path / "r.db") as store:
        sweep(path, store, progress=False)
        rows = store.records("tiny")
    params = rows[0]["params"]
    assert params["dsm.emergency_gamma"] == 1.01 and params["dsm.radial_basis"] is True
    assert params["accel_max"] == 5.0 and params["alpha_max"] == 10.0  # the grid key wins
    assert params["dsm.combine"] == "linear" and params["dsm.preset"] == "public_code"
    group = tables.group_records(rows)
    other = {**group[0], "params": {"t_max": 0.5}}
    md = tables.markdown_table("tiny", [group[0], other], {})
    line = next(x for x in md.splitlines() if "preset" in x)
    assert "preset=public_code" in line and "combine=linear" in line
    assert "radial_basis" not in line and "alpha_max" not in line and "accel_max=5.0" in line


def test_run_with_a_preset_on_the_command_line(capsys):
    rc = cli.main(["run", str(ROOT / "scenarios/antipodal.toml"), "--method", "dsm", "--seed",
                   "1", "--set", "preset=public_code", "--set", "t_max=0.5", "--json"])
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert rc == 0 and json.loads(out)["limit_interventions"] >= 0.0


@pytest.mark.parametrize("body,field", [
    ('methods = ["dsm"]\n[method_params.dsm]\npreset = "public_cod"\n',
     "method_params.dsm.preset"),
    ('methods = ["vpfm_qp"]\n[method_params.vpfm_qp]\npreset = "public_code"\n',
     "method_params.vpfm_qp.preset"),
])
def test_an_unknown_preset_is_one_error_naming_file_and_field(tmp_path, capsys, body, field):
    path = _experiment(tmp_path, body)
    with pytest.raises(CoordError) as err:
        load_experiment(path)
    assert err.value.file == str(path) and err.value.field == field
    rc = cli.main(["sweep", str(path), "--db", str(tmp_path / "r.db")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and str(path) in lines[0] and field in lines[0]
    rc = cli.main(["run", str(ROOT / "scenarios/antipodal.toml"), "--method", "dsm", "--seed",
                   "1", "--set", "preset=nope"])
    assert rc == 2 and "unknown preset 'nope'" in capsys.readouterr().err


def test_methods_json_lists_every_method_with_keys_and_presets(capsys):
    assert cli.main(["methods", "--json"]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [r["name"] for r in rows] == controllers.known()
    for r in rows:
        cfg = controllers.config_class(r["name"])()
        assert [k["name"] for k in r["keys"]] == list(cfg.__dataclass_fields__)
        assert all(set(k) == {"name", "type", "default", "doc"} for k in r["keys"])
        assert [p["name"] for p in r["presets"]] == presets.for_method(r["name"])
    dsm = next(r for r in rows if r["name"] == "dsm")
    doc = {k["name"]: k["doc"] for k in dsm["keys"]}
    assert doc["c_n"].startswith("lambda_n = 1 - c_n / Gamma")
    assert doc["distance"].startswith("[24][25]'s distance function")  # comment above it
    assert dsm["presets"][0]["scenario"] == SCENARIO
    qp = next(r for r in rows if r["name"] == "vpfm_qp")
    assert {b["name"] for b in qp["blocks"]} >= {"speed", "omega", "accel", "wheels",
                                                  "robots", "walls", "user", "workspace"}
    assert cli.main(["methods"]) == 0 and "preset public_code" in capsys.readouterr().out


def test_presets_refuse_a_duplicate_name():
    with pytest.raises(ValueError, match="already registered"):
        presets.register(presets.Preset("public_code", "again", {}))
    assert np.isfinite(presets.expand("vpf", {"preset": "public_code"})[1]["accel_max"])


def test_a_label_names_a_preset_its_explicit_keys_spell_out(tmp_path):
    """Rows stored with the preset's keys written out (before presets existed) are labelled by
    the preset, and a key they depart from it in is named with its value."""
    ctrl, scen = presets.expand("dsm", {presets.PRESET_KEY: "public_code"})
    explicit = {**scen, **{f"dsm.{k}": v for k, v in presets.strip(ctrl).items()
                           if k != "emergency_gamma"}}
    config = {**presets.strip(ctrl), "emergency_gamma": None}
    group = {"method": "dsm", "params": explicit, "agg": {"n": 0},
             "settings": {"method": "dsm", "scenario": scen, "config": config}}
    other = {**group, "params": {}, "settings": {"method": "dsm", "scenario": {}, "config": {}}}
    md = tables.markdown_table("tiny", [group, other], {})
    line = next(x for x in md.splitlines() if "preset" in x)
    assert "DSM (preset=public_code, emergency_gamma=off)" in line


def test_rti_loose_labels_its_rows_and_not_those_holding_half_of_it():
    """A row holding every key of `rti_loose` is labelled by it; a row holding only its
    nlp_solver (half of its two keys) keeps that key as its label."""
    ctrl, _ = presets.expand("cbf_mpc", {presets.PRESET_KEY: "rti_loose"})
    full = {f"cbf_mpc.{k}": v for k, v in presets.strip(ctrl).items()}
    half = {"cbf_mpc.nlp_solver": "rti"}

    def group(params):
        config = {k.removeprefix("cbf_mpc."): v for k, v in params.items()}
        return {"method": "cbf_mpc", "params": params, "agg": {"n": 0},
                "settings": {"method": "cbf_mpc", "scenario": {}, "config": config}}

    md = tables.markdown_table("tiny", [group(full), group(half), group({})], {})
    assert "CBF-MPC (preset=rti_loose)" in md and "CBF-MPC (nlp_solver=rti)" in md
