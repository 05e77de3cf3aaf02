"""coord: decentralized coordination of polygon-shaped robot swarms (VPFM and baselines)."""

__version__ = "0.1.0"
