"""The C heap of a process that runs closed loops: kept, not handed back every step.

Each step of a large swarm allocates and frees some megabytes of arrays (the proximity rows,
the kernel's outputs, the QP data). With glibc's defaults the freed top of the heap is
returned to the system after the step and the next step faults the same pages in again
(about 380 page faults per `vpfm_qp` call on 200 robots). `keep_heap` sets glibc's
M_TOP_PAD, the memory kept at the top of the heap when it shrinks and added when it grows,
to 64 MB: those pages stay mapped (`vpfm_qp` on `lattice_200` about 5 % faster, alternated
in one session; 19 robots unchanged). Nothing computed changes. Elsewhere (no glibc
`mallopt`) it does nothing.
"""

from __future__ import annotations

import ctypes

M_TOP_PAD = -2  # glibc's mallopt parameter number
TOP_PAD = 64 << 20  # [bytes]

_kept = False


def keep_heap() -> bool:
    """Set M_TOP_PAD once per process; True where glibc took it."""
    global _kept
    if not _kept:
        try:
            mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
        except (AttributeError, OSError):
            return False
        mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
        _kept = bool(mallopt(M_TOP_PAD, TOP_PAD))
    return _kept
