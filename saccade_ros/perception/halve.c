/* The letterbox's exact 2x downscale in C: each output pixel the rounded mean of a 2x2 block.
 *
 * saccade_halve(src, geometry, order, dst, force_scalar): src is an interleaved uint8 image
 * (rows of ``stride`` bytes, ``channels`` per pixel); for k < planes, output plane k (rows of
 * ``row_stride`` bytes, planes ``plane_stride`` bytes apart) gets channel order[k]:
 *
 *   dst[k][y][x] = (s[2y][2x] + s[2y][2x+1] + s[2y+1][2x] + s[2y+1][2x+1] + 2) >> 2
 *
 * the same integers as the numpy path of preprocess.letterbox (and OpenCV's INTER_LINEAR at
 * exactly half size). geometry = {stride, channels, out_h, out_w, planes, plane_stride,
 * row_stride}. Returns 1 when a SIMD path ran (SSSE3 on x86-64, NEON on aarch64, for 3
 * channels), 0 for the portable one. Built on demand by saccade_ros/perception/native.py.
 */
#include <stddef.h>
#include <stdint.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define HALVE_X86 1
#elif defined(__aarch64__)
#include <arm_neon.h>
#define HALVE_NEON 1
#endif

typedef struct Geometry {
  size_t stride, channels, out_h, out_w, planes, plane_stride, row_stride;
} Geometry;

/* Output pixels x0 .. out_w - 1 of row y, every plane. */
static void halve_row_scalar(const uint8_t *src, const Geometry *g, const int32_t *order,
                             uint8_t *dst, size_t y, size_t x0) {
  const uint8_t *r0 = src + 2 * y * g->stride, *r1 = r0 + g->stride;
  const size_t c = g->channels;
  for (size_t k = 0; k < g->planes; ++k) {
    const uint8_t *a = r0 + order[k], *b = r1 + order[k];
    uint8_t *d = dst + k * g->plane_stride + y * g->row_stride;
    for (size_t x = x0; x < g->out_w; ++x) {
      const size_t i = 2 * c * x;
      d[x] = (uint8_t)((a[i] + a[i + c] + b[i] + b[i + c] + 2u) >> 2);
    }
  }
}

#if defined(HALVE_X86)
/* 16 interleaved RGB pixels (48 bytes in v[0..2]) -> their channel k, by three byte shuffles. */
__attribute__((target("ssse3"))) static __m128i channel_of(const __m128i v[3], const __m128i m[3]) {
  return _mm_or_si128(_mm_or_si128(_mm_shuffle_epi8(v[0], m[0]), _mm_shuffle_epi8(v[1], m[1])),
                      _mm_shuffle_epi8(v[2], m[2]));
}

/* 3 channels: 16 output pixels (32 source pixels of two rows) per step. */
__attribute__((target("ssse3"))) static void halve_ssse3(const uint8_t *src, const Geometry *g,
                                                         const int32_t *order, uint8_t *dst) {
  __m128i masks[3][3]; /* [channel][source vector]: pixel i's byte 3i + channel, else zero */
  for (int ch = 0; ch < 3; ++ch)
    for (int j = 0; j < 3; ++j) {
      uint8_t m[16];
      for (int i = 0; i < 16; ++i) {
        int at = 3 * i + ch - 16 * j;
        m[i] = (at >= 0 && at < 16) ? (uint8_t)at : 0x80;
      }
      masks[ch][j] = _mm_loadu_si128((const __m128i *)m);
    }
  const __m128i ones = _mm_set1_epi8(1), two = _mm_set1_epi16(2);
  const size_t blocks = g->out_w / 16;
  for (size_t y = 0; y < g->out_h; ++y) {
    const uint8_t *rows[2] = {src + 2 * y * g->stride, src + (2 * y + 1) * g->stride};
    for (size_t b = 0; b < blocks; ++b) {
      __m128i sum_lo[3], sum_hi[3]; /* per channel: pair sums of output pixels 0-7, 8-15 */
      for (int r = 0; r < 2; ++r) {
        const uint8_t *p = rows[r] + b * 96;
        __m128i lo[3], hi[3];
        for (int j = 0; j < 3; ++j) {
          lo[j] = _mm_loadu_si128((const __m128i *)(p + 16 * j));
          hi[j] = _mm_loadu_si128((const __m128i *)(p + 48 + 16 * j));
        }
        for (int ch = 0; ch < 3; ++ch) {
          /* adjacent pixels summed into 16 bits (at most 510) */
          __m128i a = _mm_maddubs_epi16(channel_of(lo, masks[ch]), ones);
          __m128i c = _mm_maddubs_epi16(channel_of(hi, masks[ch]), ones);
          sum_lo[ch] = r ? _mm_add_epi16(sum_lo[ch], a) : _mm_add_epi16(a, two);
          sum_hi[ch] = r ? _mm_add_epi16(sum_hi[ch], c) : _mm_add_epi16(c, two);
        }
      }
      for (size_t k = 0; k < g->planes; ++k) {
        const int ch = order[k];
        __m128i out = _mm_packus_epi16(_mm_srli_epi16(sum_lo[ch], 2), _mm_srli_epi16(sum_hi[ch], 2));
        _mm_storeu_si128((__m128i *)(dst + k * g->plane_stride + y * g->row_stride + 16 * b), out);
      }
    }
    halve_row_scalar(src, g, order, dst, y, blocks * 16);
  }
}
#endif

#if defined(HALVE_NEON)
/* 3 channels: 16 output pixels per step; vld3q deinterleaves, vrshrn rounds (x + 2) >> 2. */
static void halve_neon(const uint8_t *src, const Geometry *g, const int32_t *order,
                       uint8_t *dst) {
  const size_t blocks = g->out_w / 16;
  for (size_t y = 0; y < g->out_h; ++y) {
    const uint8_t *r0 = src + 2 * y * g->stride, *r1 = r0 + g->stride;
    for (size_t b = 0; b < blocks; ++b) {
      uint8x16x3_t a0 = vld3q_u8(r0 + b * 96), a1 = vld3q_u8(r0 + b * 96 + 48);
      uint8x16x3_t b0 = vld3q_u8(r1 + b * 96), b1 = vld3q_u8(r1 + b * 96 + 48);
      for (size_t k = 0; k < g->planes; ++k) {
        const int ch = order[k];
        uint16x8_t lo = vpadalq_u8(vpaddlq_u8(a0.val[ch]), b0.val[ch]);
        uint16x8_t hi = vpadalq_u8(vpaddlq_u8(a1.val[ch]), b1.val[ch]);
        uint8x16_t out = vcombine_u8(vrshrn_n_u16(lo, 2), vrshrn_n_u16(hi, 2));
        vst1q_u8(dst + k * g->plane_stride + y * g->row_stride + 16 * b, out);
      }
    }
    halve_row_scalar(src, g, order, dst, y, blocks * 16);
  }
}
#endif

int saccade_halve(const uint8_t *src, const uint64_t *geometry, const int32_t *order,
                  uint8_t *dst, int force_scalar) {
  Geometry g = {(size_t)geometry[0], (size_t)geometry[1], (size_t)geometry[2],
                (size_t)geometry[3], (size_t)geometry[4], (size_t)geometry[5],
                (size_t)geometry[6]};
  for (size_t k = 0; k < g.planes; ++k)
    if (order[k] < 0 || (size_t)order[k] >= g.channels) return -1;
  if (!force_scalar && g.channels == 3) {
#if defined(HALVE_X86)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("ssse3")) {
      halve_ssse3(src, &g, order, dst);
      return 1;
    }
#elif defined(HALVE_NEON)
    halve_neon(src, &g, order, dst);
    return 1;
#endif
  }
  for (size_t y = 0; y < g.out_h; ++y) halve_row_scalar(src, &g, order, dst, y, 0);
  return 0;
}
