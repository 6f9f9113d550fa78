"""``fma32``: float32 a × b + c rounded once, for kernels that must give OpenCV's bits.

OpenCV's SIMD paths use fused multiply-adds (``cv2.scaleAdd``; ``cv2.remap``'s
bilinear INTER_LINEAR on float images); Numba without ``fastmath`` never fuses
``a * b + c``, so a kernel reproducing them calls LLVM's ``fma`` through this.
Numba's cache keys on the calling kernel's file: a change here must touch its callers.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numba import types
from numba.extending import intrinsic


def _fma_typing(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fma(*args)

    return sig, codegen


#: float32 ``a * b + c`` with one rounding (callable from kernels only; float32 arguments).
fma32 = cast(Callable[[np.float32, np.float32, np.float32], np.float32], intrinsic(_fma_typing))
