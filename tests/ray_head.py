"""A Ray head started apart (`ray start --head --block`), as a researcher's cluster is."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def session_members(sid: int) -> list[int]:
    """Live processes of the session `sid` (Ray's workers have process groups of their own)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":  # session id; not a zombie
            found.append(int(entry.name))
    return found


@contextmanager
def running_head(cpus: int = 2, env: dict[str, str] | None = None) -> Iterator[str]:
    """A head with `cpus` CPUs and `env` over this process's environment; its address. Its
    processes are stopped at the end."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    temp = tempfile.mkdtemp(prefix="rayh", dir="/tmp")  # Ray's socket paths must be short
    head = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--head",
                             "--block", "--num-cpus", str(cpus), "--port", str(port),
                             "--include-dashboard=false", "--disable-usage-stats",
                             "--temp-dir", temp], env={**os.environ, **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        assert head.stdout is not None
        for line in head.stdout:
            if "--block" in line:
                break
        assert head.poll() is None, "ray start failed"
        threading.Thread(target=head.stdout.read, daemon=True).start()
        yield f"127.0.0.1:{port}"
    finally:
        head.terminate()  # `ray start --block` dies, and its processes with it
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            head.kill()
        deadline = time.monotonic() + 20
        while session_members(head.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        if session_members(head.pid):
            os.killpg(head.pid, signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)
