"""How often VPFM's robots reverse from one step to the next, with and without the public
code's acceleration limit (10 m/s^2, 10 rad/s^2): the evidence behind results/README.md's
lead finding. Runs 10 seeded episodes per case (the sweeps' seeds); about 20 s.

    OPENBLAS_NUM_THREADS=1 python benchmarks/reversals.py
"""

from __future__ import annotations

import numpy as np

from coord.experiments.run import run_episode
from coord.experiments.sweep import run_seed
from coord.sim import scenarios

CASES = (("scenarios/antipodal.toml", {"radius": 0.9}),
         ("scenarios/dense_hexagons.toml", {"radius": 0.4}))
LIMIT = {"accel_max": 10.0, "alpha_max": 10.0}


def reversals(path: str, overrides: dict, runs: int = 10) -> tuple[float, float]:
    """(share of consecutive moving steps whose displacements point apart, mean distance ratio
    of the converged runs)."""
    share, ratio = [], []
    for r in range(runs):
        ep = run_episode(scenarios.load(path, overrides), "vpfm", run_seed(2024, r), {},
                         keep_trajectory=True)
        step = np.diff(ep.trajectory[:, :, :2], axis=0)
        moving = (np.linalg.norm(step[1:], axis=-1) > 1e-4) & (
            np.linalg.norm(step[:-1], axis=-1) > 1e-4)
        share.append(float(((step[1:] * step[:-1]).sum(-1)[moving] < 0).mean()))
        if ep.record["dist_ratio"] is not None:
            ratio.append(ep.record["dist_ratio"])
    return float(np.mean(share)), float(np.mean(ratio))


if __name__ == "__main__":
    for path, over in CASES:
        (a, ra), (b, rb) = reversals(path, over), reversals(path, {**over, **LIMIT})
        print(f"{path} {over}: reversing steps {100 * a:.0f} % (distance ratio {100 * ra:.0f} %)"
              f" -> {100 * b:.0f} % ({100 * rb:.0f} %) with the acceleration limit")
