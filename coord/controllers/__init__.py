"""Controllers, one module per method, registered by name."""

from coord.controllers import polytopic_vo  # noqa: F401  (each module registers its controller)
from coord.controllers.base import Command, Controller, StepInfo, known, make_controller, register
from coord.controllers.cbf_mpc import controller as cbf_mpc  # noqa: F401
from coord.controllers.ds import dsm, safe_hdsm, vpf, vpfm  # noqa: F401
from coord.controllers.qp import vpfm_qp  # noqa: F401

__all__ = ["Command", "Controller", "StepInfo", "known", "make_controller", "register"]
