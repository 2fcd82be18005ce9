/* visrep's input pass: the DrQ shift of a uint8 NCHW batch straight into bf16 NHWC
   (src/visrep/accel/native.py builds it with conv_amx.c into one library; docs/methods/augment.md). */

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
