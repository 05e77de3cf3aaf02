"""The Ray executor on a local Ray (one per module, in a temp dir of its own) and on a simulated
two-node cluster with a node removed mid-sweep (slow)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from ray_head import running_head, session_members
from test_sweep import CRAWL, raw_count, rows, untimed, write_experiment

from coord import cli

ray = pytest.importorskip("ray")
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory: pytest.TempPathFactory):
    from coord.experiments.executors.ray_executor import ENV as RAY_ENV

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             _temp_dir=str(tmp_path_factory.mktemp("ray")), runtime_env={"env_vars": RAY_ENV})
    yield
    ray.shutdown()


def sweep(capsys, exp: str, db: Path, *extra: str) -> str:
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", *extra])
    _, err = capsys.readouterr()
    assert rc == 0, err
    return err


def test_ray_process_and_serial_give_identical_records(tmp_path: Path, capsys,
                                                       local_ray) -> None:
    exp = write_experiment(tmp_path, runs=3, radius="[0.1, 0.2]")
    dbs = {name: tmp_path / f"{name}.db" for name in ("serial", "process", "ray")}
    sweep(capsys, exp, dbs["serial"])
    sweep(capsys, exp, dbs["process"], "--executor", "process", "--jobs", "2")
    assert "6 episodes run, 0 already stored" in sweep(capsys, exp, dbs["ray"], "--executor",
                                                       "ray")
    got = {name: [untimed(r) for r in rows(db)] for name, db in dbs.items()}
    assert len(got["serial"]) == 6
    assert got["ray"] == got["serial"] and got["process"] == got["serial"]
    assert "0 episodes run, 6 already stored" in sweep(capsys, exp, dbs["ray"], "--executor",
                                                       "ray")


def test_ray_timeout_is_recorded_and_the_sweep_goes_on(tmp_path: Path, capsys,
                                                       local_ray) -> None:
    exp = write_experiment(tmp_path, runs=2, radius="[0.9]", t_max="[600.0]",
                           grid=CRAWL)
    db = tmp_path / "r.db"
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray",
                   "--episode-timeout", "0.2"])
    err = capsys.readouterr().err
    assert rc == 1 and "2 failed or timed out" in err, err
    assert [r["outcome"] for r in rows(db)] == ["timeout", "timeout"]


def test_an_episode_done_in_time_is_not_a_timeout_when_the_driver_looks_late(
        tmp_path: Path, local_ray, monkeypatch) -> None:
    """Two episodes end in time while the driver stores the first (blocked past the second's
    deadline): the second's record must be its own, not a timeout."""
    from test_ray_pool import tasks_of

    from coord.experiments.executors import ray_executor as executors_ray
    from coord.experiments.executors.task import run_task

    monkeypatch.setattr(executors_ray, "GRACE_S", 0.0)  # the driver's deadline: the timeout
    tasks = tasks_of(write_experiment(tmp_path, name="late", runs=2, t_max="[1.0]"))
    got = []
    for _, record in executors_ray.RayExecutor(timeout=2.0).run(tasks):
        got.append(record["outcome"])
        time.sleep(3.0)  # storing it takes longer than the timeout
    assert sorted(got) == sorted(run_task(t, None)["outcome"] for t in tasks)


def test_killed_ray_sweep_resumes_with_every_episode_once(tmp_path: Path, capsys,
                                                          local_ray) -> None:
    runs = 24
    exp = write_experiment(tmp_path, name="killme", runs=runs, t_max="[6.0]")
    db = tmp_path / "kill.db"
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                             "--executor", "ray", "--jobs", "2", "--no-table"], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        stored = 0
        while time.monotonic() < deadline and proc.poll() is None and stored < 3:
            if db.exists():
                try:
                    with sqlite3.connect(str(db), timeout=1.0) as conn:
                        stored = conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
                except sqlite3.OperationalError:
                    stored = 0
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    # the driver's episode workers die with it; Ray's own agents of a local Ray outlive a
    # SIGKILLed driver (idle): end them with the driver's process group
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    before = {r["key"]: r for r in rows(db)}
    assert 3 <= len(before) < runs
    sweep(capsys, exp, db, "--executor", "ray")
    assert raw_count(db) == (runs, runs)
    after = {r["key"]: r for r in rows(db)}
    assert all(after[k] == r for k, r in before.items())


@pytest.mark.slow
@pytest.mark.parametrize("warm", [False, True], ids=["tasks", "warm-workers"])
def test_two_node_cluster_with_a_node_removed_mid_sweep(tmp_path: Path, capsys,
                                                        warm: bool) -> None:
    from ray.cluster_utils import Cluster

    from coord.experiments.executors.ray_executor import ENV as RAY_ENV

    if ray.is_initialized():
        ray.shutdown()
    temp = tempfile.mkdtemp(prefix="ray")  # short: Ray's socket paths must fit 107 bytes
    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "temp_dir": temp, "include_dashboard": False})
    worker = cluster.add_node(num_cpus=1)
    if not warm:  # the sweep runs Ray tasks on this connection
        ray.init(address=cluster.address, runtime_env={"env_vars": RAY_ENV},
                 log_to_driver=False)
    joins = ["--address", cluster.address] if warm else []  # warm workers on each node
    try:
        runs = 16
        exp = write_experiment(tmp_path, runs=runs, t_max="[8.0]")
        db = tmp_path / "r.db"
        result: dict = {}
        thread = threading.Thread(target=lambda: result.setdefault("rc", cli.main(
            ["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray", *joins])))
        thread.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and stored(db) < 3:  # not while the schema is made
            time.sleep(0.2)
        assert stored(db) < runs, "the sweep ended before the node was removed"
        cluster.remove_node(worker)  # its running episode is run again on the head
        thread.join(timeout=300)
        assert result.get("rc") == 0
        assert raw_count(db) == (runs, runs)
        serial = tmp_path / "serial.db"
        sweep(capsys, exp, serial)
        assert [untimed(r) for r in rows(db)] == [untimed(r) for r in rows(serial)]
    finally:
        ray.shutdown()
        cluster.shutdown()
        shutil.rmtree(temp, ignore_errors=True)


def stored(db: Path) -> int:
    """Episodes in `db` so far, read with SQLite alone (0 while the sweep creates it)."""
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(str(db), timeout=1.0) as conn:
            return conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def wait_for_rows(db: Path, proc: subprocess.Popen, n: int, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None and stored(db) < n:
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before it could be stopped"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_ends_a_ray_sweep_like_ctrl_c_and_stops_its_local_ray(tmp_path: Path) -> None:
    exp = write_experiment(tmp_path, name="term", runs=60, t_max="[20.0]")  # still running
    db = tmp_path / "term.db"
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                             "--executor", "ray", "--jobs", "2", "--no-table"], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        wait_for_rows(db, proc, 2)
        assert len(session_members(proc.pid)) > 3  # the driver, Ray's processes, its workers
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "interrupted" in err, err
    deadline = time.monotonic() + 20
    while session_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = session_members(proc.pid)
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
    assert left == []
    assert 2 <= raw_count(db)[0] < 60


@pytest.fixture
def ray_head():
    """A Ray head started apart with 2 BLAS threads in its environment; its address."""
    with running_head(env={"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}) as address:
        yield address


PROBE = """
import ctypes, sys, ray
ray.init(address=sys.argv[1], log_to_driver=False)
from coord.experiments.executors.ray_worker import prime

@ray.remote(num_cpus=1)
def threads():
    prime()
    assert "numpy" in sys.modules and "coord.sim.loop" in sys.modules
    libs = sorted({l.split()[-1] for l in open("/proc/self/maps") if "openblas" in l.lower()})
    return ctypes.CDLL(libs[0]).scipy_openblas_get_num_threads64_()

print(ray.get(threads.remote()))
"""


@pytest.mark.slow
def test_a_sweep_against_a_running_cluster_gives_the_serial_records(tmp_path: Path, capsys,
                                                                    ray_head: str) -> None:
    exp = write_experiment(tmp_path, runs=3, radius="[0.1, 0.2]")
    db, serial = tmp_path / "cluster.db", tmp_path / "serial.db"
    run = subprocess.run([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                          "--no-table", "--executor", "ray", "--address", ray_head], env=ENV,
                         capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0 and "6 episodes run" in run.stderr, run.stderr
    sweep(capsys, exp, serial)
    assert [untimed(r) for r in rows(db)] == [untimed(r) for r in rows(serial)]
    probe = subprocess.run([sys.executable, "-c", PROBE, ray_head], env=ENV, text=True,
                           capture_output=True, timeout=300, check=False)
    assert probe.stdout.split()[-1] == "1", probe.stderr  # the cluster's own env says 2


def test_ray_workers_import_the_experiments_plugins(tmp_path: Path, capsys, local_ray,
                                                   monkeypatch) -> None:
    """Ray's workers (processes of their own, without the plugin's folder on their path) run
    a plugin controller's episodes to the serial executor's records."""
    from test_api import _plugin_tree

    from coord.controllers import base
    from coord.experiments import plugins

    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))  # the plugin's, undone
    monkeypatch.setattr(plugins, "_LOADED", {})
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.delitem(sys.modules, "straight", raising=False)

    exp = str(_plugin_tree(tmp_path))
    dbs = {name: tmp_path / f"{name}.db" for name in ("serial", "ray")}
    sweep(capsys, exp, dbs["serial"])
    assert "6 episodes run, 0 already stored" in sweep(capsys, exp, dbs["ray"], "--executor",
                                                       "ray")
    got = {name: [untimed(r) for r in rows(db)] for name, db in dbs.items()}
    assert got["ray"] == got["serial"]
    assert {r["outcome"] for r in rows(dbs["ray"])} <= {"converged", "deadlock", "collision"}
