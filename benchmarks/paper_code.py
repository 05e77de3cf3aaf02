"""The paper's public code run headless beside coord, on the code's own scenes.

The code (github.com/Mikasatlx/VPFM-BioRob-EPFL) is imported from a checkout the user names
and run, never copied: its `scripts/` folder is staged into a temporary directory with the
scene's parameter file changed as `--set` asks (the scenes find their parameter file beside
themselves), and its `DynamicalSystemAnimation` is stepped without drawing.

    python benchmarks/paper_code.py --code PATH speed [--iterations 40] [--modes 1 2 3 4]
    python benchmarks/paper_code.py --code PATH runs clear_way --set "static attractor=1" \\
        --seeds 30 --out static.jsonl
    python benchmarks/paper_code.py --code PATH runs dense_hexagons --r 0.4 --set mode=4 ...

`speed` times the code's controller (its own per-step sum of `update_velocity`, the paper's
time per iteration) and its whole step, then coord's (`coord.diagnostics.bench.time_case`) on
the matching bench case, one after the other in this process, and prints the ratios. `runs`
appends one JSON line per seed (skipping seeds the file already holds): the code's own verdict
(its collision test is Gamma <= gamma_stop, margins included), the first geometric contact of
two bodies (shapely, margins excluded; which bodies and when) and the time per iteration.
The code's parameter modes: 1 VPFM, 2 Safe-HDSM, 3 VPF, 4 DSM.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import os
import random
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import shapely
import yaml

MODES = {1: "vpfm", 2: "safe_hdsm", 3: "vpf", 4: "dsm"}


@dataclass(frozen=True)
class Scene:
    script: str        # the code's scene in scripts/
    dt: float          # its dt_simulation [s]
    radius: float | None  # its --r (None: the scene takes no arguments)
    walls: bool        # what the scene's __main__ passes as add_wall / add_human
    person: bool
    bench_case: str    # coord's matching `coord bench` case


SCENES = {
    "antipodal": Scene("antipodal_position_switching", 0.1, 0.9, False, False, "antipodal_10"),
    "dense_hexagons": Scene("dense_reconfiguration_regular_hexegon", 0.05, 0.4, False, False,
                            "hexagons_19"),
    "clear_way": Scene("clear_way_for_user", 0.05, None, True, True, "clear_way_18"),
}


def use_checkout(code: Path) -> None:
    """Put the code's packages (and its two bundled libraries) on sys.path."""
    libs = code / "autonomous_furniture" / "libraries" / "dynamic_obstacle_avoidance"
    paths = [code, libs, libs / "libraries" / "various_tools"]
    if not (code / "scripts").is_dir() or not all(p.is_dir() for p in paths):
        sys.exit(f"paper_code: {code} is not a checkout of Mikasatlx/VPFM-BioRob-EPFL "
                 "(no scripts/ or bundled libraries)")
    sys.path[:0] = [str(p) for p in paths]


def staged_scene(code: Path, scene: Scene, changes: dict, into: Path):
    """The scene module, imported from a copy of scripts/ whose parameter file has `changes`."""
    scripts = into / "scripts"
    shutil.copytree(code / "scripts", scripts)
    params = scripts / "parameters" / f"{scene.script}.yaml"
    values = yaml.safe_load(params.read_text())
    unknown = sorted(set(changes) - set(values))
    if unknown:
        sys.exit(f"paper_code: {params.name} has no key {unknown[0]!r} (keys: {sorted(values)})")
    params.write_text(yaml.safe_dump({**values, **changes}))
    spec = importlib.util.spec_from_file_location(f"scene_{scene.script}",
                                                  scripts / f"{scene.script}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def body(agent) -> shapely.Geometry:
    """An agent's body without its margin: its polygon, or the user's disc."""
    if agent.object_type == "user":
        return shapely.Point(agent.position).buffer(float(agent.axes_occupancy[0]) / 2, 64)
    c, s = np.cos(agent.orientation), np.sin(agent.orientation)
    local = np.asarray(agent._shape.edge_points, float).T  # (n, 2), the body's frame
    return shapely.Polygon(local @ np.array([[c, s], [-s, c]]) + agent.position)


def first_contact(agents) -> tuple[str, str] | None:
    """The first pair of bodies that touch, or None; two static bodies (walls) never count."""
    shapes = [body(a) for a in agents]
    names = [a.name if a.name != "wall" else f"wall_{i}" for i, a in enumerate(agents)]
    for i in range(len(agents)):
        for j in range(i + 1, len(agents)):
            if agents[i].static and agents[j].static:
                continue
            if shapes[i].intersects(shapes[j]):
                return names[i], names[j]
    return None


def simultaneous(agents) -> None:
    """Make the code's robots command together: its step computes their velocities in turn,
    each robot sensing the new velocities of those before it (a Gauss-Seidel order the paper
    does not describe); wrapped, each new velocity is held back until every robot has its own
    and is set just before the code integrates it (its `compute_metrics` runs first)."""
    held = {}

    def compute(agent, update):
        def run(*args, **kwargs):
            before = np.copy(agent.linear_velocity), agent.angular_velocity
            update(*args, **kwargs)
            held[id(agent)] = np.copy(agent.linear_velocity), agent.angular_velocity
            agent.linear_velocity, agent.angular_velocity = before
        return run

    def release(agent, metrics):
        def run(*args, **kwargs):
            if id(agent) in held:
                agent.linear_velocity, agent.angular_velocity = held.pop(id(agent))
            return metrics(*args, **kwargs)
        return run

    for agent in agents:
        agent.update_velocity = compute(agent, agent.update_velocity)
        agent.compute_metrics = release(agent, agent.compute_metrics)


def start_run(module, scene: Scene, seed: int, iterations: int, together: bool = False):
    """The code's scene set up from `random.seed(seed)` (its only draws): (its animation
    object, stepped with `update_step`, and its agents); `together`: its robots command
    simultaneously (`simultaneous`)."""
    from autonomous_furniture.dynamical_system_animation import DynamicalSystemAnimation
    from dynamic_obstacle_avoidance.containers import ObstacleContainer

    random.seed(seed)
    np.random.seed(seed)
    env = ObstacleContainer()
    args = [SimpleNamespace(r=scene.radius)] if scene.radius is not None else []
    made = module.create_environment(*args, env, do_walls=scene.walls, do_person=scene.person)
    agents, users, num_goals = made[0], made[1], made[5]
    anim = DynamicalSystemAnimation(it_max=iterations, dt_simulation=scene.dt, dt_sleep=0.0)
    anim.setup(obstacle_environment=env, agent=agents, user_id_list=users,
               num_goals=num_goals, anim=False)
    if together:
        simultaneous([a for a in agents if a.object_type != "user" and not a.static])
    return anim, agents


@contextlib.contextmanager
def quiet():
    """The code prints every stop and warns of zero norms: both silenced."""
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def code_episode(module, scene: Scene, seed: int, iterations: int, contacts: bool = True,
                 together: bool = False) -> dict:
    """One seeded run of the code's scene (`start_run`) with its verdict and first contact."""
    anim, agents = start_run(module, scene, seed, iterations, together)
    user = [a for a in agents if a.object_type == "user"]
    start = [float(v) for v in user[0].position] if user else None
    goal = [float(v) for v in user[0]._goal_pose.position] if user else None
    steps, contact, verdict = [], None, "unfinished"
    with quiet():
        for it in range(iterations):
            t0 = time.perf_counter()
            anim.update_step(it, anim=False)
            steps.append(time.perf_counter() - t0)
            if contacts and contact is None and (pair := first_contact(agents)):
                contact = {"bodies": list(pair), "t": round((it + 1) * scene.dt, 6)}
            if anim.has_converged(it):
                verdict = ("collision" if anim.collision_stop else
                           "deadlock" if anim.deadlock_stop else "converged")
                break
    return {"seed": seed, "outcome": verdict, "iterations": len(steps),
            "t_end": round(len(steps) * scene.dt, 6), "contact": contact,
            "user_start": start, "user_goal": goal,
            "ctrl_s": float(np.median(anim.execution_time_list)),
            "step_s": float(np.median(steps))}


def speed(code: Path, iterations: int, modes: list[int], scenes: list[str]) -> None:
    from coord.diagnostics.bench import CASES, time_case

    cases = {c.name: c for c in CASES}
    load = os.getloadavg()[0]
    print(f"# python benchmarks/paper_code.py --code CODE speed --iterations {iterations}"
          f" --modes {' '.join(map(str, modes))} --scenes {' '.join(scenes)}")
    print(f"# {os.cpu_count()} CPUs, load average {load:.2f} at the start; per iteration, all "
          "robots: the code's controller (its update_velocity sum) and whole step, coord's "
          f"controller and whole step (medians) over the same {iterations} steps from the start")
    print(f"{'scene':<15} {'method':<10} {'code ctrl s':>11} {'code step s':>11} "
          f"{'coord ctrl ms':>13} {'coord step ms':>13} {'ctrl x':>8} {'step x':>8}")
    for name in scenes:
        scene = SCENES[name]
        for mode in modes:
            with tempfile.TemporaryDirectory() as tmp:
                module = staged_scene(code, scene, {"mode": mode}, Path(tmp))
                ours = code_episode(module, scene, 0, iterations, contacts=False)
            time_case(cases[scene.bench_case], MODES[mode], steps=5)  # warm-up, untimed
            row = time_case(cases[scene.bench_case], MODES[mode], steps=iterations)
            c_ctrl, c_step = row["tpi_median_s"], row["step_median_s"]
            print(f"{name:<15} {MODES[mode]:<10} {ours['ctrl_s']:>11.3f} {ours['step_s']:>11.3f} "
                  f"{1e3 * c_ctrl:>13.3f} {1e3 * c_step:>13.3f} {ours['ctrl_s'] / c_ctrl:>8.0f} "
                  f"{ours['step_s'] / c_step:>8.0f}", flush=True)
    print(f"# load average {os.getloadavg()[0]:.2f} at the end")


def runs(code: Path, name: str, changes: dict, seeds: int, first: int, iterations: int,
         out: Path, radius: float | None, together: bool = False) -> None:
    scene = SCENES[name]
    if radius is not None:
        scene = Scene(scene.script, scene.dt, radius, scene.walls, scene.person, scene.bench_case)
    done = set()
    if out.exists():
        done = {json.loads(line)["seed"] for line in out.read_text().splitlines() if line}
    with tempfile.TemporaryDirectory() as tmp:
        module = staged_scene(code, scene, changes, Path(tmp))
        for seed in range(first, first + seeds):
            if seed in done:
                continue
            row = {"scene": name, "r": scene.radius, "set": changes,
                   **({"simultaneous": True} if together else {}),
                   **code_episode(module, scene, seed, iterations, together=together)}
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)


def assignment(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), yaml.safe_load(value)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--code", type=Path, required=True, help="checkout of the paper's code")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("speed", help="time per iteration, the code's and coord's")
    s.add_argument("--iterations", type=int, default=40)
    s.add_argument("--modes", type=int, nargs="+", default=[1], choices=sorted(MODES))
    s.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    r = sub.add_parser("runs", help="seeded runs of one of the code's scenes, as JSON lines")
    r.add_argument("scene", choices=list(SCENES))
    r.add_argument("--set", type=assignment, action="append", default=[],
                   help="a parameter-file key, e.g. 'static attractor=1' or mode=4")
    r.add_argument("--r", type=float, default=None, help="the scene's radius (its --r)")
    r.add_argument("--seeds", type=int, default=30)
    r.add_argument("--first-seed", type=int, default=0)
    r.add_argument("--iterations", type=int, default=400)
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--simultaneous", action="store_true",
                   help="robots command together, not in turn as the code's step does")
    a = p.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    use_checkout(a.code.resolve())
    if a.command == "speed":
        speed(a.code.resolve(), a.iterations, a.modes, a.scenes)
    else:
        runs(a.code.resolve(), a.scene, dict(a.set), a.seeds, a.first_seed, a.iterations,
             a.out, a.r, a.simultaneous)


if __name__ == "__main__":
    main()
