"""One sweep timed on two commits of this repository, alternating, with their records compared.

    OPENBLAS_NUM_THREADS=1 python benchmarks/side_by_side.py OLD_REV [--new REV] \
        [--experiment scenarios/quickstart/table2.toml] [--runs 20] [--repeat 3]

Each commit is unpacked (`git archive`) into a temporary directory and runs `coord sweep` on
its own copy of the experiment file, one process (serial executor), into a fresh database per
run; wall clock per sweep, start-up included. First one untimed sweep of one run per tree
(numba compiles into the tree's caches), then `--repeat` rounds in which the tree that goes
first alternates. Printed: each tree's sweep times and median, OLD's median / NEW's median,
and whether the two trees' episodes (matched by method, parameters, run and seed) agree on
every record field both have, the wall-clock timings and the platform aside.
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMING = {"tpi_s", "tpi_std_s", "step_s", "wall_s", "platform", "solver"}


def unpack(rev: str, into: Path) -> Path:
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def sweep(tree: Path, experiment: str, runs: int, db: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "coord.cli", "sweep", experiment, "--runs", str(runs),
                    "--db", str(db), "--no-table"], cwd=tree, env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def records(db: Path) -> dict[tuple, dict]:
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT method, params, run, seed, record FROM episodes").fetchall()
    return {(m, p, r, s): {k: v for k, v in json.loads(rec).items() if k not in TIMING}
            for m, p, r, s, rec in rows}


def agree(old: dict[tuple, dict], new: dict[tuple, dict]) -> tuple[int, int]:
    """(episodes whose shared record fields are equal, episodes in both)."""
    both = old.keys() & new.keys()
    same = sum(all(old[k][f] == new[k][f] for f in old[k].keys() & new[k].keys())
               for k in both)
    return same, len(both)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", help="the older commit (any git revision)")
    ap.add_argument("--new", default="HEAD")
    ap.add_argument("--experiment", default="scenarios/quickstart/table2.toml")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {name: unpack(rev, Path(tmp) / name) for name, rev in (("old", a.old),
                                                                       ("new", a.new))}
        for name, tree in trees.items():  # compiles the numba caches
            sweep(tree, a.experiment, 1, Path(tmp) / f"{name}_warm.db")
        times: dict[str, list[float]] = {"old": [], "new": []}
        for r in range(a.repeat):
            for name in (("old", "new") if r % 2 == 0 else ("new", "old")):
                times[name].append(sweep(trees[name], a.experiment, a.runs,
                                         Path(tmp) / f"{name}_{r}.db"))
        same, n = agree(records(Path(tmp) / "old_0.db"), records(Path(tmp) / "new_0.db"))
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, rev in (("old", a.old), ("new", a.new)):
        print(f"{name} {rev}: " + ", ".join(f"{t:.1f}" for t in times[name])
              + f" s (median {med[name]:.1f} s)")
    print(f"old / new: {med['old'] / med['new']:.2f}x; {a.experiment}, --runs {a.runs}, one "
          f"process; records equal apart from timing: {same} of {n} episodes")
    return 0 if same == n else 1


if __name__ == "__main__":
    sys.exit(main())
