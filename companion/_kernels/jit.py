"""The one place that configures numba for this project.

Kernels are compiled with `cache=True` so a process pays compilation once per source
change. numba's own cache invalidation only looks at the file that defines a function,
not at the files of the functions it calls; a stale caller would silently run old maths.
So the cache directory is keyed by a hash of every kernel-defining source file:
any edit to any of them starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]


def _source_hash() -> str:
    """Hash of every source file that defines kernels (those that use `@kernel`)."""
    digest = hashlib.sha256()
    for package in ("companion", "sitl"):
        for path in sorted((_ROOT / package).rglob("*.py")):
            source = path.read_bytes()
            if b"@kernel" in source:
                digest.update(str(path.relative_to(_ROOT)).encode())
                digest.update(source)
    return digest.hexdigest()[:16]


if "NUMBA_CACHE_DIR" not in os.environ:
    _cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ehgo-companion-numba"
    os.environ["NUMBA_CACHE_DIR"] = str(_cache_root / _source_hash())

import numba  # noqa: E402  (must follow the environment set-up above)

numba.config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


def kernel(fn):
    """Compile `fn` as a cached, nopython, non-fastmath (bit-reproducible) kernel."""
    return numba.njit(cache=True, fastmath=False, nogil=True)(fn)


def kernel_step(fn):
    """A kernel that is a step of other kernels (or a small law they call once a model):
    inlined into its callers at numba's IR level, since a call between separately compiled
    kernels costs some tens of nanoseconds (their arrays cross as unpacked structures) and
    the control tick is written as a sequence of steps, several per model of the family.
    Callable from Python too, as a kernel. (Its name keeps `@kernel` in the source, so the
    cache key above sees the file.)"""
    return numba.njit(cache=True, fastmath=False, nogil=True, inline="always")(fn)
