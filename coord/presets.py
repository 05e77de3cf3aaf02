"""Named presets: a method run as some known code runs it, expanded into explicit keys.

A preset gives, per method, controller config keys, and scenario keys (the same for every
method it covers). `preset = "NAME"` in an experiment's `[method_params.METHOD]` (or
`--set preset=NAME` on `coord run`) expands to those keys; a key written beside the preset
wins over it. Expansion happens before a run is keyed and stored, so the stored parameters
are explicit (editing a preset never silently matches old episodes) and name the preset
(`preset` stays in the stored method parameters, for the tables' labels).

`public_code`: the paper's public code (GitHub Mikasatlx/VPFM-BioRob-EPFL), as far as this
project knows it: its LASA-library modulation (E from the radial direction, no tail effect,
modulation only where Gamma < 1.5, one faded neighbour velocity per point, neighbours
combined in angle space), repulsion from the nearest object only, its Safe-HDSM safety module,
DSM's emergency push inside Gamma < 1.01 (a radial push replacing the modulated velocity),
its Gamma (1 + (d - b), floored at 1.001 inside the buffer), its fusion weights (r_sen /
(Gamma - 1) - 1, zero beyond the sensing range) and output stage (clipped to 0.6 m/s and 1.5
rad/s, the acceleration limits, then low-pass 0.75 / 0.25, robots within 0.03 m / 0.03 rad of
their targets on which no repulsion acts stopped), and its runtime's acceleration limits (10
m/s^2, 10 rad/s^2) and angular speed limit (1.5 rad/s for every robot, its parameter files'
value). The paper's metrics stay (tolerances 0.05 m / 0.05 rad, its starts).

`rti_loose`: CBF-MPC's real-time iteration (one QP per step from the shifted plan) with hpipm
stopped at loose residuals (1e-1 stationarity, 1e-2 the rest): on `antipodal_10` about 3x
less time per iteration than IPOPT, its first control 0.085 from a converged solve at the
median (see coord/controllers/cbf_mpc/README.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from coord.errors import CoordError

PRESET_KEY = "preset"


@dataclass(frozen=True)
class Preset:
    name: str
    doc: str
    methods: dict[str, dict[str, Any]]  # method -> its controller config keys
    scenario: dict[str, Any] = field(default_factory=dict)  # scenario keys


_REGISTRY: dict[str, Preset] = {}


def register(preset: Preset) -> Preset:
    """Make a preset available by its name; a name registered twice is an error."""
    if preset.name in _REGISTRY:
        raise ValueError(f"preset {preset.name!r} is already registered")
    _REGISTRY[preset.name] = preset
    return preset


def known() -> list[str]:
    return sorted(_REGISTRY)


def for_method(method: str) -> list[str]:
    """The presets that cover `method`."""
    return [name for name in known() if method in _REGISTRY[name].methods]


def get(name: Any, method: str, *, file: str | None = None,
        field: str = PRESET_KEY) -> Preset:
    """The preset `name` for `method`; unknown or not covering the method: a CoordError."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise CoordError(f"unknown preset {name!r} (known: {', '.join(known())})",
                         file=file, field=field)
    preset = _REGISTRY[name]
    if method not in preset.methods:
        raise CoordError(f"preset {name!r} has no settings for {method!r} (it covers: "
                         f"{', '.join(sorted(preset.methods))})", file=file, field=field)
    return preset


def expand(method: str, params: dict[str, Any] | None, *, file: str | None = None,
           field: str = PRESET_KEY) -> tuple[dict[str, Any], dict[str, Any]]:
    """(controller keys, scenario keys) of `params` with its preset (if any) expanded; the
    explicit keys of `params` win, and `preset` itself stays in the controller keys."""
    params = dict(params or {})
    if PRESET_KEY not in params:
        return params, {}
    preset = get(params[PRESET_KEY], method, file=file, field=field)
    return {**preset.methods[method], **params}, dict(preset.scenario)


def strip(params: dict[str, Any]) -> dict[str, Any]:
    """The controller keys without the preset's name (what the config dataclass takes)."""
    return {k: v for k, v in params.items() if k != PRESET_KEY}


_CODE_MODULATION = {"no_tail_effect": True, "modulation_cutoff": 1.5, "radial_basis": True,
                    "neighbor_velocity": "public_code", "combine": "angle"}
_CODE_GAMMA = {"distance": "public_code"}  # its Gamma, shared by the four methods
_CODE_OUTPUT = {"fusion_weights": "public_code", "code_output_filter": True, "accel_in_output": True,
                "stop_when_converged": True, "stop_tolerance": 0.03}

register(Preset(
    name="public_code",
    doc="the paper's public code: its departures for the method, its acceleration limits and "
        "its angular speed limit",
    methods={
        "vpfm": {**_CODE_MODULATION, "repulsion_from": "nearest", **_CODE_GAMMA, **_CODE_OUTPUT},
        "vpf": {"repulsion_from": "nearest", **_CODE_GAMMA, **_CODE_OUTPUT},
        "dsm": {**_CODE_MODULATION, **_CODE_GAMMA, "emergency_gamma": 1.01,
                "emergency_push": "public_code", **_CODE_OUTPUT},
        "safe_hdsm": {**_CODE_MODULATION, **_CODE_GAMMA, "safety": "public_code",
                      **_CODE_OUTPUT},
    },
    scenario={"accel_max": 10.0, "alpha_max": 10.0, "omega_max": 1.5},
))

register(Preset(
    name="rti_loose",
    doc="CBF-MPC's real-time iteration, its QP (hpipm) stopped at loose residuals",
    methods={"cbf_mpc": {"nlp_solver": "rti", "solver_options": {"qpsol_options": {"hpipm": {
        "iter_max": 50, "mode": "speed", "res_g_max": 1e-1, "res_b_max": 1e-2,
        "res_d_max": 1e-2, "res_m_max": 1e-2}}}}},
))
