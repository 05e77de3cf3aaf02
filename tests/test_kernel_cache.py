"""The compiled kernels' numba caches follow the sources they inline: the DS kernel's
(`coord/controllers/ds/fields.py`) and sensing's (`coord/sim/point_queries.py`), and every
other cached function calling compiled code of another module.

numba keys a cached function on its own file only; the kernel inlines the paper's equations
from another file, sensing the point-to-polygon query, so without a key over those sources an
edit of an equation would run against the old compiled code.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import numpy as np
from coord.controllers import make_controller
from coord.controllers.ds.kernel import point_velocities
from coord.sim import scenarios
from coord.sim.proximity import sense
sc = scenarios.load({scenario!r}, {{"radius": 0.9}})
world = scenarios.build(sc, np.random.default_rng(0))
ctrl = make_controller("vpfm", {{}})
prox = sense(world)
xdot, _, _ = point_velocities(world, prox, world.control_targets(), ctrl.switches)
print(repr(float(np.abs(xdot).sum())))
"""

_SENSE_PROBE = """
import numpy as np
from coord.sim import scenarios
from coord.sim.proximity import sense
sc = scenarios.load({scenario!r}, {{"radius": 0.9}})
world = scenarios.build(sc, np.random.default_rng(0))
print(repr(float(sense(world).distance.sum())))
"""


def _probe(tree: Path, probe: str = _PROBE) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)  # the in-tree cache beside each source
    code = probe.format(scenario=str(ROOT / "scenarios" / "antipodal.toml"))
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def test_editing_an_inlined_equation_recompiles_the_cached_kernel(tmp_path):
    shutil.copytree(ROOT / "coord", tmp_path / "coord")  # with its warm numba caches
    before = _probe(tmp_path)
    fields = tmp_path / "coord" / "controllers" / "ds" / "fields.py"
    text = fields.read_text()
    old = "return hx - x, hy - y"  # the attraction (1)
    assert old in text
    fields.write_text(text.replace(old, "return 2.0 * (hx - x), 2.0 * (hy - y)"))
    after = _probe(tmp_path)
    assert after != before


def test_editing_the_inlined_distance_query_recompiles_cached_sensing(tmp_path):
    shutil.copytree(ROOT / "coord", tmp_path / "coord")
    before = _probe(tmp_path, _SENSE_PROBE)
    queries = tmp_path / "coord" / "sim" / "point_queries.py"
    text = queries.read_text()
    old = "return np.sqrt(best), bx, by, crossings % 2 == 1"  # point_to_polygon's distance
    assert old in text
    queries.write_text(text.replace(old, "return 2.0 * np.sqrt(best), bx, by, crossings % 2 == 1"))
    after = _probe(tmp_path, _SENSE_PROBE)
    assert after != before


def test_the_key_covers_the_kernel_and_the_equations_it_inlines():
    from coord.controllers.ds import kernel
    from coord.sim.cache_key import inlined_sources, sources_stamp

    files = inlined_sources(kernel.__name__)
    assert [Path(f).name for f in files] == ["combinations.py", "fields.py", "kernel.py"]
    assert len(sources_stamp(files)) == 64 and sources_stamp(files) != sources_stamp(files[:1])
    # the switches' values are compiled in as constants: their file is stamped as well
    assert [Path(f).name for f in kernel.STAMPED_SOURCES] == [
        "combinations.py", "fields.py", "kernel.py", "switches.py"]


def _compiled_callees(dispatcher, seen: set) -> set:
    """The numba functions `dispatcher` calls (by global or closure name), transitively."""
    from numba.core.dispatcher import Dispatcher

    f = dispatcher.py_func
    names = set(f.__code__.co_names) | set(f.__code__.co_freevars)
    scope = dict(f.__globals__)
    scope.update(zip(f.__code__.co_freevars, (c.cell_contents for c in f.__closure__ or ())))
    out = set()
    for name in names:
        v = scope.get(name)
        if isinstance(v, Dispatcher) and v not in seen:
            seen.add(v)
            out |= {v} | _compiled_callees(v, seen)
    return out


def test_every_cached_function_inlining_another_module_is_stamped():
    """A cached numba function that calls compiled code of another file must hold a stamp
    of those sources in its closure (`coord.sim.cache_key`); found by walking every module."""
    import importlib
    import pkgutil

    from numba.core.dispatcher import Dispatcher

    import coord

    unstamped, stamped = [], 0
    for info in pkgutil.walk_packages(coord.__path__, "coord."):
        if info.name.endswith("__main__"):
            continue
        mod = importlib.import_module(info.name)
        for name, v in vars(mod).items():
            if not (isinstance(v, Dispatcher) and v.py_func.__module__ == mod.__name__
                    and type(v._cache).__name__ != "NullCache"):  # cache=True
                continue
            others = {c.py_func.__module__ for c in _compiled_callees(v, set())} - {mod.__name__}
            if others and v.py_func.__closure__ is None:
                unstamped.append(f"{mod.__name__}.{name} inlines {sorted(others)}")
            stamped += bool(others)
    assert not unstamped
    assert stamped >= 5  # the DS kernel, robot and wall sensing, the world's two kernels
