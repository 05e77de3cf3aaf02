"""The `coord` command: run | sweep | table | report | migrate | bench | profile | methods.

A user's mistake exits with status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from coord.cli.parser import KEEP_WARM_S, build_parser
from coord.errors import CoordError


def _cmd_methods(a: argparse.Namespace) -> int:
    from coord.controllers import catalog as methods

    _print_rows(methods.describe_methods(), a.json, methods.format_methods)
    return 0


def _check_output(flag: str, path: str | None, suffixes: tuple[str, ...]) -> None:
    """An output file's name and folder are usable (checked before any work is done)."""
    if path is None:
        return
    target = Path(path)
    if target.suffix.lower() not in suffixes:
        raise CoordError(f"must end in {' or '.join(suffixes)}", file=path, field=flag)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise CoordError("its folder does not exist", file=path, field=flag)
    if not os.access(folder, os.W_OK) or target.is_dir():
        raise CoordError("cannot be written", file=path, field=flag)


def _cmd_run(a: argparse.Namespace) -> int:
    from coord import api, config
    from coord.controllers import base
    from coord.experiments import plugins

    plugins.load(a.plugin, Path.cwd(), file="--plugin")
    base.config_class(a.method)  # unknown method: clear error before anything runs
    sc = api.load_scenario(a.scenario)
    for flag, path, suffixes in (("--plot", a.plot, (".png", ".pdf", ".svg")),
                                 ("--animate", a.animate, (".gif",))):
        _check_output(flag, path, suffixes)  # before the episode runs
    ep = api.run_episode(sc, a.method, a.seed, keep_trajectory=bool(a.plot or a.animate),
                         source=f"{a.scenario} (--set)", **config.parse_assignments(a.set))
    rec = ep.record
    if a.plot:
        from coord.analysis.plots import plot_episode
        plot_episode(ep, a.plot)
    if a.animate:
        from coord.analysis.animate import animate_episode
        animate_episode(ep, a.animate)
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
    from coord import config
    from coord.analysis import paper_tables, tables
    from coord.experiments.store.results import ResultStore

    paper = paper_tables.load_paper_tables()
    parts = []
    if out and Path(out).exists() and not Path(out).is_dir():
        raise CoordError("exists and is not a directory", file=out, field="--out")
    with ResultStore(db, create=False) as store:
        names = experiments or store.tables()
        if not names:
            raise CoordError("the results database holds no experiments yet (run coord sweep)",
                             file=db)
        by_table: dict[str, list[dict]] = {}
        for name in names:  # a paper table's id or an experiment's name
            rows = store.records(table=name) or store.records(name)
            rows = [r for r in rows if max_runs is None or r["run"] < max_runs]
            if not rows:
                raise CoordError(f"no results for experiment {name!r} (have: "
                                 f"{', '.join(store.experiments()) or 'none'})", file=db)
            for r in rows:
                by_table.setdefault(r["table_id"], []).append(r)
        for table_id, rows in by_table.items():
            groups = tables.group_records(rows)
            md = tables.markdown_table(table_id, groups, paper)
            parts.append(md)
            if out:
                try:
                    md_path = config.output_file(out, table_id, ".md", field="table")
                    Path(out).mkdir(parents=True, exist_ok=True)
                    md_path.write_text(md + "\n")
                except OSError as exc:
                    raise CoordError(f"cannot write: {exc.strerror or exc}", file=out,
                                     field="--out") from None
                tables.write_csv(groups, config.output_file(out, table_id, ".csv", field="table"))
    return "\n\n".join(parts)


def _cmd_sweep(a: argparse.Namespace) -> int:
    import math

    from coord.experiments.executors import registry as executors
    from coord.experiments.sweep import MAX_RUNS

    if a.runs is not None and not 1 <= a.runs <= MAX_RUNS:
        raise CoordError(f"must lie in [1, {MAX_RUNS}], got {a.runs}", field="--runs")
    if a.jobs < 1:
        raise CoordError(f"--jobs must be at least 1, got {a.jobs}")
    if not (math.isfinite(a.episode_timeout) and a.episode_timeout > 0):
        raise CoordError(f"must be a positive number of seconds, got {a.episode_timeout}",
                         field="--episode-timeout")
    name = a.executor or ("process" if a.jobs > 1 else "serial")
    if name == "serial" and a.jobs > 1:
        raise CoordError("the serial executor runs one episode at a time; drop --jobs or use "
                         "--executor process", field="--jobs")
    if a.address and name != "ray":
        raise CoordError("only the ray executor takes an address", field="--address")
    if a.keep_warm is not None and not a.address:
        raise CoordError("only the ray executor with --address keeps workers warm",
                         field="--keep-warm")
    keep_warm = KEEP_WARM_S if a.keep_warm is None else a.keep_warm
    if not (math.isfinite(keep_warm) and keep_warm >= 0):
        raise CoordError(f"must be a number of seconds >= 0, got {keep_warm}",
                         field="--keep-warm")
    executor = executors.make_executor(name, jobs=a.jobs, timeout=a.episode_timeout,
                                       address=a.address, keep_warm=keep_warm)
    with executors.session(executor):  # Ray starts while the rest is imported and resolved
        from coord.experiments.store.results import ResultStore
        from coord.experiments.sweep import load_experiment, sweep

        tables, failed = [], []
        for path in a.experiments:
            exp, _ = load_experiment(path)  # validate every file before running any
            tables.append(exp.table_id)
        with ResultStore(a.db, writable=True) as store:
            for path in a.experiments:
                res = sweep(path, store, runs=a.runs, executor=executor,
                            timeout=a.episode_timeout, retry_failed=a.retry_failed)
                print(f"{path}: {res.summary()}", file=sys.stderr)
                failed += res.failures
    for line in failed:
        print(f"coord: episode failed: {line}", file=sys.stderr)
    if not a.no_table:
        print(_tables(a.db, list(dict.fromkeys(tables)), None, max_runs=a.runs))
    return 1 if failed else 0


def _cmd_migrate(a: argparse.Namespace) -> int:
    from coord.experiments.store.migrate import migrate

    rep = migrate(a.source, a.experiments, a.into, skip_unclaimed=a.skip_unclaimed,
                  keep_unclaimed=a.keep_unclaimed)
    if rep.problems:
        shown = rep.problems[:5]
        more = f" (and {len(rep.problems) - 5} more)" if len(rep.problems) > 5 else ""
        raise CoordError(f"nothing migrated: {len(rep.problems)} rows refused, e.g. "
                         f"{'; '.join(shown)}{more}", file=a.source)
    print(f"{a.source}: {rep.summary()} ({a.into or 'in place'})", file=sys.stderr)
    return 0


def _cmd_table(a: argparse.Namespace) -> int:
    print(_tables(a.db, a.experiment, a.out))
    return 0


def _cmd_report(a: argparse.Namespace) -> int:
    from coord.analysis.reproduction import write_report

    if not Path(a.db).exists():
        raise CoordError("no such results database", file=a.db)
    paths = write_report(a.db, a.out)
    print(f"wrote {len(paths)} files into {a.out}", file=sys.stderr)
    return 0


def _print_rows(rows: list[dict], as_json: bool, fmt) -> None:
    """One JSON object per row and line, or the formatted text table."""
    if as_json:
        for row in rows:
            print(json.dumps(row))
    else:
        print(fmt(rows))


def _cmd_bench(a: argparse.Namespace) -> int:
    from coord import config
    from coord.controllers import base, make_controller
    from coord.diagnostics import bench

    if not 1 <= a.steps <= 100_000:
        raise CoordError(f"--steps must be between 1 and 100000, got {a.steps}")
    methods = a.method or ["vpfm"]
    for m in methods:
        base.config_class(m)
    overrides = config.parse_assignments(a.set)
    if a.blocks and overrides:
        raise CoordError("--blocks times fixed variants; --set applies to --method only",
                         field="--set")
    for m in methods:  # unknown keys and bad values: clear errors before anything runs
        try:
            make_controller(m, overrides, source="--set")
        except CoordError as err:
            raise CoordError(f"{err.problem} (for --method {m})", field=err.field,
                             file=err.file) from None
    cases = bench.select_cases(a.case)
    if a.blocks:
        from coord.diagnostics import block_costs

        rows = [r for case in cases for r in block_costs.block_costs(case, a.steps)]
        _print_rows(rows, a.json, block_costs.format_rows)
        return 0
    _print_rows(bench.run(methods, a.steps, cases, overrides), a.json, bench.format_rows)
    return 0


def _cmd_profile(a: argparse.Namespace) -> int:
    if a.controller == "cbf_mpc":
        return _cmd_profile_nlp(a)
    import solvers
    from coord.diagnostics import profile

    a.steps = 40 if a.steps is None else a.steps

    for name in a.backend or []:
        if name not in solvers.available():
            raise CoordError(f"unknown back-end {name!r} (available: "
                             f"{', '.join(solvers.available())})", field="--backend")
    if not 1 <= a.steps <= 100_000:
        raise CoordError(f"--steps must be between 1 and 100000, got {a.steps}")
    _print_rows(profile.profile(a.backend, steps=a.steps), a.json,
                profile.format_rows)
    return 0


def _cmd_profile_nlp(a: argparse.Namespace) -> int:
    from coord.diagnostics import profile_nlp

    names = [v[0] for v in profile_nlp.VARIANTS]
    for name in a.backend or []:
        if name not in names:
            raise CoordError(f"unknown NLP back-end {name!r} (available: {', '.join(names)})",
                             field="--backend")
    steps = 60 if a.steps is None else a.steps
    if not 1 <= steps <= 100_000:
        raise CoordError(f"--steps must be between 1 and 100000, got {steps}")
    rows = profile_nlp.profile(a.backend, steps=steps)
    if a.json:  # each row as soon as its back-end is done
        for row in rows:
            print(json.dumps(row), flush=True)
    else:
        print(profile_nlp.format_rows(list(rows)))
    return 0


def main(argv: list[str] | None = None) -> int:
    commands: dict[str, Any] = {"run": _cmd_run, "sweep": _cmd_sweep, "table": _cmd_table,
                                "report": _cmd_report, "bench": _cmd_bench,
                                "profile": _cmd_profile, "methods": _cmd_methods,
                                "migrate": _cmd_migrate}
    import signal
    import threading

    def _terminated(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # SIGTERM ends a sweep as Ctrl-C does

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        args = build_parser().parse_args(argv)
        return commands[args.command](args)
    except CoordError as err:
        print(f"coord: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coord: interrupted (stored results are kept; rerun to resume)", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout left (`coord ... | head`): end quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
