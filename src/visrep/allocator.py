"""The process allocator setting for training and benchmarks (glibc ``mallopt``; imports no torch)."""

from __future__ import annotations

import ctypes
import os
import sys

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # glibc <malloc.h> mallopt parameters
_malloc_tuned = False


def tune_malloc() -> bool:
    """Keep freed memory in the process heap instead of returning it to the OS (glibc only).

    By default glibc serves blocks over 32 MB (and, after trimming, freed heap tops) with fresh
    ``mmap`` pages, so each update's large activation tensors page-fault on first touch: a bf16 pixel
    update at batch 256 spends ~15 % of its time there and an fp32 one ~45 % (``visrep bench
    throughput`` measures both settings side by side). ``M_MMAP_MAX=0`` serves every block from the
    heap, ``M_TRIM_THRESHOLD`` = 2 GB keeps it; the cost is that the peak heap stays mapped.
    ``VISREP_MALLOC=default`` opts out. Returns whether the setting is (now) active.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return True
    if os.environ.get("VISREP_MALLOC", "tuned") == "default" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        _malloc_tuned = bool(libc.mallopt(_M_MMAP_MAX, 0)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to tune
        return False
    return _malloc_tuned


def malloc_tuned() -> bool:
    return _malloc_tuned
