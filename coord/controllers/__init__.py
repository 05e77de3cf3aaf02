"""Controllers, one module per method, registered by name."""

from coord.controllers import dsm, safe_hdsm, vpf, vpfm  # noqa: F401  (register themselves)
from coord.controllers.base import Command, Controller, StepInfo, known, make_controller, register

__all__ = ["Command", "Controller", "StepInfo", "known", "make_controller", "register"]
