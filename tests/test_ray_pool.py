"""Warm Ray workers kept between sweeps on a cluster (`coord/experiments/executors/ray_pool.py`): reuse,
records, leases, timeouts, lost workers, a killed driver, idle exit and the code fingerprint."""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ray_head import running_head
from test_ray import stored
from test_sweep import CRAWL, raw_count, rows, untimed, write_experiment

from coord import cli
from coord.experiments.executors import ray_pool
from coord.experiments.executors.task import run_task
from coord.experiments.executors.warm_worker import LEASE_S, Lease, code_fingerprint

ray = pytest.importorskip("ray")
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def head():
    if ray.is_initialized():
        ray.shutdown()
    with running_head(env={"OPENBLAS_NUM_THREADS": "2"}) as address:
        yield address
        ray.init(address=address, log_to_driver=False)  # the head stops at once without them
        for actor in ray.util.list_named_actors(all_namespaces=True):
            if actor.get("namespace") == ray_pool.NAMESPACE:
                ray.kill(ray.get_actor(actor["name"], namespace=ray_pool.NAMESPACE))
        ray.shutdown()


def workers(address: str) -> dict[str, int]:
    """The cluster's warm workers of this code: name -> pid."""
    ray.init(address=address, log_to_driver=False)
    try:
        names = [a["name"] for a in ray.util.list_named_actors(all_namespaces=True)
                 if a.get("namespace") == ray_pool.NAMESPACE
                 and a["name"].startswith(f"coord-worker-{code_fingerprint()}-")]
        found = {}
        for name in names:  # a worker ending itself now is not one
            try:
                handle = ray.get_actor(name, namespace=ray_pool.NAMESPACE)
                found[name] = ray.get(handle.__ray_call__.remote(lambda self: os.getpid()))
            except (ValueError, ray.exceptions.RayActorError):
                continue
        return found
    finally:
        ray.shutdown()


def sweep(capsys, exp: str, db: Path, address: str, *extra: str) -> str:
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray",
                   "--address", address, *extra])
    _, err = capsys.readouterr()
    assert rc == 0, err
    return err


def serial_records(capsys, exp: str, tmp_path: Path) -> list[dict]:
    db = tmp_path / f"serial-{Path(exp).stem}.db"
    assert cli.main(["sweep", exp, "--db", str(db), "--no-table"]) == 0
    capsys.readouterr()
    return [untimed(r) for r in rows(db)]


def solver_untimed(row: dict) -> dict:
    """`row` without the solver's timings (a QP method's record)."""
    solver = {k: v for k, v in row["record"]["solver"].items() if not k.endswith("_s")}
    return {**row, "record": {**row["record"], "solver": solver}}


def test_a_lease_is_one_drivers_until_it_lapses_or_is_given_back() -> None:
    now = [0.0]
    lease = Lease(clock=lambda: now[0])
    assert lease.take("a", 10.0) and lease.take("a", 10.0)
    assert not lease.take("b", 10.0)
    now[0] = 9.9
    assert not lease.take("b", 10.0)
    now[0] = 10.0
    assert lease.take("b", 10.0) and not lease.take("a", 10.0)
    lease.give_back("a")  # not a's to give
    assert not lease.take("a", 10.0)
    lease.give_back("b")
    assert lease.take("a", 10.0)


def test_the_code_fingerprint_follows_every_file_of_the_code(tmp_path: Path) -> None:
    import coord

    src = Path(coord.__file__).parent
    copy = tmp_path / "coord"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert code_fingerprint(copy) == code_fingerprint(src) == code_fingerprint()
    leaf = copy / "sim" / "loop.py"
    leaf.write_text(leaf.read_text() + "\n# one more line\n")
    assert code_fingerprint(copy) != code_fingerprint(src)


def test_warm_workers_serve_the_next_sweep_with_the_serial_records(tmp_path: Path, capsys,
                                                                   head: str) -> None:
    first = write_experiment(tmp_path, name="warm1", runs=3, radius="[0.1, 0.2]")
    second = write_experiment(tmp_path, name="warm2", runs=3, seed=12, radius="[0.1, 0.2]")
    assert "6 episodes run" in sweep(capsys, first, tmp_path / "a.db", head)
    pool = workers(head)
    assert len(pool) == 2  # one per CPU of the head
    assert "6 episodes run" in sweep(capsys, second, tmp_path / "b.db", head)
    assert workers(head) == pool  # the same processes served the second sweep
    assert [untimed(r) for r in rows(tmp_path / "a.db")] == serial_records(capsys, first,
                                                                            tmp_path)
    assert [untimed(r) for r in rows(tmp_path / "b.db")] == serial_records(capsys, second,
                                                                            tmp_path)


def test_two_drivers_share_the_warm_workers_without_growing_the_pool(tmp_path: Path, capsys,
                                                                    head: str) -> None:
    exps = [write_experiment(tmp_path, name=f"pair{i}", runs=6, seed=20 + i, t_max="[4.0]")
            for i in range(2)]
    procs = [subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db",
                               str(tmp_path / f"pair{i}.db"), "--no-table", "--executor", "ray",
                               "--address", head], env=ENV, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
             for i, exp in enumerate(exps)]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    assert len(workers(head)) == 2
    for i, exp in enumerate(exps):
        got = [untimed(r) for r in rows(tmp_path / f"pair{i}.db")]
        assert got == serial_records(capsys, exp, tmp_path)


def test_a_timeout_on_a_warm_worker_is_recorded_and_the_sweep_goes_on(tmp_path: Path, capsys,
                                                                      head: str) -> None:
    exp = write_experiment(tmp_path, name="slow", runs=2, radius="[0.9]", t_max="[600.0]",
                           grid=CRAWL)
    db = tmp_path / "t.db"
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray",
                   "--address", head, "--episode-timeout", "0.2"])
    err = capsys.readouterr().err
    assert rc == 1 and "2 failed or timed out" in err, err
    assert [r["outcome"] for r in rows(db)] == ["timeout", "timeout"]
    assert len(workers(head)) == 2  # the watchdog stopped the episodes, not the workers


def test_a_worker_past_its_deadline_is_killed_and_replaced(tmp_path: Path, capsys, head: str,
                                                           monkeypatch) -> None:
    monkeypatch.setattr(ray_pool, "GRACE_S", -0.2)  # the driver's deadline: at submission
    exp = write_experiment(tmp_path, name="hard", runs=2, radius="[0.9]", t_max="[600.0]",
                           grid=CRAWL)
    db = tmp_path / "h.db"
    before = workers(head)
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray",
                   "--address", head, "--episode-timeout", "0.2"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert [r["outcome"] for r in rows(db)] == ["timeout", "timeout"]
    assert all("Ray worker killed" in r["error"] for r in rows(db))
    monkeypatch.undo()
    again = write_experiment(tmp_path, name="after", runs=2)
    sweep(capsys, again, tmp_path / "after.db", head)  # replacements are created
    after = workers(head)
    assert len(after) == 2 and not set(after.values()) & set(before.values())  # new processes


def test_a_worker_lost_mid_sweep_loses_no_episode(tmp_path: Path, capsys, head: str) -> None:
    runs = 12
    exp = write_experiment(tmp_path, name="lose", runs=runs, t_max="[6.0]")
    db = tmp_path / "lose.db"
    workers(head)  # warm workers exist before the sweep
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                             "--no-table", "--executor", "ray", "--address", head], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None and stored(db) < 2:
            time.sleep(0.1)
        assert proc.poll() is None and stored(db) < runs, "the sweep ended too soon"
        victim = next(iter(workers(head).values()))
        os.kill(victim, signal.SIGKILL)  # a worker process lost with its episode
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert raw_count(db) == (runs, runs)
    assert [untimed(r) for r in rows(db)] == serial_records(capsys, exp, tmp_path)


def test_a_killed_driver_then_a_rerun_store_every_episode_once(tmp_path: Path, capsys,
                                                               head: str) -> None:
    runs = 12
    exp = write_experiment(tmp_path, name="killdriver", runs=runs, t_max="[6.0]")
    db = tmp_path / "kill.db"
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                             "--no-table", "--executor", "ray", "--address", head], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None and stored(db) < 3:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        proc.send_signal(signal.SIGKILL)  # its workers see it die and give their leases back
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 3 <= raw_count(db)[0] < runs
    sweep(capsys, exp, db, head)
    assert raw_count(db) == (runs, runs)
    assert len(workers(head)) == 2


def test_a_warm_worker_whose_code_changed_on_disk_serves_no_driver(tmp_path: Path, capsys,
                                                                     head: str) -> None:
    """A worker imports coord from the directory of the driver that started it, some modules
    only at their first use: once that code changes, a driver of the old code (the same
    fingerprint, run from elsewhere) must not get its records from the new one."""
    import coord

    copies = {}
    for side in ("a", "b"):  # the same code in two places: one fingerprint
        copies[side] = tmp_path / side
        shutil.copytree(Path(coord.__file__).parent, copies[side] / "coord")
        (copies[side] / "coord" / "copy_marker.py").write_text("# a copy of the code\n")

    def driver(side: str, exp: str) -> None:
        env = {**ENV, "PYTHONPATH": str(copies[side])}
        done = subprocess.run([sys.executable, "-m", "coord.cli", "sweep", exp, "--db",
                               str(tmp_path / f"{side}.db"), "--no-table", "--executor", "ray",
                               "--address", head], env=env, cwd=copies[side], timeout=300, check=False,
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr

    driver("a", write_experiment(tmp_path, name="starter", runs=1))  # workers import a's code
    walls = copies["a"] / "coord" / "controllers" / "qp" / "constraints" / "walls.py"
    walls.write_text(walls.read_text() + "\nraise RuntimeError('the edited code ran')\n")
    exp = write_experiment(tmp_path, name="lazy", runs=1, t_max="[1.0]",
                           methods='["vpfm_qp"]')
    driver("b", exp)  # b's code is the old code of a: its fingerprint names a's workers
    got = [solver_untimed(untimed(r)) for r in rows(tmp_path / "b.db")]
    assert all(r["outcome"] != "failed" for r in got), got
    assert got == [solver_untimed(r) for r in serial_records(capsys, exp, tmp_path)]


def tasks_of(exp: str) -> list:
    """The resolved episodes of the experiment file `exp`."""
    from coord.experiments.episodes import resolve
    from coord.experiments.sweep import jobs, load_experiment

    return [resolve(job) for job in jobs(*load_experiment(exp))]


def settle(pool: ray_pool.WarmPool) -> None:
    """Wait for the pool's claims and creations to be answered."""
    pool.open()
    while pool.asked:
        ready, _ = ray.wait(list(pool.asked), num_returns=1, timeout=60)
        for ref in ready:
            pool._answered(ref)


@pytest.mark.slow
def test_a_driver_blocked_past_its_leases_records_no_timeout_for_an_episode_it_never_ran(
        tmp_path: Path, head: str, monkeypatch) -> None:
    """Driver a holds idle workers and blocks (the store waits for a lock) until its leases
    lapse; driver b, whose episodes run longer than a's timeout, takes them. a's next episode
    must not wait behind b's and be recorded as a timeout (the worker killed under b's)."""
    monkeypatch.setattr(ray_pool, "GRACE_S", 0.0)  # a's deadline: its timeout
    short = tasks_of(write_experiment(tmp_path, name="short", runs=1, t_max="[1.0]"))
    long = tasks_of(write_experiment(tmp_path, name="long", runs=2, t_max="[600.0]"))
    long = [dataclasses.replace(t, scenario=dataclasses.replace(  # 3-4 s each
        t.scenario, circle_radius=40.0, dt=0.02)) for t in long]
    ray.init(address=head, log_to_driver=False)
    try:
        a = ray_pool.WarmPool(ray, timeout=1.0, idle_s=60.0)
        settle(a)
        assert len(a.free) == 2
        time.sleep(LEASE_S + 0.5)  # a blocked: its leases lapse
        b = ray_pool.WarmPool(ray, timeout=60.0, idle_s=60.0)
        settle(b)
        assert len(b.free) == 2
        for task in long:
            b._submit(task, 0)
        b_refs = list(b.busy)
        got = list(a.run(short))  # a's worker is b's now: a waits for one
        serial = run_task(short[0], None)["outcome"]
        assert serial != "timeout" and [r["outcome"] for _, r in got] == [serial], got
        assert [r["outcome"] for r in ray.get(b_refs)] == ["converged"] * 2  # not killed
        b.release()
        a.release()
    finally:
        ray.shutdown()


def test_a_warm_worker_held_by_a_driver_does_not_end_itself_when_idle(head: str) -> None:
    ray.init(address=head, log_to_driver=False)
    try:
        pool = ray_pool.WarmPool(ray, timeout=10.0, idle_s=0.2)
        settle(pool)
        assert len(pool.free) == 2
        time.sleep(2.0)  # idle far past idle_s, but held (the lease lasts LEASE_S)
        handles = [handle for handle, _ in pool.free.values()]
        assert len(set(ray.get([h.__ray_call__.remote(lambda self: os.getpid())
                                for h in handles], timeout=30))) == 2
        pool.release()
    finally:
        ray.shutdown()


def test_workers_lost_together_while_idle_cost_an_episode_one_try(tmp_path: Path, head: str,
                                                                   monkeypatch) -> None:
    """Workers lost together (a node removed) while idle: an episode must not use up its
    tries on one dead worker after another and be stored as a failure."""
    monkeypatch.setattr(ray_pool, "MAX_RETRIES", 2)
    ray.init(address=head, log_to_driver=False)
    try:
        pool = ray_pool.WarmPool(ray, timeout=60.0, idle_s=60.0)
        settle(pool)
        assert len(pool.free) == 2
        for handle, _ in pool.free.values():
            os.kill(ray.get(handle.__ray_call__.remote(lambda self: os.getpid())),
                    signal.SIGKILL)
        time.sleep(1.0)
        tasks = tasks_of(write_experiment(tmp_path, name="lostnode", runs=1))
        got = list(pool.run(tasks))
        assert [r["outcome"] for _, r in got] == [run_task(tasks[0], None)["outcome"]], got
        pool.release()
    finally:
        ray.shutdown()


def test_an_episode_done_in_time_is_not_a_timeout_when_the_driver_looks_late(
        tmp_path: Path, head: str, monkeypatch) -> None:
    """Two episodes end in time while the driver stores the first (blocked past the second's
    deadline): the second's record must be its own, not a timeout."""
    monkeypatch.setattr(ray_pool, "GRACE_S", 0.0)  # the driver's deadline: the timeout
    tasks = tasks_of(write_experiment(tmp_path, name="late", runs=2, t_max="[1.0]"))
    ray.init(address=head, log_to_driver=False)
    try:
        pool = ray_pool.WarmPool(ray, timeout=2.0, idle_s=60.0)
        settle(pool)
        assert len(pool.free) == 2
        got = []
        for _task, record in pool.run(tasks):
            got.append(record["outcome"])
            time.sleep(3.0)  # storing it takes longer than the timeout
        assert sorted(got) == sorted(run_task(t, None)["outcome"] for t in tasks)
        pool.release()
    finally:
        ray.shutdown()


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_an_episode_running_for_a_killed_driver_ends_with_its_worker(tmp_path: Path, capsys,
                                                                     head: str) -> None:
    sweep(capsys, write_experiment(tmp_path, name="warm", runs=2), tmp_path / "w.db", head)
    exp = write_experiment(tmp_path, name="orphan", runs=2, t_max="[60.0]",
                           methods='["cbf_mpc"]')  # minutes per episode
    pids = list(workers(head).values())
    assert len(pids) == 2
    start = {pid: cpu_seconds(pid) for pid in pids}
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db",
                             str(tmp_path / "o.db"), "--no-table", "--executor", "ray",
                             "--address", head], env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and any(cpu_seconds(p) - start[p] < 1.0
                                                  for p in pids):
            time.sleep(0.2)  # until both workers are well into an episode
        assert proc.poll() is None
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in pids):
        time.sleep(0.2)
    assert not any(Path(f"/proc/{p}").exists() for p in pids)  # no orphan episode runs on


def test_idle_warm_workers_end_themselves(tmp_path: Path, capsys, head: str) -> None:
    exp = write_experiment(tmp_path, name="idle", runs=2)
    sweep(capsys, exp, tmp_path / "idle.db", head, "--keep-warm", "1")
    deadline = time.monotonic() + 30
    while workers(head) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert workers(head) == {}


def test_keep_warm_needs_a_cluster_and_a_number_of_seconds(tmp_path: Path, capsys) -> None:
    exp = write_experiment(tmp_path, runs=1)
    for extra, field in ((["--executor", "ray", "--keep-warm", "10"], "--keep-warm"),
                         (["--executor", "ray", "--address", "x:1", "--keep-warm", "-1"],
                          "--keep-warm"),
                         (["--executor", "ray", "--address", "x:1", "--keep-warm", "nan"],
                          "--keep-warm")):
        rc = cli.main(["sweep", exp, "--db", str(tmp_path / "k.db"), *extra])
        err = capsys.readouterr().err
        assert rc == 2 and field in err and "Traceback" not in err, err


def test_an_address_where_nothing_listens_is_refused_at_once(tmp_path: Path, capsys) -> None:
    import socket

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exp = write_experiment(tmp_path, runs=1)
    start = time.monotonic()
    rc = cli.main(["sweep", exp, "--db", str(tmp_path / "u.db"), "--executor", "ray",
                   "--address", f"127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert rc == 2 and "--address" in err and "cannot reach Ray" in err, err
    assert "Traceback" not in err and time.monotonic() - start < 30
    assert not (tmp_path / "u.db").exists()  # refused before the store is opened
