"""Small C kernels compiled on first use: the bf16 agents' input pass and, on AMX, their conv forwards.

1. ``shift_to_bf16_channels_last``: the DrQ shift of a uint8 batch straight into bf16 NHWC. In
   PyTorch this step (random shift -> channels_last -> bf16) is three memory passes, ~10 ms per
   256x9x84x84 batch on a 2-core CPU; this one pass takes ~3.5 ms.
2. ``conv3x3_relu``: relu(conv 3x3) forwards of the DrQ trunk on AMX tiles (the stride-2 first conv
   over a stack of <= 10 channels, ~2x oneDNN's speed there; the stride-1 32k-channel convs), with
   oneDNN's values (tests/test_fused.py). Only where the CPU and compiler have AMX-BF16.

There is no build step at install: the first call compiles the source below with the system C
compiler (``$CC``, else ``cc`` / ``gcc``, ~0.5 s) into ``$XDG_CACHE_HOME/visrep`` (default
``~/.cache/visrep``), keyed on the source, the compiler, the flags and this CPU's flags, written
atomically. Built with OpenMP, the kernels run on torch's own OpenMP threads (the library links
``libgomp.so.1``, which the loader resolves to the copy torch already loaded); without it, on a
small thread pool of their own. Without a compiler, or with ``VISREP_NATIVE=0``, ``library()`` is
None and callers keep the PyTorch / oneDNN path, which gives the same values (bit for bit for the
shift, tests/test_augment.py).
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
    int failed = 0;
#ifdef _OPENMP
#pragma omp parallel reduction(|: failed)
#endif
    {
    uint16_t *tmp = malloc((size_t)(C * W) * sizeof(uint16_t));
    failed = tmp == NULL;
#ifdef _OPENMP
#pragma omp for schedule(static)
#endif
    for (int64_t b = 0; b < n; b++) {
        if (tmp == NULL) continue;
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
    }
    return failed ? -1 : 0;
}

/* 1 when built with OpenMP: the kernels then split their work over the OpenMP threads of the
   process (torch's own runtime, found by its soname when this library is loaded after torch). */
int visrep_openmp(void) {
#ifdef _OPENMP
    return 1;
#else
    return 0;
#endif
}

/* ---- relu(conv 3x3, stride 2, no padding) on AMX, for a first conv over few input channels ----
   oneDNN's kernel for a 9-channel input uses a third of each AMX tile's depth (one kernel tap of 9
   channels at a time) and runs at ~0.4 TFLOP/s here. In NHWC the 3 taps x C channels of one kernel
   row of an output pixel lie contiguous, so with 3*C <= 32 each tile row is read in place: row r of
   tile A is output pixel x0 + r's window (stride 2*C elements between rows, no packing), and the up
   to 5 values past the 3*C meet zero weights. Accumulates in fp32 per kernel row, adds the bias,
   applies the ReLU and rounds to bf16 (nearest even), as oneDNN does. */
#if defined(__AMX_TILE__) && defined(__AMX_BF16__) && defined(__AVX512BF16__) && defined(__linux__)
#include <immintrin.h>
#include <sys/syscall.h>
#include <unistd.h>
#define VISREP_AMX 1
#endif

/* 1 when the AMX kernel is compiled in and the kernel grants this process the tile state */
int amx_conv_available(void) {
#ifdef VISREP_AMX
    return syscall(SYS_arch_prctl, 0x1023 /* ARCH_REQ_XCOMP_PERM */, 18 /* XTILEDATA */) == 0;
#else
    return 0;
#endif
}

#ifdef VISREP_AMX
typedef struct { uint8_t palette, start_row, reserved[14]; uint16_t colsb[16]; uint8_t rows[16]; } visrep_tilecfg;

/* this thread's tile configuration: tiles 0 .. n-1, each 16 rows x 64 bytes */
static void visrep_tiles_16x64(int n) {
    visrep_tilecfg cfg;
    memset(&cfg, 0, sizeof(cfg));
    cfg.palette = 1;
    for (int t = 0; t < n; t++) { cfg.colsb[t] = 64; cfg.rows[t] = 16; }
    _tile_loadconfig(&cfg);
}

/* B tiles of 32 (k) x 16 (o) bf16 in the VNNI order the tile product reads: element (k, o) of tile
   ``tile`` (o counted within its 16) */
static inline size_t visrep_vnni(int64_t tile, int64_t k, int64_t o) {
    return (size_t)(tile * 512 + (k / 2) * 32 + (o % 16) * 2 + k % 2);
}

/* 32 output channels of one pixel: relu(acc + bias) rounded to bf16 (nearest even), lo -> first 16 */
static inline void visrep_store_relu_bf16(uint16_t *dst, const float *acc_lo, const float *acc_hi,
                                          __m512 bias_lo, __m512 bias_hi) {
    const __m512 zero = _mm512_setzero_ps();
    const __m512 v0 = _mm512_max_ps(_mm512_add_ps(_mm512_load_ps(acc_lo), bias_lo), zero);
    const __m512 v1 = _mm512_max_ps(_mm512_add_ps(_mm512_load_ps(acc_hi), bias_hi), zero);
    _mm512_storeu_si512(dst, (__m512i)_mm512_cvtne2ps_pbh(v1, v0));
}
#endif

/* x (n, H, W, C) bf16 NHWC, weight (O, C, 3, 3) bf16 contiguous, bias (O) float or NULL, out
   (n, Ho, Wo, O) bf16 NHWC; needs 3*C <= 32, O % 32 == 0, Wo >= 16. xend: one past the input's last
   byte (a tile that would read past it is copied first). Returns 0, or -1 (not compiled / bad shape). */
int conv3x3s2_relu_bf16_nhwc(const uint16_t *x, const uint16_t *weight, const float *bias, uint16_t *out,
                             int64_t n, int64_t H, int64_t W, int64_t C, int64_t O, const uint8_t *xend) {
#ifdef VISREP_AMX
    const int64_t Ho = (H - 3) / 2 + 1, Wo = (W - 3) / 2 + 1, NT = O / 16;
    if (H < 3 || W < 3 || 3 * C > 32 || O % 32 || Wo < 16) return -1;
    /* B tiles: one per (kernel row kh, 16 outputs), k = kw * C + c; k >= 3C stays zero */
    uint16_t *bt = calloc((size_t)(3 * NT * 512), sizeof(uint16_t));
    if (bt == NULL) return -1;
    for (int kh = 0; kh < 3; kh++)
        for (int64_t o = 0; o < O; o++)
            for (int kw = 0; kw < 3; kw++)
                for (int64_t c = 0; c < C; c++)
                    bt[visrep_vnni(kh * NT + o / 16, kw * C + c, o)] = weight[((o * C + c) * 3 + kh) * 3 + kw];
    const int64_t rstride = 4 * C;  /* bytes between neighbouring output pixels' windows */
#ifdef _OPENMP
#pragma omp parallel
#endif
    {
    visrep_tiles_16x64(5);  /* per thread: C0 C1 A B0 B1 */
    float acc[2][16][16] __attribute__((aligned(64)));
    uint16_t spare[16 * 32] __attribute__((aligned(64)));
    const __m512 zero = _mm512_setzero_ps();
#ifdef _OPENMP
#pragma omp for schedule(static)
#endif
    for (int64_t row = 0; row < n * Ho; row++) {
        const int64_t b = row / Ho, y = row % Ho;
            for (int64_t x0 = 0; x0 < Wo; x0 += 16) {
                const int64_t xs = x0 + 16 <= Wo ? x0 : Wo - 16;  /* the last tile overlaps the one before */
                for (int64_t nt = 0; nt < NT; nt += 2) {
                    _tile_zero(0);
                    _tile_zero(1);
                    for (int kh = 0; kh < 3; kh++) {
                        const uint8_t *a = (const uint8_t *)(x + ((b * H + 2 * y + kh) * W + 2 * xs) * C);
                        if (a + 15 * rstride + 64 > xend) {
                            memset(spare, 0, sizeof(spare));
                            for (int r = 0; r < 16; r++) memcpy(spare + r * 32, a + r * rstride, (size_t)(6 * C));
                            _tile_loadd(2, spare, 64);
                        } else {
                            _tile_loadd(2, a, rstride);
                        }
                        _tile_loadd(3, bt + (kh * NT + nt) * 512, 64);
                        _tile_loadd(4, bt + (kh * NT + nt + 1) * 512, 64);
                        _tile_dpbf16ps(0, 2, 3);
                        _tile_dpbf16ps(1, 2, 4);
                    }
                    _tile_stored(0, acc[0], 64);
                    _tile_stored(1, acc[1], 64);
                    const __m512 b0 = bias ? _mm512_loadu_ps(bias + 16 * nt) : zero;
                    const __m512 b1 = bias ? _mm512_loadu_ps(bias + 16 * nt + 16) : zero;
                    for (int r = 0; r < 16; r++) {
                        uint16_t *dst = out + ((b * Ho + y) * Wo + xs + r) * O + 16 * nt;
                        visrep_store_relu_bf16(dst, acc[0][r], acc[1][r], b0, b1);
                    }
                }
            }
    }
    _tile_release();
    }
    free(bt);
    return 0;
#else
    (void)x; (void)weight; (void)bias; (void)out; (void)n; (void)H; (void)W; (void)C; (void)O; (void)xend;
    return -1;
#endif
}

/* ---- relu(conv 3x3, stride 1, no padding) on AMX, for 32k -> 32k channels ----
   x (n, H, W, C) bf16 NHWC, C % 32 == 0; weight (O, C, 3, 3) bf16;
   O % 32 == 0. Output pixels are computed on the input's grid, q = y * W + x, so that the 16 rows of an
   A tile (16 consecutive q, one tap, 32 channels) are 16 consecutive input pixels: one strided load.
   The q with x >= Wo (2 per row) are computed and dropped. Two M tiles x two N tiles per step (all
   eight tile registers), so each B tile load serves two products. Same fp32 accumulation, bias, ReLU
   and bf16 rounding as the stride-2 kernel. Returns 0, or -1 (not compiled / bad shape). */
int conv3x3s1_relu_bf16_nhwc(const uint16_t *x, const uint16_t *weight, const float *bias, uint16_t *out,
                             int64_t n, int64_t H, int64_t W, int64_t C, int64_t O, const uint8_t *xend) {
#ifdef VISREP_AMX
    if (H < 3 || W < 3 || C % 32 || O % 32) return -1;
    const int64_t Ho = H - 2, Wo = W - 2, KT = C / 32, NT = O / 16;
    const int64_t P = (Ho - 1) * W + Wo, steps = (P + 31) / 32;
    uint16_t *bt = calloc((size_t)(9 * KT * NT * 512), sizeof(uint16_t));
    if (bt == NULL) return -1;
    for (int t = 0; t < 9; t++)  /* B tiles: one per (tap, 32 input channels, 16 outputs) */
        for (int64_t kt = 0; kt < KT; kt++)
            for (int64_t o = 0; o < O; o++)
                for (int k = 0; k < 32; k++)
                    bt[visrep_vnni((t * KT + kt) * NT + o / 16, k, o)] =
                        weight[((o * C + kt * 32 + k) * 3 + t / 3) * 3 + t % 3];
    const int64_t rs = 2 * C;  /* bytes between consecutive pixels */
#ifdef _OPENMP
#pragma omp parallel
#endif
    {
    visrep_tiles_16x64(8);  /* per thread: four C tiles, two A, two B */
    float acc[4][16][16] __attribute__((aligned(64)));
    uint16_t spare[16 * 32] __attribute__((aligned(64)));
    const __m512 zero = _mm512_setzero_ps();
#ifdef _OPENMP
#pragma omp for schedule(static)
#endif
    for (int64_t job = 0; job < n * steps; job++) {
        const int64_t b = job / steps, q0 = (job % steps) * 32;
        for (int64_t nt = 0; nt < NT; nt += 2) {
            _tile_zero(0); _tile_zero(1); _tile_zero(2); _tile_zero(3);
            for (int t = 0; t < 9; t++) {
                for (int64_t kt = 0; kt < KT; kt++) {
                    const uint8_t *a = (const uint8_t *)(x + (b * H * W + q0 + (t / 3) * W + t % 3) * C + kt * 32);
                    for (int m = 0; m < 2; m++) {
                        const uint8_t *am = a + m * 16 * rs;
                        if (am + 15 * rs + 64 > xend) {  /* the batch's last pixels: copy what exists */
                            memset(spare, 0, sizeof(spare));
                            for (int r = 0; r < 16; r++)
                                if (am + r * rs + 64 <= xend) memcpy(spare + r * 32, am + r * rs, 64);
                            if (m == 0) _tile_loadd(4, spare, 64); else _tile_loadd(5, spare, 64);
                        } else {
                            if (m == 0) _tile_loadd(4, am, rs); else _tile_loadd(5, am, rs);
                        }
                    }
                    _tile_loadd(6, bt + ((t * KT + kt) * NT + nt) * 512, 64);
                    _tile_loadd(7, bt + ((t * KT + kt) * NT + nt + 1) * 512, 64);
                    _tile_dpbf16ps(0, 4, 6);
                    _tile_dpbf16ps(1, 4, 7);
                    _tile_dpbf16ps(2, 5, 6);
                    _tile_dpbf16ps(3, 5, 7);
                }
            }
            _tile_stored(0, acc[0], 64); _tile_stored(1, acc[1], 64);
            _tile_stored(2, acc[2], 64); _tile_stored(3, acc[3], 64);
            const __m512 b0 = bias ? _mm512_loadu_ps(bias + 16 * nt) : zero;
            const __m512 b1 = bias ? _mm512_loadu_ps(bias + 16 * nt + 16) : zero;
            int64_t y = q0 / W, xx = q0 % W;  /* (y, x) of q = q0 + r, walked without a division per row */
            for (int r = 0; r < 32 && q0 + r < P; r++) {
                if (xx < Wo) {
                    uint16_t *dst = out + ((b * Ho + y) * Wo + xx) * O + 16 * nt;
                    visrep_store_relu_bf16(dst, acc[2 * (r / 16)][r % 16], acc[2 * (r / 16) + 1][r % 16], b0, b1);
                }
                if (++xx == W) { xx = 0; y++; }
            }
        }
    }
    _tile_release();
    }
    free(bt);
    return 0;
#else
    (void)x; (void)weight; (void)bias; (void)out; (void)n; (void)H; (void)W; (void)C; (void)O; (void)xend;
    return -1;
#endif
}
"""

# tried in order. -fopenmp: the kernels run on torch's OpenMP threads (a pool of threads of our own
# would compete with them for the cores while they spin-wait); -march=native: the fast one (AMX,
# AVX-512) and the only one with the AMX kernels. Not every cc has both.
FLAG_SETS = (("-O3", "-march=native", "-fopenmp"), ("-O3", "-march=native"), ("-O3",))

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
        for flags in FLAG_SETS:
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
    amx = "with" if amx_conv_available() else "without"
    return f"compiled: {lib._name} ({amx} the AMX conv kernels)"


@functools.lru_cache(maxsize=1)
def library() -> ctypes.CDLL | None:
    """The compiled kernels, or None (no compiler, ``VISREP_NATIVE=0``, or the build failed)."""
    if _opted_out() or not platform.system() == "Linux":
        return None
    cc = next((path for name in (os.environ.get("CC"), "cc", "gcc") if name and (path := shutil.which(name))), None)
    if cc is None:
        return None
    parts = (_SOURCE, cc, _cpu_flags(), platform.machine(), repr(FLAG_SETS))
    key = hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]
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
    lib.visrep_openmp.restype = ctypes.c_int
    lib.visrep_openmp.argtypes = []
    lib.amx_conv_available.restype = ctypes.c_int
    lib.amx_conv_available.argtypes = []
    for conv in (lib.conv3x3s2_relu_bf16_nhwc, lib.conv3x3s1_relu_bf16_nhwc):
        conv.restype = ctypes.c_int
        conv.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int64] * 5 + [ctypes.c_void_p]
    return lib


@functools.lru_cache(maxsize=1)
def amx_conv_available() -> bool:
    """The AMX conv kernels are compiled in (this CPU has AMX-BF16 and the compiler targets it)
    and the OS grants this process the tile state."""
    lib = library()
    return lib is not None and bool(lib.amx_conv_available())


def _workers(threads: int) -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:  # one pool per process and size (a forked child builds its own)
        if _pool is None or _pool[0] != os.getpid() or _pool[1] != threads:
            if _pool is not None and _pool[0] == os.getpid():
                _pool[2].shutdown(wait=False)  # the thread count changed: retire the old workers
            _pool = (os.getpid(), threads, ThreadPoolExecutor(threads, thread_name_prefix="visrep-native"))
        return _pool[2]


def _split_batch(b: int, part) -> list:
    """Run ``part(lo, hi)`` over the batch: one call when the library has OpenMP (the kernel splits
    the work over torch's threads itself), else one call per torch thread on a small thread pool."""
    lib = library()
    threads = 1 if lib.visrep_openmp() else max(1, min(torch.get_num_threads(), b))
    if threads == 1:
        return [part(0, b)]
    bounds = [b * i // threads for i in range(threads + 1)]
    return list(_workers(threads).map(lambda i: part(bounds[i], bounds[i + 1]), range(threads)))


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
    fn = lib.shift_u8_nchw_to_bf16_nhwc

    def part(lo: int, hi: int) -> int:
        return fn(x[lo].data_ptr(), top[lo:].data_ptr(), left[lo:].data_ptr(), out[lo].data_ptr(), hi - lo, c, h, w)

    if any(_split_batch(b, part)):
        raise MemoryError(f"visrep native shift: no memory for a {c}x{w} row buffer")
    return out


def conv3x3_relu(x: Tensor, weight: Tensor, bias: Tensor | None, stride: int) -> Tensor | None:
    """relu(conv2d(x, weight, bias, stride)) for a bf16 channels_last ``x`` (B, C, H, W) and a
    (O, C, 3, 3) bf16 ``weight``, no padding, on AMX, with O % 32 == 0 and either stride 2 with
    3 * C <= 32 (a first conv over stacked frames) or stride 1 with C % 32 == 0; the same values as
    oneDNN's fused kernel (tested). None when the kernel is not available or the case is not
    covered; the caller then runs oneDNN.

    The stride-2 kernel's tile rows read each window in place, so up to 5 values past a window (the
    next pixel's first channels) are multiplied by zero weights: a NaN or Inf in its input can also
    reach the neighbouring output pixel, where oneDNN's kernel would leave it finite."""
    lib = library()
    if lib is None or not amx_conv_available() or x.device.type != "cpu" or x.dtype != torch.bfloat16 or x.ndim != 4:
        return None
    b, c, h, w = x.shape
    o = weight.shape[0]
    if (tuple(weight.shape) != (o, c, 3, 3) or weight.dtype != torch.bfloat16 or o % 32 or h < 3 or w < 3
            or b == 0 or not x.is_contiguous(memory_format=torch.channels_last)):
        return None
    if stride == 2 and 3 * c <= 32 and (w - 3) // 2 + 1 >= 16:
        fn, ho, wo = lib.conv3x3s2_relu_bf16_nhwc, (h - 3) // 2 + 1, (w - 3) // 2 + 1
    elif stride == 1 and c % 32 == 0:
        fn, ho, wo = lib.conv3x3s1_relu_bf16_nhwc, h - 2, w - 2
    else:
        return None
    weight = weight.contiguous()
    bias = None if bias is None else bias.to(torch.float32).contiguous()
    out = torch.empty((b, o, ho, wo), dtype=torch.bfloat16, memory_format=torch.channels_last)
    end = x.data_ptr() + x.numel() * x.element_size()
    bias_ptr = None if bias is None else bias.data_ptr()

    def part(lo: int, hi: int) -> int:
        return fn(x[lo].data_ptr(), weight.data_ptr(), bias_ptr, out[lo].data_ptr(), hi - lo, h, w, c, o, end)

    return out if not any(_split_batch(b, part)) else None
