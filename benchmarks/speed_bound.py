"""How close converged runs come to the speed bound: per stored episode, the time its slowest
robot needs on a straight line at its own v_max (max_i |start_i - target_i| / v_max_i, from the
episode's seeded world), and the run's T_conv divided by it.

    python benchmarks/speed_bound.py [--db results/results.db] [EXPERIMENT ...]

Default experiments: the CBF-MPC rows of Tables I and II at r = 0.1 m. A ratio near 1 means
the method drives the binding robot straight at full speed: no weight or horizon can make it
converge sooner, only a higher speed limit.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coord.experiments.sweep import load_experiment  # noqa: E402
from coord.sim import scenarios  # noqa: E402

DEFAULT = ("table1_cbf_mpc", "table2_cbf_mpc")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiments", nargs="*", default=list(DEFAULT))
    ap.add_argument("--db", default=str(ROOT / "results" / "results.db"))
    a = ap.parse_args()
    conn = sqlite3.connect(f"file:{a.db}?mode=ro", uri=True)
    for name in a.experiments:
        exp, path = load_experiment(ROOT / "scenarios" / "paper" / f"{name}.toml")
        bounds, ratios = [], []
        for params, seed, rec in conn.execute(
                "SELECT params, seed, record FROM episodes WHERE experiment = ?", (name,)):
            scenario_keys = {k: v for k, v in json.loads(params).items() if "." not in k}
            sc = scenarios.load(path, scenario_keys)
            world = scenarios.build(sc, np.random.default_rng(seed))
            straight = np.hypot(*(world.poses[:, :2] - world.targets[:, :2]).T)
            bound = float(np.max(straight / world.v_max))
            bounds.append(bound)
            record = json.loads(rec)
            if record["outcome"] == "converged":
                ratios.append(record["t_conv_s"] / bound)
        if not bounds:
            print(f"{name}: no stored episodes")
            continue
        print(f"{name}: bound {np.mean(bounds):.2f} s (min {np.min(bounds):.2f}, max "
              f"{np.max(bounds):.2f}) over {len(bounds)} runs; T_conv / bound over the "
              f"{len(ratios)} converged: mean {np.mean(ratios):.3f}, min {np.min(ratios):.3f}, "
              f"max {np.max(ratios):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
