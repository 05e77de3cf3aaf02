"""Episode keys survive new options: a field declared with `config.option` leaves every
stored key as it was at its neutral value, keys an episode apart at any other value, and a
neutral value once declared never changes."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from coord import config
from coord.controllers import base as controllers
from coord.experiments.episodes import Resolver
from coord.experiments.store.results import ResultStore
from coord.experiments.sweep import jobs, load_experiment
from coord.sim import scenarios

ROOT = Path(__file__).resolve().parents[1]
NEUTRAL = Path(__file__).resolve().parent / "data" / "neutral_values.json"
FILES = ["table1", "table2", "table1_public_code", "table2_vpfm_qp", "table3",
         "table1_vpfm_qp_safety", "table1_cbf_mpc", "table2_cbf_mpc"]


@pytest.fixture(scope="module")
def stored_keys() -> set[str]:
    with ResultStore(ROOT / "results" / "results.db", create=False) as store:
        return set(store.index())


def _keys(name: str) -> list[str]:
    exp, path = load_experiment(ROOT / "scenarios" / "paper" / f"{name}.toml")
    resolver = Resolver()
    return [resolver.resolve(j).key for j in jobs(exp, path)]


def _widen(monkeypatch, method: str, field: object) -> None:
    """The method's config class with one more field (as a new option would add it)."""
    cls = controllers.config_class(method)
    wider = dataclasses.make_dataclass(f"{cls.__name__}Wider", [("extra_option", float, field)],
                                       bases=(cls,), frozen=True)
    impl = controllers._REGISTRY[method][0]
    monkeypatch.setitem(controllers._REGISTRY, method, (impl, wider))


@pytest.mark.parametrize("name", FILES)
def test_the_paper_files_resolve_to_stored_keys(stored_keys, name):
    keys = _keys(name)
    assert keys and set(keys) <= stored_keys


@pytest.mark.parametrize("name", FILES)
def test_a_new_option_at_its_neutral_value_keeps_every_stored_key(stored_keys, monkeypatch,
                                                                  name):
    before = _keys(name)
    exp, _ = load_experiment(ROOT / "scenarios" / "paper" / f"{name}.toml")
    for method in exp.methods:
        _widen(monkeypatch, method, config.option(0.5))
    assert _keys(name) == before and set(before) <= stored_keys


def test_a_new_option_away_from_its_neutral_value_is_keyed_apart(monkeypatch):
    before = _keys("table1")
    for method in ("vpfm", "vpf"):
        _widen(monkeypatch, method, config.option(0.7, neutral=0.5))  # a changed default
    after = _keys("table1")
    exp, _ = load_experiment(ROOT / "scenarios" / "paper" / "table1.toml")
    moved = {m for m in exp.methods if m in ("vpfm", "vpf")}
    assert moved and len(set(after) & set(before)) == len(before) - sum(
        1 for j in jobs(*load_experiment(ROOT / "scenarios/paper/table1.toml"))
        if j.method in moved)


def test_a_field_added_without_option_keys_every_episode_apart(monkeypatch):
    before = _keys("table1")
    _widen(monkeypatch, "vpfm", dataclasses.field(default=0.5))
    after = _keys("table1")
    n_vpfm = sum(1 for j in jobs(*load_experiment(ROOT / "scenarios/paper/table1.toml"))
                 if j.method == "vpfm")
    assert len(set(before) - set(after)) == n_vpfm  # run again, never reused


def _declared() -> dict[str, dict[str, object]]:
    out = {}
    for method in controllers.known():
        values = config.neutral_values(controllers.config_class(method))
        if values:
            out[f"method {method}"] = values
    for family, cls in scenarios.FAMILIES.items():
        values = config.neutral_values(cls)
        if values:
            out[f"family {family}"] = values
    return json.loads(json.dumps(out, sort_keys=True))


def test_a_declared_neutral_value_never_changes():
    """Each neutral value is a promise about stored episodes: it may be added (then recorded
    in tests/data/neutral_values.json), never changed or dropped."""
    recorded = json.loads(NEUTRAL.read_text())
    declared = _declared()
    for owner, values in recorded.items():
        for key, value in values.items():
            assert declared.get(owner, {}).get(key, "<gone>") == value, (owner, key)
    assert declared == recorded, "a new option: record its neutral value in " + str(NEUTRAL)


def test_option_refuses_a_mutable_default():
    with pytest.raises(TypeError):
        config.option([1, 2])


@pytest.mark.parametrize("method, key, value, words", [
    ("dsm", "saturate_attraction", False, "not clipped"),
    ("safe_hdsm", "saturate_attraction", True, "not clipped"),
    ("vpfm_qp", "profile", "lean", "renamed accuracy"),
])
def test_a_retired_key_names_what_replaced_it(method, key, value, words):
    from coord.errors import CoordError

    with pytest.raises(CoordError, match="retired key") as err:
        controllers.make_controller(method, {key: value})
    assert err.value.field == key and words in err.value.problem
