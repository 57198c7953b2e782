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

import functools
from typing import Any

import numpy as np


class Record:
    def __init__(self, **fields: Any) -> None:
        dtype = [(name, np.asarray(value).dtype, np.shape(value)) for name, value in fields.items()]
        array = np.zeros(1, dtype=dtype)
        for name, value in fields.items():
            array[name][0] = value
        self._bind(array)

    def _bind(self, array: np.ndarray) -> None:
        # array fields: views made once and kept as plain instance attributes (field access
        # on a structured array, or a __getattr__ fallback, costs about a microsecond)
        d = self.__dict__
        d["array"] = array
        for name in array.dtype.names:
            if array.dtype[name].shape:
                d[name] = array[name][0]
        # scalar fields: their (1,) views, read with [0] (a scalar is a copy, so no view of
        # it) by properties of a subclass made once per set of scalar names
        scalars = tuple(name for name in array.dtype.names if not array.dtype[name].shape)
        d["_scalars"] = {name: array[name] for name in scalars}
        object.__setattr__(self, "__class__", _with_scalars(scalars))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"use .set('{name}', value) or write into the array field in place")

    def set(self, name: str, value: Any) -> None:
        self.array[name][0] = value

    def __deepcopy__(self, memo) -> "Record":
        return _from_array(self.array.copy())

    def __reduce__(self):
        # pickled as its array: the views are rebuilt on the other side, not copied apart
        return _from_array, (self.array,)


@functools.cache
def _with_scalars(names: tuple[str, ...]) -> type:
    def getter(name: str):
        return property(lambda self: self._scalars[name][0])
    return type("Record", (Record,), {"__slots__": (), **{name: getter(name) for name in names}})


def _from_array(array: np.ndarray) -> Record:
    record = object.__new__(Record)
    record._bind(array)
    return record
