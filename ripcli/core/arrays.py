"""Array conventions every module shares: the float64 alias and read-only copies.

Core module: numpy only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def frozen_array(values: Any, *, ndim: int, name: str) -> FloatArray:
    """A read-only float64 copy of ``values`` with ``ndim`` dimensions (ValueError names ``name``).

    An array that is already read-only float64 and owns its memory is taken as it is, not copied: no one
    can write it, and a long log's reader hands its arrays over so (no second copy of 3.6 M samples)."""
    if isinstance(values, np.ndarray) and values.dtype == np.float64 and values.flags.owndata \
            and not values.flags.writeable and values.ndim == ndim:
        return values
    array = np.array(values, dtype=np.float64, copy=True)
    if array.ndim != ndim:
        raise ValueError(f"`{name}` must have {ndim} dimension(s), got shape {array.shape}.")
    array.setflags(write=False)
    return array
