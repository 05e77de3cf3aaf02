"""The Ray executor on a local Ray (one per module, in a temp dir of its own) and on a simulated
two-node cluster with a node removed mid-sweep (slow)."""

from __future__ import annotations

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
from test_sweep import raw_count, rows, untimed, write_experiment

from coord import cli

ray = pytest.importorskip("ray")
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory: pytest.TempPathFactory):
    from coord.harness.executors_ray import ENV as RAY_ENV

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
    exp = write_experiment(tmp_path, runs=2, radius="[0.9]", t_max="[120.0]")
    db = tmp_path / "r.db"
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray",
                   "--episode-timeout", "0.2"])
    err = capsys.readouterr().err
    assert rc == 1 and "2 failed or timed out" in err, err
    assert [r["outcome"] for r in rows(db)] == ["timeout", "timeout"]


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
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    before = {r["key"]: r for r in rows(db)}
    assert 3 <= len(before) < runs
    sweep(capsys, exp, db, "--executor", "ray")
    assert raw_count(db) == (runs, runs)
    after = {r["key"]: r for r in rows(db)}
    assert all(after[k] == r for k, r in before.items())


@pytest.mark.slow
def test_two_node_cluster_with_a_node_removed_mid_sweep(tmp_path: Path, capsys) -> None:
    from ray.cluster_utils import Cluster

    from coord.harness.executors_ray import ENV as RAY_ENV

    if ray.is_initialized():
        ray.shutdown()
    temp = tempfile.mkdtemp(prefix="ray")  # short: Ray's socket paths must fit 107 bytes
    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "temp_dir": temp, "include_dashboard": False})
    worker = cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address, runtime_env={"env_vars": RAY_ENV}, log_to_driver=False)
    try:
        runs = 16
        exp = write_experiment(tmp_path, runs=runs, t_max="[8.0]")
        db = tmp_path / "r.db"
        result: dict = {}
        thread = threading.Thread(target=lambda: result.setdefault("rc", cli.main(
            ["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray"])))
        thread.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not db.exists() or len(rows(db)) < 3):
            time.sleep(0.2)
        assert len(rows(db)) < runs, "the sweep ended before the node was removed"
        cluster.remove_node(worker)  # its running task is retried on the head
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
