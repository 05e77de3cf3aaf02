"""Controllers, one module per method, registered by name."""

from coord.controllers import vpfm  # noqa: F401  (registers "vpfm")
from coord.controllers.base import Command, Controller, StepInfo, known, make_controller, register

__all__ = ["Command", "Controller", "StepInfo", "known", "make_controller", "register"]
