"""Named kernel arguments packed in one numpy structured record.

A kernel that takes a NamedTuple of a few dozen arrays and numbers pays numba ~10 us a
call just to unbox it; the control tick itself costs less. A record (a length-1
structured array whose fields are the scalars and fixed-shape arrays) crosses into a
kernel as one buffer, in under a microsecond, and kernels read `P = params[0]; P.mass`.

`Record(**fields)` builds one from example values (their dtypes and shapes become the
fields); attribute access from Python returns views for array fields (writes go through)
and numpy scalars for scalar fields (set those with `record.set(name, value)`).
"""

from __future__ import annotations

from typing import Any

import numpy as np


class Record:
    __slots__ = ("array", "_views")

    def __init__(self, **fields: Any) -> None:
        dtype = [(name, np.asarray(value).dtype, np.shape(value)) for name, value in fields.items()]
        array = np.zeros(1, dtype=dtype)
        for name, value in fields.items():
            array[name][0] = value
        self._bind(array)

    def _bind(self, array: np.ndarray) -> None:
        object.__setattr__(self, "array", array)
        # array fields: views made once (field access on a structured array is slow)
        views = {name: array[name][0] for name in array.dtype.names if array.dtype[name].shape}
        object.__setattr__(self, "_views", views)

    def __getattr__(self, name: str) -> Any:
        view = self._views.get(name)
        if view is not None:
            return view
        try:
            return self.array[name][0]
        except ValueError:
            raise AttributeError(name) from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"use .set('{name}', value) or write into the array field in place")

    def set(self, name: str, value: Any) -> None:
        self.array[name][0] = value

    def __deepcopy__(self, memo) -> "Record":
        new = object.__new__(Record)
        new._bind(self.array.copy())
        return new
