"""The project's scenario files, for the diagnostics that time fixed cases (bench, profiles):
from the source checkout, or from where a wheel installs them (``share/coord/scenarios`` under
the environment's data path, `pyproject.toml`'s data-files)."""

from __future__ import annotations

import sysconfig
from pathlib import Path

from coord.errors import CoordError

_CHECKOUT = Path(__file__).resolve().parents[2] / "scenarios"
_INSTALLED = Path(sysconfig.get_path("data")) / "share" / "coord" / "scenarios"


def scenario_file(name: str, *, places: tuple[Path, ...] = (_CHECKOUT, _INSTALLED)) -> Path:
    """The shipped scenario file `name` (e.g. "antipodal.toml")."""
    for folder in places:
        if (folder / name).is_file():
            return folder / name
    raise CoordError(f"the shipped scenario {name!r} is in none of "
                     f"{', '.join(str(p) for p in places)} (a checkout's scenarios/ or an "
                     "installed wheel's share/coord/scenarios)", field="scenario")
