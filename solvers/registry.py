"""Name -> back-end factory registry (the package's only mutable global state).

Factories import their back-end module lazily, so ``import solvers`` loads no solver
library. ``register`` rejects a name that is already taken.
"""

from __future__ import annotations

from collections.abc import Callable

from solvers.base import Settings, Solver
from solvers.casadi_ import PLUGINS as CASADI_PLUGINS
from solvers.casadi_ import REFUSED as CASADI_REFUSED

Factory = Callable[[Settings], Solver]


class UnknownSolverError(ValueError):
    """``make_solver`` got a name that is not registered."""


class DuplicateSolverError(ValueError):
    """``register`` got a name that is already registered."""


_REGISTRY: dict[str, Factory] = {}

_REFUSED = {f"casadi-{plugin}": why for plugin, why in CASADI_REFUSED.items()}


def register(name: str, factory: Factory) -> None:
    """Register ``factory(settings) -> Solver`` under ``name``; a taken name raises."""
    if name in _REGISTRY:
        raise DuplicateSolverError(f"a back-end named {name!r} is already registered")
    _REGISTRY[name] = factory


def available() -> list[str]:
    """Registered back-end names, sorted (registered, not necessarily importable)."""
    return sorted(_REGISTRY)


def make_solver(name: str, settings: Settings | str = "default") -> Solver:
    """A new solver for back-end ``name`` with ``settings`` (a ``Settings`` or profile name).

    Raises ``UnknownSolverError`` (listing the available names) for an unknown name and
    ``ImportError`` when the back-end's library is not installed.
    """
    if name not in _REGISTRY:
        why = f" ({_REFUSED[name]})" if name in _REFUSED else ""
        raise UnknownSolverError(
            f"unknown solver back-end {name!r}{why}; available: {', '.join(available())}"
        )
    s = Settings.profile(settings) if isinstance(settings, str) else settings
    return _REGISTRY[name](s)


def _lstsq(s: Settings) -> Solver:
    from solvers.lstsq import LstsqSolver

    return LstsqSolver(s)


def _osqp(s: Settings) -> Solver:
    from solvers.osqp_ import OsqpSolver

    return OsqpSolver(s)


def _clarabel(s: Settings) -> Solver:
    from solvers.clarabel_ import ClarabelSolver

    return ClarabelSolver(s)


def _cvxpy(solver: str) -> Factory:
    def make(s: Settings) -> Solver:
        from solvers.cvxpy_ import CvxpySolver

        return CvxpySolver(s, solver=solver)

    return make


def _casadi(plugin: str) -> Factory:
    def make(s: Settings) -> Solver:
        from solvers.casadi_ import CasadiSolver

        return CasadiSolver(s, plugin=plugin)

    return make


register("lstsq", _lstsq)
register("osqp", _osqp)
register("clarabel", _clarabel)
register("cvxpy-clarabel", _cvxpy("CLARABEL"))
register("cvxpy-osqp", _cvxpy("OSQP"))
for _plugin in CASADI_PLUGINS:
    register(f"casadi-{_plugin}", _casadi(_plugin))
