"""The plan of a migration (`coord.experiments.store.migrate`): which given experiment claims
each source row, with what key and settings, and which rows are kept, left out or refused."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coord.errors import CoordError
from coord.experiments.episodes import Job, Resolver, Task
from coord.experiments.store.rows import TABLE, Row, canonical_params
from coord.experiments.sweep import Experiment, jobs, run_seed
from coord.presets import PRESET_KEY
from coord.sim.record import untimed

NEEDED = ("experiment", "method", "params", "run", "seed", "record")  # of every source row


def same_record(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two untimed records agree on every field both have (a field a later version of
    the record format added is not a difference)."""
    return all(a[k] == b[k] for k in a.keys() & b.keys())


@dataclass
class Report:
    inserted: int = 0
    present: int = 0                     # already in the target with the same record
    skipped: int = 0                     # unclaimed rows left out (skip_unclaimed)
    kept: int = 0                        # unclaimed rows copied as they are (keep_unclaimed)
    problems: list[str] = field(default_factory=list)

    def summary(self) -> str:
        text = f"{self.inserted} rows migrated, {self.present} already there"
        text += f", {self.kept} unclaimed rows kept as they are" if self.kept else ""
        return text + (f", {self.skipped} unclaimed rows left out" if self.skipped else "")


def _claims(experiments: list[tuple[Experiment, Path]]
            ) -> dict[tuple[str, str, str], list[tuple[Experiment, Job]]]:
    """(name, method, params) -> the experiments and job templates (run 0) answering to it."""
    out: dict[tuple[str, str, str], list[tuple[Experiment, Job]]] = {}
    for exp, scenario_path in experiments:
        for job in jobs(exp, scenario_path, runs=1):  # presets expanded, as a sweep stores them
            for name in {exp.name, exp.table_id}:
                for params in _identities(job.params):
                    out.setdefault((name, job.method, params), []).append((exp, job))
    return out


def _identities(params: dict[str, Any]) -> set[str]:
    """The stored params a job answers to: its own, and the same without the preset's name
    (a row stored from the preset's keys written out; the expansion is the same settings)."""
    bare = {k: v for k, v in params.items() if k.rpartition(".")[2] != PRESET_KEY}
    return {canonical_params(params), canonical_params(bare)}


def _runs(experiments: list[tuple[Experiment, Path]], name: str) -> int:
    return next(e.runs for e, _ in experiments if e.name == name)


@dataclass
class Plan:
    """What a migration writes: the claimed rows with their new job and resolution, the
    unclaimed rows kept as they are and those left out."""

    out: list[tuple[dict[str, Any], Job, Task]] = field(default_factory=list)
    kept: list[dict[str, Any]] = field(default_factory=list)
    dropped: list[dict[str, Any]] = field(default_factory=list)
    report: Report = field(default_factory=Report)


def plan_migration(rows: list[dict[str, Any]], legacy: bool, experiments: list[tuple[Experiment, Path]],
          source: Path, skip_unclaimed: bool, keep_unclaimed: bool) -> Plan:
    if keep_unclaimed and (legacy or skip_unclaimed):
        raise CoordError("keep_unclaimed needs a current (not legacy) source and no "
                         "skip_unclaimed", file=str(source))
    missing = [c for c in NEEDED + (() if legacy else ("key", "table_id", "settings"))
               if rows and c not in rows[0]]
    if missing:
        raise CoordError(f"its {TABLE!r} table is not coord's (no column {', '.join(missing)})",
                         file=str(source))
    claims = _claims(experiments)
    resolver = Resolver()
    plan = Plan()
    for row in rows:
        try:
            params = canonical_params(json.loads(row["params"]))
            json.loads(row["record"])
        except (TypeError, ValueError, CoordError):
            raise CoordError(f"row {row['experiment']!r} run {row['run']}: params or record "
                             "is not coord's JSON", file=str(source)) from None
        ident = (row["experiment"], row["method"], params)
        found = []
        for exp, job in claims.get(ident, []):
            if row["seed"] == run_seed(exp.seed, row["run"]):
                found.append(Job(exp.name, exp.table_id, job.scenario_path, job.overrides,
                                 job.method, job.method_params, row["run"], row["seed"]))
        within = [j for j in found if j.run < _runs(experiments, j.experiment)]
        found = within or found  # runs past a file's count only where no file has them
        what = f"{row['experiment']} {row['method']} {row['params']} run {row['run']}"
        if not found:
            if skip_unclaimed:
                plan.report.skipped += 1
                plan.dropped.append(row)
            elif keep_unclaimed:
                plan.kept.append(row)
            else:
                plan.report.problems.append(f"{what}: no given experiment file claims it")
            continue
        tasks = [resolver.resolve(j) for j in found]
        if len({t.key for t in tasks}) > 1:
            plan.report.problems.append(f"{what}: claimed by "
                                        f"{', '.join(j.experiment for j in found)}"
                                        " with different settings")
            continue
        plan.out += [(row, j, t) for j, t in zip(found, tasks)]
    return plan


def collisions(plan: Plan, seen: dict[str, dict[str, Any]], where: Path) -> list[str]:
    """Rows whose (new or kept) key already holds another record in `seen` (key -> untimed
    record, updated)."""
    problems = []
    for row, key, note in ([(r, t.key, "") for r, _, t in plan.out]
                           + [(r, r["key"], " (kept as it is)") for r in plan.kept]):
        record = untimed(json.loads(row["record"]))
        if not same_record(seen.setdefault(key, record), record):
            problems.append(f"{row['experiment']} {row['method']} {row['params']} run "
                            f"{row['run']}{note}: its key {key[:12]} has a different record "
                            f"in {where}")
    return problems


def rows_to_write(plan: Plan, settings: dict[str, dict[str, Any]]) -> list[tuple[Row, bool]]:
    """The rows to write, each with whether it is a kept one."""
    def versions(row: dict[str, Any]) -> str | None:
        return row.get("versions")

    out = [(Row(job.experiment, job.table, task.key, job.method, job.params, task.settings,
                job.run, job.seed, json.loads(row["record"]), row.get("created_at"),
                versions(row), row.get("git_rev")), False) for row, job, task in plan.out]
    out += [(Row(row["experiment"], row["table_id"], row["key"], row["method"],
                 json.loads(row["params"]), settings[row["settings"]], row["run"], row["seed"],
                 json.loads(row["record"]), row.get("created_at"), versions(row),
                 row.get("git_rev")), True) for row in plan.kept]
    return out
