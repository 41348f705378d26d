"""Keeping a long-running node's resident memory to what it holds (glibc's allocator).

glibc gives threads heap arenas of their own and keeps freed memory mapped. In a managed node
that loads and frees its method over and over, that showed as resident memory wandering 380 to
427 MB after cleanups with the same contents; with one arena and the freed memory trimmed at
cleanup it stayed at 372-373 MB over 30 cycles, and the encode took as long (docs/design.md).
Elsewhere (another libc) both calls do nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc

M_ARENA_MAX = -8  # mallopt's parameter, glibc's malloc.h


def _glibc():
    name = ctypes.util.find_library("c")
    lib = ctypes.CDLL(name) if name else None
    return lib if lib is not None and hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim") else None


_LIBC = _glibc()


def one_arena() -> None:
    """Every thread started from now on allocates from the arenas that exist (call first thing)."""
    if _LIBC is not None:
        _LIBC.mallopt(M_ARENA_MAX, 1)


def release_freed() -> None:
    """Collect garbage and hand the freed heap back to the system (after a method is freed)."""
    gc.collect()
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
