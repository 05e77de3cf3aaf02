"""The Ray executor's session (when Ray is started, joined and stopped) with a stand-in for Ray,
and the BLAS thread pin of its worker module (no Ray needed)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from test_sweep import rows, write_experiment

from coord import cli
from coord.experiments.executors import ray_executor as executors_ray
from coord.experiments.executors import ray_worker

BLAS_THREADS = """
import ctypes, sys
{before}
import coord.experiments.executors.ray_worker as w
import numpy
libs = sorted({{l.split()[-1] for l in open("/proc/self/maps") if "openblas" in l.lower()}})
lib = ctypes.CDLL(libs[0])
get = next(getattr(lib, n) for n in ("scipy_openblas_get_num_threads64_",
           "openblas_get_num_threads64_", "openblas_get_num_threads") if hasattr(lib, n))
print(get(), w.PINNED)
"""


class Ref:
    def __init__(self, value: Any) -> None:
        self.value = value


class FakeRay:
    """What the executor uses of Ray, running tasks at once in this process."""

    def __init__(self) -> None:
        self.inits: list[dict] = []
        self.threads: list[str] = []
        self.shutdowns = 0
        self.up = False

    def is_initialized(self) -> bool:
        return self.up

    def init(self, **kwargs: Any) -> None:
        self.inits.append(kwargs)
        self.threads.append(threading.current_thread().name)
        self.up = True

    def shutdown(self) -> None:
        self.shutdowns += 1
        self.up = False

    def cluster_resources(self) -> dict:
        return {"CPU": 2.0}

    def remote(self, **_: Any):
        def wrap(fn):
            class Remote:
                @staticmethod
                def remote(*args):
                    return Ref(fn(*args))
            return Remote
        return wrap

    def wait(self, refs, num_returns=1, timeout=None):
        return list(refs)[:num_returns], list(refs)[num_returns:]

    def get(self, ref):
        return ref.value

    def cancel(self, ref, force=False) -> None:
        pass


@pytest.fixture
def fake_ray(monkeypatch) -> FakeRay:
    fake = FakeRay()
    fake.monitor_stops = 0

    def stop_monitor(ray: FakeRay) -> None:
        assert ray.up  # before ray.shutdown stops the GCS
        ray.monitor_stops += 1

    monkeypatch.setattr(executors_ray, "_import_ray", lambda: fake)
    monkeypatch.setattr(executors_ray, "_stop_monitor_first", stop_monitor)
    monkeypatch.setattr(executors_ray, "_reachable", lambda address: None)  # no cluster here
    monkeypatch.setattr(ray_worker, "PINNED", True)  # its tasks run here, after numpy loaded
    return fake


def test_one_local_ray_serves_every_experiment_of_a_sweep(tmp_path: Path, capsys,
                                                          fake_ray: FakeRay) -> None:
    a = write_experiment(tmp_path, name="a", runs=2, t_max="[0.2]")
    b = write_experiment(tmp_path, name="b", runs=2, seed=5, t_max="[0.2]")
    db = tmp_path / "r.db"
    rc = cli.main(["sweep", a, b, "--db", str(db), "--no-table", "--executor", "ray",
                   "--jobs", "2"])
    assert rc == 0, capsys.readouterr().err
    assert len(rows(db)) == 4
    assert len(fake_ray.inits) == 1 and fake_ray.shutdowns == 1
    assert fake_ray.inits[0]["address"] == "local" and fake_ray.inits[0]["num_cpus"] == 2
    assert "runtime_env" not in fake_ray.inits[0]
    assert fake_ray.threads == ["coord-ray"]  # started beside the driver's work
    assert fake_ray.monitor_stops == 1


def test_a_rerun_with_everything_stored_starts_no_local_ray(tmp_path: Path, capsys,
                                                            fake_ray: FakeRay) -> None:
    exp = write_experiment(tmp_path, runs=2, t_max="[0.2]")
    db = tmp_path / "r.db"
    assert cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray"]) == 0
    assert len(fake_ray.inits) == 1
    assert cli.main(["sweep", exp, "--db", str(db), "--no-table", "--executor", "ray"]) == 0
    assert "0 episodes run, 2 already stored" in capsys.readouterr().err
    assert len(fake_ray.inits) == 1 and fake_ray.shutdowns == 1


def test_bad_input_starts_no_local_ray(tmp_path: Path, capsys, fake_ray: FakeRay) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nscenario = "missing.toml"\nmethods = ["vpfm"]\n')
    assert cli.main(["sweep", str(bad), "--db", str(tmp_path / "r.db"), "--executor",
                     "ray"]) == 2
    assert fake_ray.inits == []


def test_a_cluster_is_joined_at_once_and_left_without_stopping_it(tmp_path: Path, capsys,
                                                                 fake_ray: FakeRay) -> None:
    fake_ray.up = False
    executor = executors_ray.RayExecutor(address="10.0.0.1:6379")
    executor.start()
    executor._ready.wait(10)
    assert fake_ray.inits == [{"address": "10.0.0.1:6379", "log_to_driver": False}]
    executor.close()
    assert fake_ray.shutdowns == 1  # a driver's ray.shutdown only disconnects from a cluster
    assert fake_ray.monitor_stops == 0  # the cluster's monitor is not ours
    exp = write_experiment(tmp_path, runs=1, t_max="[0.2]")
    assert cli.main(["sweep", exp, "--db", str(tmp_path / "r.db"), "--no-table",
                     "--executor", "ray", "--address", "10.0.0.1:6379", "--keep-warm",
                     "0"]) == 0  # Ray tasks (the stand-in has no actors)
    assert len(fake_ray.inits) == 2


def blas_threads(before: str = "") -> tuple[int, bool]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", BLAS_THREADS.format(before=before)], env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    return int(out[0]), out[1] == "True"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps")
def test_the_ray_worker_module_pins_blas_to_one_thread_before_numpy_loads() -> None:
    assert blas_threads() == (1, True)  # a cluster started with 2 BLAS threads in its env
    threads, pinned = blas_threads("import numpy")  # too late: refused, not silently used
    assert threads == 2 and not pinned
    assert ray_worker._one_thread({"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    assert not ray_worker._one_thread({"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "2"})
    assert not ray_worker._one_thread({"OMP_NUM_THREADS": "1", "GOTO_NUM_THREADS": "4"})


def test_an_unpinned_worker_records_a_failure_instead_of_running(monkeypatch) -> None:
    monkeypatch.setattr(ray_worker, "PINNED", False)
    record = ray_worker.episode(None, None)
    assert record["outcome"] == "failed" and "BLAS" in record["error"]
