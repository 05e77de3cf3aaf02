"""One-step probe of coord against the paper's public code, along the code's own trajectory.

The code's scene is run headless (`paper_code.py`) and its state recorded each step; at every
step coord is put in that state (poses and the velocities the robots moved with) and asked for
one step of the same method under preset public_code; the error is the largest difference
between the velocities coord and the code then move with. A model that matches gives errors at
rounding level until a threshold (a sensing range, a cutoff) falls between the two Gamma
values; one that does not drifts within a few steps. Robots are paired by their targets.

    python benchmarks/paper_code_probe.py --code PATH dense_hexagons --r 0.4 --mode 4 \\
        --seed 0 --iterations 40 [--simultaneous] [--set distance=buffer]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import paper_code

ROOT = Path(__file__).resolve().parents[1]
# coord's scenario for each of the code's scenes, with the code's inputs where they differ
SCENARIOS = {"antipodal": ("scenarios/antipodal.toml",
                           {"v_max_range": [0.6, 0.6], "edge_points_sides_max": 5}),
             "dense_hexagons": ("scenarios/dense_hexagons.toml", {})}


def code_states(code: Path, name: str, radius: float, mode: int, seed: int, steps: int,
                together: bool):
    """The code's poses (T + 1, N, 3), the velocities it moved with (T, N, 3), its targets."""
    base = paper_code.SCENES[name]
    scene = paper_code.Scene(base.script, base.dt, radius, base.walls, base.person,
                             base.bench_case)
    with tempfile.TemporaryDirectory() as tmp:
        module = paper_code.staged_scene(code, scene, {"mode": mode}, Path(tmp))
        anim, agents = paper_code.start_run(module, scene, seed, steps, together)
        poses = [[[*a.position, a.orientation] for a in agents]]
        moved = []
        with paper_code.quiet():
            for it in range(steps):
                anim.update_step(it, anim=False)
                poses.append([[*a.position, a.orientation] for a in agents])
                moved.append([[*a.linear_velocity, a.angular_velocity] for a in agents])
                if anim.has_converged(it):
                    break
        goals = np.array([[*a._goal_pose.position, a._goal_pose.orientation] for a in agents])
    return np.array(poses), np.array(moved), goals


def probe(code: Path, name: str, radius: float, mode: int, seed: int, steps: int,
          together: bool, keys: dict) -> None:
    import coord
    from coord.api import split_keys
    from coord.controllers import base as controllers

    method = paper_code.MODES[mode]
    poses, moved, goals = code_states(code, name, radius, mode, seed, steps, together)
    path, scen = SCENARIOS[name]
    sc = coord.load_scenario(ROOT / path, radius=radius, **scen)
    sc, ctrl = split_keys(method, sc, {"preset": "public_code", **keys}, source="--set")
    world = sc.build(np.random.default_rng(0))
    if name == "antipodal":  # the code's scene sits in [0, 10]^2, coord's about the origin
        goals[:, :2] -= 5.0
        poses[..., :2] -= 5.0
    pair = [int(np.argmin(np.linalg.norm(goals[:, :2] - t[:2], axis=1))) for t in world.targets]
    if sorted(pair) != list(range(world.n)):
        sys.exit(f"paper_code_probe: the code's targets do not pair with coord's ({name})")
    poses, moved = poses[:, pair], moved[:, pair]
    controller = controllers.make_controller(method, ctrl, source="--set")
    print(f"# {name} r = {radius}, {method} (preset public_code {keys or ''}), seed {seed}, "
          f"{'simultaneous' if together else 'the code in turn'}: per step the largest "
          "error of coord's next velocity from the code's state")
    print(f"{'step':>5} {'linear m/s':>11} {'angular rad/s':>14} {'robot':>6}")
    for k in range(len(moved)):
        world = sc.build(np.random.default_rng(0))
        world.poses[:] = poses[k]
        world.velocities[:] = moved[k - 1] if k else 0.0
        world.dt = sc.dt
        if k == 0:
            controller.reset(world, np.random.default_rng(0))
        world.step(controller.command(world, k * sc.dt).velocities, sc.dt)
        err = np.abs(world.velocities - moved[k])
        err[:, 2] = np.abs(np.angle(np.exp(1j * (world.velocities[:, 2] - moved[k][:, 2]))))
        worst = int(np.argmax(err.max(axis=1)))
        print(f"{k:>5} {err[:, :2].max():>11.2e} {err[:, 2].max():>14.2e} {worst:>6}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--code", type=Path, required=True, help="checkout of the paper's code")
    p.add_argument("scene", choices=list(SCENARIOS))
    p.add_argument("--r", type=float, required=True, help="the scene's radius (its --r)")
    p.add_argument("--mode", type=int, default=4, choices=sorted(paper_code.MODES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=40)
    p.add_argument("--simultaneous", action="store_true",
                   help="the code's robots command together (`paper_code.simultaneous`)")
    p.add_argument("--set", type=paper_code.assignment, action="append", default=[],
                   help="a coord key over the preset, e.g. distance=buffer")
    a = p.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    paper_code.use_checkout(a.code.resolve())
    probe(a.code.resolve(), a.scene, a.r, a.mode, a.seed, a.iterations, a.simultaneous,
          dict(a.set))


if __name__ == "__main__":
    main()
