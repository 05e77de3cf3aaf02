"""coord run on the inputs of recorded runs of the paper's code: Table IV's scene, paired.

    python benchmarks/paper_code_beside.py CODE_RUNS.jsonl [--out OURS.jsonl] \\
        [--experiment scenarios/paper/table4_public_code.toml]

CODE_RUNS.jsonl (e.g. results/paper_code_runs.jsonl; lines of other scenes are skipped) holds
the lines `python benchmarks/paper_code.py --code CHECKOUT runs clear_way --set "static
attractor=1"` wrote: per seed the user's start and goal the code drew, its verdict and first
contact. For each, coord runs the experiment's method and settings (its
grid's first value of every key but `attractors`, which follows the code's `static attractor`)
with `user_path` set to the code's start and goal (`table4_public_code_tables.toml`: with the
code's tables, 0.65 x 0.55). Printed: per seed both outcomes and first contacts, then
the collision counts with their Wilson 95 % intervals and the discordant pairs with the exact
two-sided sign test on them (McNemar's exact test).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from scipy.stats import binomtest

from coord import api
from coord.analysis.metrics import wilson_interval
from coord.experiments.sweep import load_experiment

ROOT = Path(__file__).resolve().parents[1]


def settings(experiment: Path) -> tuple[Any, str, dict]:
    """(scenario, method, keys) of the experiment: its grid's first value of every key, its
    method's parameters."""
    exp, scenario = load_experiment(experiment)
    method = exp.methods[0]
    keys = {k: v[0] for k, v in exp.grid.items()}
    keys.update(exp.method_params.get(method, {}))
    return api.load_scenario(scenario), method, keys


def ours(scenario: Any, method: str, keys: dict, row: dict) -> dict:
    """coord's episode on the code's run `row`: its seed, user path and attractor type."""
    attractors = "static" if row["set"].get("static attractor", 0) else "dynamic"
    ep = api.run_episode(scenario, method, row["seed"], **{**keys, "attractors": attractors},
                         user_path=[row["user_start"], row["user_goal"]])
    contact = None
    if ep.contact is not None:
        kind, a, b = ep.contact
        contact = {"kind": kind, "robot": a, "other": b}
    return {"seed": row["seed"], "outcome": ep.record["outcome"],
            "t_end": round(ep.record["steps"] * scenario.dt, 6), "contact": contact}


def sign_p(b: int, c: int) -> float:
    """Two-sided exact p of b against c discordant pairs (binomial, p = 1/2)."""
    return 1.0 if b + c == 0 else float(binomtest(b, b + c, 0.5).pvalue)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("code_runs", type=Path)
    p.add_argument("--experiment", type=Path,
                   default=ROOT / "scenarios" / "paper" / "table4_public_code.toml")
    p.add_argument("--out", type=Path)
    a = p.parse_args()
    rows = [json.loads(x) for x in a.code_runs.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if r["scene"] == "clear_way"]  # other scenes' runs are skipped
    rows.sort(key=lambda r: r["seed"])
    scenario, method, keys = settings(a.experiment)
    pairs = []
    for row in rows:
        ep = ours(scenario, method, keys, row)
        pairs.append((row, ep))
        print(f"seed {row['seed']:3d}  code {row['outcome']:<10} {row['contact'] or ''}"
              f"  coord {ep['outcome']:<10} {ep['contact'] or ''} at {ep['t_end']:g} s",
              flush=True)
        if a.out:
            with a.out.open("a") as f:
                f.write(json.dumps({**ep, "code_outcome": row["outcome"]}) + "\n")
    code = [r["outcome"] == "collision" for r, _ in pairs]
    mine = [e["outcome"] == "collision" for _, e in pairs]
    n = len(pairs)
    for name, hits in (("code", code), ("coord", mine)):
        lo, hi = wilson_interval(sum(hits), n)
        print(f"{name}: {sum(hits)} of {n} collide ({100 * sum(hits) / n:.0f} %, "
              f"95 % {100 * lo:.0f}-{100 * hi:.0f} %)")
    only_code = sum(c and not m for c, m in zip(code, mine))
    only_ours = sum(m and not c for c, m in zip(code, mine))
    print(f"both {sum(c and m for c, m in zip(code, mine))}, only the code {only_code}, only "
          f"coord {only_ours}: exact sign test p = {sign_p(only_code, only_ours):.3f}")


if __name__ == "__main__":
    main()
