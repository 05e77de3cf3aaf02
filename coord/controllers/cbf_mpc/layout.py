"""Index layout of a CBF-MPC NLP: where every block of the decision vector and the rows is."""

from __future__ import annotations

from typing import Any

import numpy as np


class Layout:
    """Blocks of z and g added in order, each under a key whose last entry is its stage k.

    `z[key]`, `g[key]` are the blocks' index arrays; `z_stage`, `g_stage` every element's
    stage; `equality` marks the rows that are equalities whenever their block is active."""

    def __init__(self, cfg: Any):
        self.cfg = cfg
        self.z: dict[tuple, np.ndarray] = {}
        self.g: dict[tuple, np.ndarray] = {}
        self.z_syms: list[Any] = []
        self.g_exprs: list[Any] = []
        self._z_stage: list[int] = []
        self._g_stage: list[int] = []
        self._eq: list[bool] = []
        self.nz = self.ng = 0

    def var(self, key: tuple, sym: Any) -> np.ndarray:
        idx = np.arange(self.nz, self.nz + sym.numel())
        self.z[key], self.nz = idx, self.nz + idx.size
        self.z_syms.append(sym)
        self._z_stage += [key[-1]] * idx.size
        return idx

    def row(self, key: tuple, expr: Any, equality: bool | list[bool]) -> np.ndarray:
        idx = np.arange(self.ng, self.ng + expr.numel())
        self.g[key], self.ng = idx, self.ng + idx.size
        self.g_exprs.append(expr)
        self._g_stage += [key[-1]] * idx.size
        self._eq += list(equality) if isinstance(equality, list) else [equality] * idx.size
        return idx

    @property
    def z_stage(self) -> np.ndarray:
        return np.array(self._z_stage, int)

    @property
    def g_stage(self) -> np.ndarray:
        return np.array(self._g_stage, int)

    @property
    def equality(self) -> np.ndarray:
        return np.array(self._eq, bool)

    def stack(self, key: str) -> np.ndarray:
        """(stages, size) indices of the blocks (key, k) in stage order."""
        blocks = sorted((k[-1], v) for k, v in self.z.items() if k[0] == key)
        return np.array([v for _, v in blocks], int)

    def shift(self, which: str) -> np.ndarray:
        """Index map of a one-step shift (block (..., k) takes block (..., k + 1), the last
        of each kind repeats): new = old[shift]."""
        blocks = self.z if which == "z" else self.g
        out = np.arange(self.nz if which == "z" else self.ng)
        for key, idx in blocks.items():
            nxt = blocks.get((*key[:-1], key[-1] + 1))
            if nxt is not None and nxt.size == idx.size:
                out[idx] = nxt
        return out
