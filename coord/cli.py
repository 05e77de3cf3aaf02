"""The `coord` command: run | sweep | table | bench | profile.

A user's mistake exits with status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from coord.errors import CoordError

DEFAULT_DB = "results/results.db"


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise CoordError(f"{message} (see coord {self.prog.split()[-1]} --help)"
                         if " " in self.prog else f"{message} (see coord --help)")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="coord", description="Coordination of polygon robot swarms: VPFM and baselines.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run one episode")
    r.add_argument("scenario", help="scenario file (TOML)")
    r.add_argument("--method", required=True, help="controller name")
    r.add_argument("--seed", type=_seed, required=True)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key or a controller config key")
    r.add_argument("--json", action="store_true", help="print the record as JSON (last line)")
    r.add_argument("--plot", metavar="FILE", help="draw the trajectories into FILE (png/pdf/svg)")

    s = sub.add_parser("sweep", help="run (or resume) experiments into the results store")
    s.add_argument("experiments", nargs="+", help="experiment files (TOML)")
    s.add_argument("--runs", type=int, help="runs per method and grid point (default: the file's)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    s.add_argument("--db", default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})")
    s.add_argument("--no-table", action="store_true", help="do not print the tables afterwards")

    t = sub.add_parser("table", help="tables in the paper's layout from the results store")
    t.add_argument("--db", default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})")
    t.add_argument("--experiment", action="append", help="only these experiments")
    t.add_argument("--out", metavar="DIR", help="also write DIR/<experiment>.md and .csv")

    b = sub.add_parser("bench", help="controller time per iteration")
    b.add_argument("--json", action="store_true", help="one JSON object per case and line")
    b.add_argument("--method", action="append", help="controllers to time (default vpfm)")
    b.add_argument("--steps", type=int, default=300)
    b.add_argument("--case", action="append", help="cases to run (default: all; "
                   "antipodal_10, hexagons_19, lattice_50, lattice_100, lattice_200)")

    f = sub.add_parser("profile", help="every QP back-end on the same recorded VPFM-QP problems"
                       " (--controller cbf_mpc: every NLP back-end on recorded CBF-MPC NLPs)")
    f.add_argument("--json", action="store_true", help="one JSON object per back-end and line")
    f.add_argument("--backend", action="append", help="back-ends to run (default: all)")
    f.add_argument("--steps", type=int, help="episode steps recorded (default 40: 19 QPs "
                   "each; cbf_mpc: 60, every 6th step's 10 NLPs)")
    f.add_argument("--controller", choices=["vpfm_qp", "cbf_mpc"], default="vpfm_qp",
                   help="whose problems to profile (default vpfm_qp)")
    return p


def _split_overrides(sets: list[str], method: str, scenario_path: str):
    from coord import config
    from coord.controllers import base
    from coord.sim import scenarios

    values = config.parse_assignments(sets)
    family = scenarios.from_dict(config.read_toml(scenario_path), file=scenario_path)
    scen_keys = set(config.field_names(type(family)))
    ctrl_keys = set(config.field_names(base.config_class(method)))
    scen, ctrl = {}, {}
    for key, value in values.items():
        if key in scen_keys:
            scen[key] = value
        elif key in ctrl_keys:
            ctrl[key] = value
        else:
            raise CoordError(f"unknown key {key!r}: not a scenario key ({', '.join(sorted(scen_keys))})"
                             f" nor a {method} key ({', '.join(sorted(ctrl_keys))})", field="--set")
    return scen, ctrl


def _cmd_run(a: argparse.Namespace) -> int:
    from coord.controllers import base, make_controller
    from coord.sim import scenarios
    from coord.sim.loop import run_episode

    base.config_class(a.method)  # unknown method: clear error before anything runs
    scen_over, ctrl_over = _split_overrides(a.set, a.method, a.scenario)
    sc = scenarios.load(a.scenario, scen_over)
    make_controller(a.method, ctrl_over, source="--set")  # validate before running
    ep = run_episode(sc, a.method, a.seed, ctrl_over, keep_trajectory=bool(a.plot))
    rec = ep.record
    if a.plot:
        from coord.harness.plots import plot_episode
        plot_episode(ep, a.plot)
    if a.json:
        print(json.dumps(rec))
    else:
        t = f", t_conv {rec['t_conv_s']:.1f} s" if rec["t_conv_s"] is not None else ""
        print(f"{a.method} seed {a.seed}: {rec['outcome']}{t}, robots converged "
              f"{100 * rec['robot_convergence']:.0f}%, {rec['steps']} steps, "
              f"{1e3 * rec['tpi_s']:.3f} ms per iteration")
    return 0


def _tables(db: str, experiments: list[str] | None, out: str | None,
            max_runs: int | None = None) -> str:
    from coord.harness import report
    from coord.harness.store import ResultStore

    paper = report.load_paper_tables()
    parts = []
    with ResultStore(db) as store:
        names = experiments or store.experiments()
        if not names:
            raise CoordError("the results database holds no experiments yet (run coord sweep)",
                             file=db)
        for name in names:
            rows = [r for r in store.records(name) if max_runs is None or r["run"] < max_runs]
            if not rows:
                raise CoordError(f"no results for experiment {name!r} (have: "
                                 f"{', '.join(store.experiments()) or 'none'})", file=db)
            groups = report.group_records(rows)
            md = report.markdown_table(name, groups, paper)
            parts.append(md)
            if out:
                Path(out).mkdir(parents=True, exist_ok=True)
                (Path(out) / f"{name}.md").write_text(md + "\n")
                report.write_csv(groups, Path(out) / f"{name}.csv")
    return "\n\n".join(parts)


def _cmd_sweep(a: argparse.Namespace) -> int:
    from coord.harness.store import ResultStore
    from coord.harness.sweep import load_experiment, sweep

    if a.runs is not None and a.runs < 1:
        raise CoordError(f"--runs must be at least 1, got {a.runs}")
    if a.jobs < 1:
        raise CoordError(f"--jobs must be at least 1, got {a.jobs}")
    names, failed = [], []
    for path in a.experiments:
        exp, _ = load_experiment(path)  # validate every file before running any
        names.append(exp.name)
    with ResultStore(a.db) as store:
        for path in a.experiments:
            before, now, errors = sweep(path, store, runs=a.runs, jobs_n=a.jobs)
            print(f"{path}: {now} episodes run, {before} already stored", file=sys.stderr)
            failed += errors
    for line in failed:
        print(f"coord: episode failed: {line}", file=sys.stderr)
    if not a.no_table:
        print(_tables(a.db, names, None, max_runs=a.runs))
    return 1 if failed else 0


def _cmd_table(a: argparse.Namespace) -> int:
    print(_tables(a.db, a.experiment, a.out))
    return 0


def _print_rows(rows: list[dict], as_json: bool, fmt) -> None:
    """One JSON object per row and line, or the formatted text table."""
    if as_json:
        for row in rows:
            print(json.dumps(row))
    else:
        print(fmt(rows))


def _cmd_bench(a: argparse.Namespace) -> int:
    from coord.controllers import base
    from coord.harness import bench

    methods = a.method or ["vpfm"]
    for m in methods:
        base.config_class(m)
    cases = bench.select_cases(a.case)
    _print_rows(bench.run(methods, a.steps, cases), a.json, bench.format_rows)
    return 0


def _cmd_profile(a: argparse.Namespace) -> int:
    if a.controller == "cbf_mpc":
        return _cmd_profile_nlp(a)
    import solvers
    from coord.harness import profile

    a.steps = 40 if a.steps is None else a.steps

    for name in a.backend or []:
        if name not in solvers.available():
            raise CoordError(f"unknown back-end {name!r} (available: "
                             f"{', '.join(solvers.available())})", field="--backend")
    if a.steps < 1:
        raise CoordError(f"--steps must be at least 1, got {a.steps}")
    _print_rows(profile.profile(a.backend, steps=a.steps), a.json,
                profile.format_rows)
    return 0


def _cmd_profile_nlp(a: argparse.Namespace) -> int:
    from coord.harness import profile_nlp

    names = [v[0] for v in profile_nlp.VARIANTS]
    for name in a.backend or []:
        if name not in names:
            raise CoordError(f"unknown NLP back-end {name!r} (available: {', '.join(names)})",
                             field="--backend")
    steps = 60 if a.steps is None else a.steps
    if steps < 1:
        raise CoordError(f"--steps must be at least 1, got {steps}")
    rows = profile_nlp.profile(a.backend, steps=steps)
    if a.json:  # each row as soon as its back-end is done
        for row in rows:
            print(json.dumps(row), flush=True)
    else:
        print(profile_nlp.format_rows(list(rows)))
    return 0


def main(argv: list[str] | None = None) -> int:
    commands: dict[str, Any] = {"run": _cmd_run, "sweep": _cmd_sweep, "table": _cmd_table,
                                "bench": _cmd_bench, "profile": _cmd_profile}
    try:
        args = _parser().parse_args(argv)
        return commands[args.command](args)
    except CoordError as err:
        print(f"coord: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coord: interrupted (stored results are kept; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
