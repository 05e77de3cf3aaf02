"""Warm Ray workers on a cluster: episodes run on actors kept between sweeps.

A new Ray job starts new worker processes (Ray, coord and numba's caches loaded: about 2 s
here) before its first episode. With `--address` and `--keep-warm SECONDS` > 0, a sweep runs
its episodes on `warm_worker.WarmWorker` actors instead: detached, named
``coord-worker-<code fingerprint>-<node>-<slot>`` in the namespace ``coord``, so the next sweep
of the same code (any driver) finds them ready. There is one slot per CPU of each node, its
worker placed on that node; a worker reserves no Ray CPU (idle, it must not hold back other
jobs; busy, Ray's scheduler does not see its CPU). One driver at a time holds each (a lease
renewed by every call, given back at the end of the sweep, and at once when a worker sees its
driver die, which also ends an episode running for it; else lapsing after
`warm_worker.LEASE_S`); a worker ends itself once idle for `--keep-warm` seconds. A driver
claims the free workers, creates the missing ones, and polls for workers another driver gives
back.

One episode in flight per worker: the driver's deadline (the episode's timeout plus
`GRACE_S`) measures the episode alone; a worker past it is killed and its episode recorded as a
timeout. A worker lost mid-episode (its node gone) is dropped and its episode run again on
another (`MAX_RETRIES`); the driver stores each result once.
"""

from __future__ import annotations

import time
import uuid
from collections import deque
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any, NamedTuple

from coord.experiments.executors.task import FAILED, GRACE_S, TIMEOUT, failure, raised
from coord.experiments.executors.warm_worker import LEASE_S, WarmWorker, code_fingerprint
from coord.experiments.plugins import pack

if TYPE_CHECKING:
    from coord.experiments.episodes import Task

NAMESPACE = "coord"
MAX_RETRIES = 3  # runs of one episode on workers that died under it
REFRESH_S = 1.0  # how often a driver short of workers looks for free or missing ones
NODE_CHARS = 12  # of a node's id, in the names of the workers placed on it


class Busy(NamedTuple):
    """A worker running one of this driver's episodes."""

    name: str
    handle: Any
    task: Task
    deadline: float  # monotonic: the episode's timeout plus GRACE_S after `sent`
    tries: int       # earlier runs of the episode on workers that died under it
    sent: float      # monotonic: when the episode was sent (the lease lasts from then)


class WarmPool:
    """The warm workers this driver holds on the cluster `ray` is connected to."""

    def __init__(self, ray: Any, timeout: float | None, idle_s: float) -> None:
        self.ray, self.timeout, self.idle_s = ray, timeout, idle_s
        self.token = uuid.uuid4().hex
        self.life = [ray.put(self.token)]  # owned here: a worker sees this driver die
        self.fingerprint = code_fingerprint()
        self.prefix = f"coord-worker-{self.fingerprint}-"
        # no CPU reserved: an idle warm worker must not hold back other work on the cluster;
        # the pool keeps one worker per CPU of each node and runs one episode on each
        self.actor = ray.remote(num_cpus=0, max_restarts=0, max_task_retries=0)(WarmWorker)
        # a worker's lease lasts LEASE_S from its last call; when that was sent bounds it
        self.free: dict[str, tuple[Any, float]] = {}      # held by us, idle: (handle, sent)
        self.asked: dict[Any, tuple[str, Any, float]] = {}  # claim or creation replies due
        self.busy: dict[Any, Busy] = {}
        self.checked = -1e9
        self.created = 0  # workers this driver started

    # -- workers ------------------------------------------------------------------------------
    def open(self) -> None:
        """Claim the free workers and create the missing ones (no waiting)."""
        self._refresh()

    def _held(self) -> set[str]:
        return {*self.free, *(a[0] for a in self.asked.values()),
                *(b.name for b in self.busy.values())}

    def _refresh(self) -> None:
        self.checked = time.monotonic()
        ray = self.ray
        nodes = {n["NodeID"][:NODE_CHARS]: (n["NodeID"], int(n["Resources"].get("CPU", 0)))
                 for n in ray.nodes() if n.get("Alive")}
        held = self._held()
        if len(held) >= sum(cpus for _, cpus in nodes.values()):
            return
        named = {a["name"] for a in ray.util.list_named_actors(all_namespaces=True)
                 if a.get("namespace") == NAMESPACE and a["name"].startswith(self.prefix)}
        for node, (node_id, cpus) in nodes.items():
            for slot in range(cpus):  # one name per CPU: the pool never outgrows the node
                name = f"{self.prefix}{node}-{slot}"
                if name in held:
                    continue
                if name in named:
                    self._claim(name)
                else:
                    self._create(name, node_id)

    def _claim(self, name: str) -> None:
        try:
            handle = self.ray.get_actor(name, namespace=NAMESPACE)
        except ValueError:  # gone since it was listed
            return
        self._ask(name, handle)

    def _ask(self, name: str, handle: Any) -> None:
        ref = handle.claim.remote(self.token, self.idle_s, self.life)
        self.asked[ref] = (name, handle, time.monotonic())

    def _reclaim(self) -> None:
        """Claim again the free workers whose lease may have lapsed (this driver blocked, e.g.
        by the store): another driver may have taken one, and an episode sent to it would
        wait behind that driver's, past its own deadline."""
        now = time.monotonic()
        for name, (handle, sent) in list(self.free.items()):
            if now - sent > LEASE_S / 2:
                del self.free[name]
                self._ask(name, handle)

    def _create(self, name: str, node_id: str) -> None:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        try:
            handle = self.actor.options(
                name=name, namespace=NAMESPACE, lifetime="detached",
                scheduling_strategy=NodeAffinitySchedulingStrategy(node_id, soft=False),
            ).remote(self.token, self.fingerprint, self.idle_s)
        except ValueError:  # another driver created it just now (or its name is not free yet)
            self._claim(name)
            return
        self._ask(name, handle)
        self.created += 1

    def release(self) -> None:
        """Give back every worker held (they stay warm for the next driver)."""
        for ref in self.busy:
            self.ray.cancel(ref)  # the episode is interrupted, the worker stays
        for _, handle, _ in self.asked.values():  # answered later: given back at once
            handle.release.remote(self.token)
        held = [*(f[0] for f in self.free.values()), *(b.handle for b in self.busy.values())]
        refs = [handle.release.remote(self.token) for handle in held]
        if refs:  # sent before the driver disconnects
            self.ray.wait(refs, num_returns=len(refs), timeout=2.0)
        self.free.clear()
        self.asked.clear()
        self.busy.clear()

    # -- episodes -----------------------------------------------------------------------------
    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
        ray, source = self.ray, iter(tasks)
        todo: deque[tuple[Task, int]] = deque()  # episodes to run again (tries so far)
        exhausted = False
        try:
            while True:
                if (time.monotonic() - self.checked > REFRESH_S
                        and (todo or not exhausted)):
                    self._refresh()
                self._reclaim()
                while self.free and (todo or not exhausted):
                    item = todo.popleft() if todo else self._next(source)
                    if item is None:
                        exhausted = True
                        break
                    self._submit(*item)
                if exhausted and not todo and not self.busy:
                    return
                waiting = [*self.busy, *self.asked]
                if not waiting:
                    time.sleep(REFRESH_S / 4)
                    continue
                now = time.monotonic()
                nearest = min((b.deadline for b in self.busy.values()), default=now + REFRESH_S)
                ready, _ = ray.wait(waiting, num_returns=1,
                                    timeout=min(max(0.05, nearest - now), REFRESH_S))
                for ref in ready:
                    if ref in self.asked:
                        self._answered(ref)
                    else:
                        yield from self._finished(ref, todo)
                yield from self._overdue()
        except BaseException:
            self.release()
            raise

    @staticmethod
    def _next(source: Iterator[Task]) -> tuple[Task, int] | None:
        task = next(source, None)
        return None if task is None else (task, 0)

    def _submit(self, task: Task, tries: int) -> None:
        name, (handle, _) = self.free.popitem()
        sent = time.monotonic()
        deadline = float("inf") if self.timeout is None else sent + self.timeout + GRACE_S
        ref = handle.episode.remote(self.token, pack(task), self.timeout)
        self.busy[ref] = Busy(name, handle, task, deadline, tries, sent)

    def _answered(self, ref: Any) -> None:
        name, handle, sent = self.asked.pop(ref)
        try:
            if self.ray.get(ref):
                self.free[name] = (handle, sent)
        except Exception:  # noqa: BLE001,S110 - a worker gone or never placed: not ours
            pass

    def _finished(self, ref: Any, todo: deque[tuple[Task, int]]
                  ) -> Iterator[tuple[Task, dict[str, Any]]]:
        ray = self.ray
        name, handle, task, _, tries, sent = self.busy.pop(ref)
        try:
            record = ray.get(ref)
        except ray.exceptions.RayActorError as exc:  # the worker died under its episode
            for other, (held, _) in list(self.free.items()):  # its node may be gone: those
                del self.free[other]                           # lost too answer no claim
                self._ask(other, held)
            if tries + 1 < MAX_RETRIES:
                todo.append((task, tries + 1))
                return
            record = failure(FAILED, f"Ray worker lost {MAX_RETRIES} times: "
                             f"{type(exc).__name__}")
        except Exception as exc:  # noqa: BLE001 - recorded as this episode's failure
            record = raised("Ray task failed", exc)
        if record is None:  # our lease lapsed and another driver took the worker
            todo.appendleft((task, tries))
            return
        self.free[name] = (handle, sent)
        yield task, record

    def _overdue(self) -> Iterator[tuple[Task, dict[str, Any]]]:
        now = time.monotonic()
        for ref, busy in list(self.busy.items()):
            # one that ended in time while the driver was busy (storing a record) is read next
            if now > busy.deadline and not self.ray.wait([ref], timeout=0)[0]:
                del self.busy[ref]
                self.ray.kill(busy.handle, no_restart=True)
                yield busy.task, failure(TIMEOUT, f"episode exceeded the timeout of "
                                    f"{self.timeout:g} s (Ray worker killed)")
