/* visrep's relu(conv 3x3) forwards of the DrQ trunk on AMX tiles, with oneDNN's values
   (src/visrep/accel/native.py builds it with shift.c into one library; docs/methods/encoders.md).
   Without AMX-BF16 in the compiler's target every entry point returns -1 / 0. */

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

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
