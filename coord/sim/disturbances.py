"""Disturbances applied by the simulator, not the controller (paper Sec. V, Table V): a *push*
or a *pull* adds an external velocity (speed, direction angle) to one piece for a duration; a
*stop* holds a piece still for a duration. The controller only sees the resulting state.

A random schedule is drawn from the episode's seeded generator. Per event the record gives the
recovery time: from the end of the event until the piece is next within the tolerances of its
target (None if it never is before the run ends). The paper applies its disturbances by hand
and does not say how push and pull differ; here both add an external velocity at a seeded
angle (a push drawn uniformly, a pull toward the room's centre from the piece's pose at the
event's start), and the run cannot converge before the last event has ended.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from coord.sim.process import Process
from coord.sim.world import World

KINDS = ("push", "pull", "stop")


@dataclass(frozen=True)
class Event:
    kind: Literal["push", "pull", "stop"]
    piece: int
    t: float         # start [s]
    duration: float  # [s]
    speed: float     # external speed of a push / pull [m/s]
    angle: float     # its direction [rad] (a pull: set at its start, toward the centre)


def event_problems(event: dict[str, Any], n_pieces: int) -> Iterator[tuple[str, str]]:
    """What is wrong with one listed event (a table of the scenario file's `events`)."""
    keys = {"kind", "piece", "t", "duration", "speed", "angle"}
    extra = set(event) - keys
    if extra:
        yield "unknown key", f"{sorted(extra)} (known: {sorted(keys)})"
    missing = sorted({"kind", "piece", "t", "duration"} - set(event))
    if missing:
        yield "missing key", f"{missing} (an event needs kind, piece, t and duration)"
        return
    if event.get("kind") not in KINDS:
        yield "kind", f"must be one of {', '.join(KINDS)}, got {event.get('kind')!r}"
    piece = event.get("piece")
    if not isinstance(piece, int) or not 0 <= piece < n_pieces:
        yield "piece", f"must be a piece index in [0, {n_pieces - 1}], got {piece!r}"
    for name in ("t", "duration", "speed", "angle"):
        v = event.get(name, 0.0)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
            yield name, f"must be a number, got {v!r}"
        elif name in ("t", "duration", "speed") and v < 0:
            yield name, f"must be non-negative, got {v}"


def random_schedule(rng: np.random.Generator, n_events: int, n_pieces: int,
                    window: tuple[float, float], duration: tuple[float, float],
                    speed: tuple[float, float]) -> list[Event]:
    """n_events events, sorted by start: kind, piece, start, duration, speed, angle each drawn
    uniformly (in that order per event)."""
    out = []
    for _ in range(n_events):
        kind = KINDS[int(rng.integers(len(KINDS)))]
        out.append(Event(kind, int(rng.integers(n_pieces)), float(rng.uniform(*window)),
                         float(rng.uniform(*duration)), float(rng.uniform(*speed)),
                         float(rng.uniform(0.0, 2 * np.pi))))
    return sorted(out, key=lambda e: e.t)


class Disturbances(Process):
    """Applies a schedule of events; records each one's recovery time."""

    def __init__(self, events: list[Event], centre: np.ndarray | None = None):
        self.events = list(events)
        self.centre = None if centre is None else np.asarray(centre, float)
        self.angle = [e.angle for e in self.events]
        self.started = [False] * len(self.events)
        self.recovery: list[float | None] = [None] * len(self.events)
        self.end = max((e.t + e.duration for e in self.events), default=0.0)
        self.now = 0.0

    def disturbance(self, world: World, t: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        external = hold = None
        for k, e in enumerate(self.events):
            if not e.t <= t + 1e-9 < e.t + e.duration:
                continue
            if not self.started[k]:
                self.started[k] = True
                if e.kind == "pull" and self.centre is not None:
                    d = self.centre - world.poses[e.piece, :2]
                    self.angle[k] = float(np.arctan2(d[1], d[0]))
            if e.kind == "stop":
                hold = np.zeros(world.n, bool) if hold is None else hold
                hold[e.piece] = True
            else:
                external = np.zeros((world.n, 3)) if external is None else external
                external[e.piece, :2] += e.speed * np.array([np.cos(self.angle[k]),
                                                             np.sin(self.angle[k])])
        return external, hold

    def after_step(self, world: World, t: float) -> None:
        self.now = t
        conv = world.converged()
        for k, e in enumerate(self.events):
            end = e.t + e.duration
            if self.recovery[k] is None and t >= end - 1e-9 and conv[e.piece]:
                self.recovery[k] = max(0.0, t - end)

    def done(self, world: World) -> bool:
        return self.now >= self.end - 1e-9

    def record(self) -> dict[str, Any]:
        return {"disturbances": [{"kind": e.kind, "piece": e.piece, "t": e.t,
                                  "duration": e.duration, "recovery_s": r}
                                 for e, r in zip(self.events, self.recovery)]}
