"""The one way reconstruction kernels are compiled: Numba, single-threaded, GIL released.

Why Numba: the per-pixel chains (lens undistortion, Newton steps, mirror geometry)
cost NumPy one pass over memory per operation and a fresh temporary per pass
(page faults dominate at full resolution); a compiled loop keeps them in registers.
Why these options:

- ``nogil``: kernels run on the tile's row-strip threads (``run_strips``), which
  share the cores; no Numba threading layer, so ``ProcessOptions.threads`` (and the
  workers of ``paintscan process``) stay the only parallelism.
- ``cache``: the compiled code is kept beside the module (``__pycache__``), so only
  the first run on a machine pays the compilation (seconds).
- ``error_model="numpy"``: a float division by zero gives inf/NaN as in NumPy, and
  without the Python-style check in the loop LLVM can vectorise it.
- no ``fastmath``: IEEE arithmetic in the written order, so a kernel that does
  NumPy's operations in NumPy's order returns NumPy's bits.

Numba's cache checks only the compiled function's own file: a kernel that calls a
kernel or intrinsic defined in another file keeps its stale machine code after that
file changes. So a module's kernels live in that module (``geometry_kernels.py``
holds every camera-model kernel for this reason); the one exception, ``fma.py``'s
``fma32``, says so, and ``make clean`` removes the caches.

Write loops over short fixed-size blocks of points (inner loops without
branches) where a per-point chain is long: LLVM vectorises those, not a loop
with an inner iteration per point.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(func: F) -> F:
    """Compile ``func`` with the options above (its signature is taken at the first call)."""
    return cast(F, numba.njit(nogil=True, cache=True, error_model="numpy")(func))
