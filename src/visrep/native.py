"""A small C kernel compiled on first use: the DrQ shift of a uint8 batch straight into bf16 NHWC.

The agents' input step (random shift -> channels_last -> bf16) is three memory passes in PyTorch and
~10 ms per 256x9x84x84 batch on a 2-core CPU; this one pass takes ~3.5 ms. There is no build step at
install: the first call compiles the source below with the system C compiler (``$CC``, else ``cc`` /
``gcc``, ~0.2 s) into ``$XDG_CACHE_HOME/visrep`` (default ``~/.cache/visrep``), keyed on the source,
the compiler and this CPU's flags, written atomically. Without a compiler, or with
``VISREP_NATIVE=0``, ``library()`` is None and callers keep the PyTorch path, which gives the same
values bit for bit (tests/test_augment.py).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch
from torch import Tensor

_SOURCE = r"""
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* bf16 bit pattern of an integer 0..255: the top half of its float (exact: 8 significant bits) */
static inline uint16_t u8_to_bf16(uint8_t v) {
    float f = (float)v;
    uint32_t bits;
    memcpy(&bits, &f, 4);
    return (uint16_t)(bits >> 16);
}

/* out[b, y, x, c] = bf16(in[b, c, clamp(y + top[b]), clamp(x + left[b])]) for b < n:
   a per-sample shift with replicate borders, NCHW uint8 -> NHWC bf16 bit patterns. Row by row:
   each channel's shifted row is converted into a small planar buffer (contiguous, vectorised by the
   compiler), then interleaved into the output row (a fixed-count inner loop for 9 channels, the
   DrQ stack of 3 RGB frames). Returns 0, or -1 when the row buffer cannot be allocated. */
int shift_u8_nchw_to_bf16_nhwc(const uint8_t *in, const int64_t *top, const int64_t *left,
                               uint16_t *out, int64_t n, int64_t C, int64_t H, int64_t W) {
    uint16_t *tmp = malloc((size_t)(C * W) * sizeof(uint16_t));
    if (tmp == NULL) return -1;
    for (int64_t b = 0; b < n; b++) {
        const uint8_t *src = in + b * C * H * W;
        uint16_t *dst = out + b * H * W * C;
        const int64_t l = left[b];
        const int64_t x0 = l < 0 ? (-l < W ? -l : W) : 0;   /* x < x0 reads column 0 */
        const int64_t x1 = l > 0 ? (W - l > x0 ? W - l : x0) : W;  /* x >= x1 reads column W - 1 */
        for (int64_t y = 0; y < H; y++) {
            int64_t r = y + top[b];
            r = r < 0 ? 0 : (r >= H ? H - 1 : r);
            for (int64_t c = 0; c < C; c++) {
                const uint8_t *row = src + (c * H + r) * W;
                uint16_t *t = tmp + c * W;
                for (int64_t x = 0; x < x0; x++) t[x] = u8_to_bf16(row[0]);
                for (int64_t x = x0; x < x1; x++) t[x] = u8_to_bf16(row[x + l]);
                for (int64_t x = x1; x < W; x++) t[x] = u8_to_bf16(row[W - 1]);
            }
            uint16_t *o = dst + y * W * C;
            if (C == 9) {
                for (int64_t x = 0; x < W; x++) {
                    uint16_t *q = o + x * 9;
                    for (int c = 0; c < 9; c++) q[c] = tmp[c * W + x];
                }
            } else {
                for (int64_t x = 0; x < W; x++)
                    for (int64_t c = 0; c < C; c++) o[x * C + c] = tmp[c * W + x];
            }
        }
    }
    free(tmp);
    return 0;
}
"""

_pool: tuple[int, int, ThreadPoolExecutor] | None = None  # (pid, workers, pool)
_pool_lock = threading.Lock()


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.processor()


def _cache_dir() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "visrep"


def _compile(cc: str, target: Path) -> bool:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        source = Path(tmp) / "kernels.c"
        source.write_text(_SOURCE)
        built = Path(tmp) / "kernels.so"
        for flags in (["-O3", "-march=native"], ["-O3"]):  # -march=native is the fast one; not every cc has it
            result = subprocess.run([cc, *flags, "-shared", "-fPIC", str(source), "-o", str(built)],
                                    capture_output=True, timeout=120)
            if result.returncode == 0:
                os.replace(built, target)  # atomic: a concurrent process sees no half-written library
                return True
    return False


def _opted_out() -> bool:
    return os.environ.get("VISREP_NATIVE", "1") == "0"


def status() -> str:
    """One line for ``visrep doctor``: the kernel in use, or why not."""
    if _opted_out():
        return "off (VISREP_NATIVE=0): the PyTorch input path"
    lib = library()
    if lib is None:
        return "not available (no working C compiler: set CC or install gcc): the PyTorch input path"
    return f"compiled: {lib._name}"


@functools.lru_cache(maxsize=1)
def library() -> ctypes.CDLL | None:
    """The compiled kernels, or None (no compiler, ``VISREP_NATIVE=0``, or the build failed)."""
    if _opted_out() or not platform.system() == "Linux":
        return None
    cc = next((path for name in (os.environ.get("CC"), "cc", "gcc") if name and (path := shutil.which(name))), None)
    if cc is None:
        return None
    key = hashlib.sha256("\0".join((_SOURCE, cc, _cpu_flags(), platform.machine())).encode()).hexdigest()[:16]
    target = _cache_dir() / f"kernels-{key}.so"
    try:
        if not target.exists() and not _compile(cc, target):
            return None
        lib = ctypes.CDLL(str(target))  # ctypes releases the GIL during calls: threads run in parallel
    except (OSError, subprocess.SubprocessError):
        return None
    fn = lib.shift_u8_nchw_to_bf16_nhwc
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int64] * 4
    return lib


def _workers(threads: int) -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:  # one pool per process and size (a forked child builds its own)
        if _pool is None or _pool[0] != os.getpid() or _pool[1] != threads:
            if _pool is not None and _pool[0] == os.getpid():
                _pool[2].shutdown(wait=False)  # the thread count changed: retire the old workers
            _pool = (os.getpid(), threads, ThreadPoolExecutor(threads, thread_name_prefix="visrep-native"))
        return _pool[2]


def shift_to_bf16_channels_last(x: Tensor, top: Tensor, left: Tensor) -> Tensor | None:
    """``x`` (B, C, H, W) uint8 shifted by (top[b], left[b]) with replicate borders, as a bf16
    channels_last tensor, in one pass split over ``torch.get_num_threads()`` threads; None when the
    kernel is not available or the input is not a contiguous CPU uint8 batch."""
    lib = library()
    if (lib is None or x.device.type != "cpu" or x.dtype != torch.uint8 or x.ndim != 4
            or not x.is_contiguous() or x.shape[0] == 0):
        return None
    b, c, h, w = x.shape
    top, left = top.to("cpu", torch.int64).contiguous(), left.to("cpu", torch.int64).contiguous()
    out = torch.empty((b, c, h, w), dtype=torch.bfloat16, memory_format=torch.channels_last)
    threads = max(1, min(torch.get_num_threads(), b))
    bounds = [b * i // threads for i in range(threads + 1)]
    fn = lib.shift_u8_nchw_to_bf16_nhwc

    def part(i: int) -> None:
        lo, hi = bounds[i], bounds[i + 1]
        if fn(x[lo].data_ptr(), top[lo:].data_ptr(), left[lo:].data_ptr(), out[lo].data_ptr(), hi - lo, c, h, w):
            raise MemoryError(f"visrep native shift: no memory for a {c}x{w} row buffer")

    if threads == 1:
        part(0)
    else:
        list(_workers(threads).map(part, range(threads)))
    return out
