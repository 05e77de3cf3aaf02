"""Throughput of the sweep executors: writes results/executors.txt.

    OPENBLAS_NUM_THREADS=1 python results/executors_bench.py [--repeat 2]

Each measurement is one `coord sweep` process into a fresh database (wall clock, start-up
included): the quick start's Table II experiment with --runs 20 (40 VPFM episodes), and the
same grid with t_max = dt (40 one-step episodes, nearly no work: what an executor costs per
episode). Per-episode overhead = (T(40 one-step) - T(4 one-step)) / 36; start-up =
T(4 one-step) - 4 x that.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "scenarios" / "quickstart" / "table2.toml"
EXECUTORS = {"serial": [], "process": ["--executor", "process", "--jobs", "2"],
             "ray": ["--executor", "ray", "--jobs", "2"]}


def one_step_experiment(tmp: Path) -> Path:
    path = tmp / "one_step.toml"
    path.write_text(f'name = "one_step"\nscenario = "{QUICK.parent.parent / "dense_hexagons.toml"}"'
                    '\nmethods = ["vpfm"]\nruns = 20\nseed = 2024\n[grid]\nradius = [0.1, 0.4]\n'
                    't_max = [0.05]\ndt = [0.05]\n')
    return path


def timed(exp: Path, runs: int, extra: list[str], tmp: Path) -> float:
    db = tmp / f"{time.monotonic_ns()}.db"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "coord.cli", "sweep", str(exp), "--db", str(db),
                    "--runs", str(runs), "--no-table", *extra], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    command = f"OPENBLAS_NUM_THREADS=1 python results/executors_bench.py --repeat {a.repeat}"
    machine = (f"{platform.node()} {os.cpu_count()} CPUs, Python {platform.python_version()},"
               f" load average at start {os.getloadavg()[0]:.1f} (the machine is shared)")
    header = ("executor  run  T(40 VPFM) [s]  episodes/s  T(4 one-step) [s]  T(40 one-step) [s]"
              "  overhead/episode [ms]  start-up [s]")
    lines = ["# coord sweep executors on this machine: wall clock of one `coord sweep` process",
             f"# command: {command}", f"# {machine}", f"# {header}"]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        one = one_step_experiment(tmp)
        for name, extra in EXECUTORS.items():
            for rep in range(a.repeat):
                t_real = timed(QUICK, 20, extra, tmp)
                t4 = timed(one, 2, extra, tmp)
                t40 = timed(one, 20, extra, tmp)
                per = (t40 - t4) / 36
                lines.append(f"{name:9s}  {rep + 1:3d}  {t_real:14.1f}  {40 / t_real:10.2f}  "
                             f"{t4:17.2f}  {t40:18.2f}  {1e3 * per:21.1f}  {t4 - 4 * per:12.2f}")
                print(lines[-1], flush=True)
    lines.append(f"# load average at the end {os.getloadavg()[0]:.1f}")
    (ROOT / "results" / "executors.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
