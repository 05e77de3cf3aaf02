"""Controllers, one module per method, registered by name."""

from coord.controllers import (  # noqa: F401  (each module registers its controller)
    cbf_mpc,
    dsm,
    polytopic_vo,
    safe_hdsm,
    vpf,
    vpfm,
    vpfm_qp,
)
from coord.controllers.base import Command, Controller, StepInfo, known, make_controller, register

__all__ = ["Command", "Controller", "StepInfo", "known", "make_controller", "register"]
