"""Throughput of the sweep executors: writes results/executors.txt.

    OPENBLAS_NUM_THREADS=1 python benchmarks/executors_bench.py [--repeat 2] [--no-cluster]

Each measurement is one `coord sweep` process into a fresh database (wall clock, start-up
included): the quick start's Table II experiment with --runs 20 (40 VPFM episodes), and the
same grid with t_max = dt (40 one-step episodes, nearly no work: what an executor costs per
episode). Per-episode overhead = (T(40 one-step) - T(4 one-step)) / 36; start-up =
T(4 one-step) - 4 x that. Executors: serial, process (2 workers), ray (a local Ray started and
stopped by each sweep, 2 CPUs), ray-cluster (`--address` of a Ray head with 2 CPUs that this
script starts once, outside the timings, without BLAS thread variables in its environment, and
stops at the end; one untimed sweep first, which starts the warm workers the timed sweeps find;
in this script's session, as Linux's autogroup scheduler gives a session of its own a CPU share
of its own on a loaded machine) and ray-cluster-cold (the same head, `--keep-warm 0`: new
workers in every sweep). Repeats alternate the executors.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "scenarios" / "quickstart" / "table2.toml"
EXECUTORS = {"serial": [], "process": ["--executor", "process", "--jobs", "2"],
             "ray": ["--executor", "ray", "--jobs", "2"]}
TARGET = 0.20  # Ray's throughput may fall short of the process pool's by at most this
NOTE = """\
# Why: the process pool forks workers that already hold coord and numba's loaded kernels. Against
# a running cluster, a sweep runs on warm workers (`--keep-warm`, default 300 s): Ray actors that
# an earlier sweep of the same code started, with coord and numba's kernels loaded; the driver
# only connects. With `--keep-warm 0`, and with a local Ray, a Ray worker is a new process of a
# new Ray job in every sweep: it starts, imports Ray and coord and loads numba's caches before
# its first episode (overlapped with the driver's own imports, resolution and warm-up). A local
# Ray also starts and stops its own GCS, raylet and agent processes in every sweep. These are
# fixed costs per sweep, not per episode: they weigh on this 40-episode (~5 s) sweep and vanish
# on long ones.""".splitlines()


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


def start_head(tmp: Path) -> tuple[subprocess.Popen, str]:
    """A Ray head (2 CPUs) of its own: `ray start --head --block`, its address."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    temp = tempfile.mkdtemp(prefix="rayb", dir="/tmp")  # Ray's socket paths must be short
    head = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--head",
                             "--block", "--num-cpus", "2",
                             "--port", str(port), "--include-dashboard=false",
                             "--disable-usage-stats", "--temp-dir", temp],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            process_group=0)  # not a session: an autogroup's CPU share of its own
    assert head.stdout is not None
    for line in head.stdout:  # the head is up once it says it blocks
        if "--block" in line or head.poll() is not None:
            break
    if head.poll() is not None:
        raise SystemExit(f"ray start failed (exit {head.returncode})")
    threading.Thread(target=head.stdout.read, daemon=True).start()  # keep the pipe drained
    address = f"127.0.0.1:{port}"
    timed(one_step_experiment(tmp), 2, ["--executor", "ray", "--address", address], tmp)
    return head, address


def stop_head(head: subprocess.Popen) -> None:
    head.terminate()  # `ray start --block` dies, and its processes with it
    with contextlib.suppress(subprocess.TimeoutExpired):
        head.wait(timeout=30)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(head.pid, signal.SIGKILL)  # anything of its session left


def summary(rows: dict[str, list[tuple[float, float, float]]], load: float) -> list[str]:
    def med(name: str, i: int) -> float:
        return statistics.median(r[i] for r in rows[name])

    pool = 40 / med("process", 0)
    out = []
    for name in [n for n in rows if n.startswith("ray")]:
        eps = 40 / med(name, 0)
        met = "met" if eps >= (1 - TARGET) * pool else "not met"
        out.append(f"# {name}: {eps:.2f} episodes/s, {100 * eps / pool:.0f} % of the process "
                   f"pool's {pool:.2f} (target >= {100 * (1 - TARGET):.0f} %: {met}); start-up "
                   f"{med(name, 2):.2f} s against {med('process', 2):.2f} s, "
                   f"{1e3 * med(name, 1):.1f} ms per episode against "
                   f"{1e3 * med('process', 1):.1f} ms (medians)")
    if load > 0.5 * (os.cpu_count() or 1):
        out.append(f"# The machine was loaded (load average {load:.1f} at start on "
                   f"{os.cpu_count()} CPUs): other jobs' share of the CPUs, not the executors, "
                   "set the 40-episode times, and the verdicts above say little; only the "
                   "start-up column compares the executors. Judge the target on a quiet machine.")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--no-cluster", action="store_true",
                    help="leave out Ray against a running head")
    a = ap.parse_args()
    command = ("OPENBLAS_NUM_THREADS=1 python benchmarks/executors_bench.py --repeat "
               f"{a.repeat}{' --no-cluster' if a.no_cluster else ''}")
    load = os.getloadavg()[0]
    machine = (f"{platform.node()} {os.cpu_count()} CPUs, Python {platform.python_version()},"
               f" load average at start {load:.1f} (the machine is shared)")
    header = ("executor     run  T(40 VPFM) [s]  episodes/s  T(4 one-step) [s]  "
              "T(40 one-step) [s]  overhead/episode [ms]  start-up [s]")
    lines = ["# coord sweep executors on this machine: wall clock of one `coord sweep` process",
             f"# command: {command}", f"# {machine}", f"# {header}"]
    rows: dict[str, list[tuple[float, float, float]]] = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        one = one_step_experiment(tmp)
        cases = dict(EXECUTORS)
        head = None
        try:
            if not a.no_cluster:
                head, address = start_head(tmp)
                cases["ray-cluster"] = ["--executor", "ray", "--address", address]
                cases["ray-cluster-cold"] = [*cases["ray-cluster"], "--keep-warm", "0"]
            for rep in range(a.repeat):
                for name, extra in cases.items():
                    t_real = timed(QUICK, 20, extra, tmp)
                    t4 = timed(one, 2, extra, tmp)
                    t40 = timed(one, 20, extra, tmp)
                    per = (t40 - t4) / 36
                    rows.setdefault(name, []).append((t_real, per, t4 - 4 * per))
                    lines.append(f"{name:11s}  {rep + 1:3d}  {t_real:14.1f}  {40 / t_real:10.2f}"
                                 f"  {t4:17.2f}  {t40:18.2f}  {1e3 * per:21.1f}  "
                                 f"{t4 - 4 * per:12.2f}")
                    print(lines[-1], flush=True)
        finally:
            if head is not None:
                stop_head(head)
    lines.append(f"# load average at the end {os.getloadavg()[0]:.1f}")
    verdicts = summary(rows, load)
    lines += verdicts + NOTE
    (ROOT / "results" / "executors.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(verdicts))


if __name__ == "__main__":
    main()
