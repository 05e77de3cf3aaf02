"""The `coord` command's argument parser: its subcommands, their options and help."""

from __future__ import annotations

import argparse

from coord.errors import CoordError

DEFAULT_DB = "results/results.db"
KEEP_WARM_S = 300.0  # how long a warm Ray worker waits for the next sweep (`ray_pool`)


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


def build_parser() -> argparse.ArgumentParser:
    """The parser of every `coord` subcommand (a user's mistake raises a CoordError)."""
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
    r.add_argument("--animate", metavar="FILE.gif", help="write an animation of the episode")
    r.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first (it may register methods, blocks, families)")

    s = sub.add_parser("sweep", help="run (or resume) experiments into the results store")
    s.add_argument("experiments", nargs="+", help="experiment files (TOML)")
    s.add_argument("--runs", type=int, help="runs per method and grid point (default: the file's)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    s.add_argument("--db", default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})")
    s.add_argument("--no-table", action="store_true", help="do not print the tables afterwards")
    s.add_argument("--executor", choices=("serial", "process", "ray"),
                   help="where episodes run (default: serial, or process with --jobs > 1)")
    s.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    s.add_argument("--keep-warm", type=float, metavar="SECONDS",
                   help="with --address: run on Ray workers kept warm between sweeps, each "
                   f"ending once idle this long (default {KEEP_WARM_S:g}; 0: new workers "
                   "per sweep)")
    s.add_argument("--episode-timeout", type=float, default=7200.0, metavar="SECONDS",
                   help="an episode running longer is stored as a timeout (default 7200)")
    s.add_argument("--retry-failed", action="store_true",
                   help="run failed and timed-out episodes again")

    m = sub.add_parser("migrate", help="give a results database's rows their content keys")
    m.add_argument("source", help="results database (legacy or current format)")
    m.add_argument("experiments", nargs="+", help="experiment files whose jobs claim the rows")
    m.add_argument("--into", metavar="DB", help="insert into this database (default: in place)")
    m.add_argument("--skip-unclaimed", action="store_true",
                   help="leave out rows no experiment claims (default: refuse)")
    m.add_argument("--keep-unclaimed", action="store_true",
                   help="copy rows no experiment claims as they are (a current database)")

    t = sub.add_parser("table", help="tables in the paper's layout from the results store")
    t.add_argument("--db", default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})")
    t.add_argument("--experiment", action="append", help="only these experiments")
    t.add_argument("--out", metavar="DIR", help="also write DIR/<experiment>.md and .csv")

    o = sub.add_parser("report", help="the reproduction report: tables, figures, README section")
    o.add_argument("--db", default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})")
    o.add_argument("--out", default="results", metavar="DIR",
                   help="where tables, figures/ and README.md go (default results)")

    b = sub.add_parser("bench", help="controller and whole-step time per iteration")
    b.add_argument("--json", action="store_true", help="one JSON object per case and line")
    b.add_argument("--method", action="append", help="controllers to time (default vpfm)")
    b.add_argument("--steps", type=int, default=300)
    b.add_argument("--case", action="append", help="cases to run (default: all; "
                   "antipodal_10, hexagons_19, lattice_50, lattice_100, lattice_200, clear_way_18)")
    b.add_argument("--blocks", action="store_true",
                   help="the time each constraint block adds to vpfm_qp (interleaved)")
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a controller config key of every timed method (e.g. profile=lean)")

    f = sub.add_parser("profile", help="every QP back-end on the same recorded VPFM-QP problems"
                       " (--controller cbf_mpc: every NLP back-end on recorded CBF-MPC NLPs)")
    f.add_argument("--json", action="store_true", help="one JSON object per back-end and line")
    f.add_argument("--backend", action="append", help="back-ends to run (default: all)")
    f.add_argument("--steps", type=int, help="episode steps recorded (default 40: 19 QPs "
                   "each; cbf_mpc: 60, every 6th step's 10 NLPs)")
    f.add_argument("--controller", choices=["vpfm_qp", "cbf_mpc"], default="vpfm_qp",
                   help="whose problems to profile (default vpfm_qp)")
    m = sub.add_parser("methods", help="every method with its config keys and presets")
    m.add_argument("--json", action="store_true", help="one JSON object per method and line")
    return p
