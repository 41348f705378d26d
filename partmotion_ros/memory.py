"""Keeping a long-running node's resident memory to what it holds (glibc's allocator).

glibc gives threads heap arenas of their own and keeps freed memory mapped, so a managed node that
loads and frees its method over and over wandered by a tenth in resident memory with the same
contents; one arena and a trim at cleanup hold it flat (docs/design.md). Elsewhere (another libc)
both calls do nothing.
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
    """Every thread started from now on allocates from the arenas that exist: call it before
    importing numpy or torch, whose thread pools start at import or first use (the executables
    do, first thing)."""
    if _LIBC is not None:
        _LIBC.mallopt(M_ARENA_MAX, 1)


def release_freed() -> None:
    """Collect garbage and hand the freed heap back to the system (after a method is freed)."""
    gc.collect()
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
