"""The README's Python API example (run from the repository's root)."""

import coord

sc = coord.load_scenario("scenarios/antipodal.toml", radius=0.3, n_robots=6)
ep = coord.run_episode(sc, "vpfm_qp", seed=1, constraints=["robots", "omega", "speed"])
print(ep.record["outcome"])  # the record `coord run --json` prints
exp = coord.Experiment(name="mine", scenario="scenarios/antipodal.toml", methods=["vpfm", "vpf"],
                       runs=5, seed=1, grid={"radius": [0.3, 0.6]})
coord.sweep(exp, db="mine.db", jobs=2)  # or a TOML file; executor= as the CLI's
df = coord.results("mine.db")  # pandas, one row per episode
print(df.groupby(["method", "param.radius"]).t_conv_s.mean())
