/* Peak multiply-accumulate rate of one core: fp32 FMA against the x86 AVX2 uint8 x int8 sequence.
 *
 * Built and run by `scripts/bench_detector.py --mac-peak`. Each kernel is a loop of independent
 * register-only instructions (no memory traffic), so it measures what the core can issue, the
 * ceiling a convolution kernel approaches:
 *   fp32       vfmadd231ps ymm: 8 fp32 MACs per instruction (PyTorch's fp32 convolutions);
 *   u8s8       vpmaddubsw + vpmaddwd + vpaddd: 32 uint8 x int8 MACs per three instructions, the
 *              sequence ONNX Runtime's INT8 kernels use on x86 CPUs without VNNI;
 * and, where the CPU has AVX-512 (F, VL, VNNI):
 *   fp32_zmm   vfmadd231ps zmm: 16 fp32 MACs per instruction (PyTorch's kernels on AVX-512);
 *   vnni_ymm   vpdpbusd ymm: 32 uint8 x int8 MACs summed straight into int32, one instruction;
 *   vnni_zmm   vpdpbusd zmm: 64 of them (ONNX Runtime's INT8 kernels on AVX-512 VNNI).
 * Prints one line per kernel: "<name> <GMAC/s>" (best of 5 repeats), or "skip <reason>".
 */
#include <stdio.h>
#include <time.h>

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + t.tv_nsec * 1e-9;
}

#if defined(__x86_64__)
#define LOOPS 50000000L

/* 8 independent FMA chains (latency 4-5 cycles, 2 per cycle: 8-10 chains keep both pipes busy). */
__attribute__((target("avx2,fma"))) static double fp32_fma(void) {
  long n = LOOPS;
  double t0 = now();
  __asm__ volatile(
      "vxorps %%ymm0, %%ymm0, %%ymm0\n vxorps %%ymm1, %%ymm1, %%ymm1\n"
      "vxorps %%ymm2, %%ymm2, %%ymm2\n vxorps %%ymm3, %%ymm3, %%ymm3\n"
      "vxorps %%ymm4, %%ymm4, %%ymm4\n vxorps %%ymm5, %%ymm5, %%ymm5\n"
      "vxorps %%ymm6, %%ymm6, %%ymm6\n vxorps %%ymm7, %%ymm7, %%ymm7\n"
      "vxorps %%ymm8, %%ymm8, %%ymm8\n vxorps %%ymm9, %%ymm9, %%ymm9\n"
      "vxorps %%ymm14, %%ymm14, %%ymm14\n vxorps %%ymm15, %%ymm15, %%ymm15\n"
      "1:\n"
      "vfmadd231ps %%ymm15, %%ymm14, %%ymm0\n vfmadd231ps %%ymm15, %%ymm14, %%ymm1\n"
      "vfmadd231ps %%ymm15, %%ymm14, %%ymm2\n vfmadd231ps %%ymm15, %%ymm14, %%ymm3\n"
      "vfmadd231ps %%ymm15, %%ymm14, %%ymm4\n vfmadd231ps %%ymm15, %%ymm14, %%ymm5\n"
      "vfmadd231ps %%ymm15, %%ymm14, %%ymm6\n vfmadd231ps %%ymm15, %%ymm14, %%ymm7\n"
      "vfmadd231ps %%ymm15, %%ymm14, %%ymm8\n vfmadd231ps %%ymm15, %%ymm14, %%ymm9\n"
      "dec %0\n jnz 1b\n"
      : "+r"(n)::"xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9",
        "xmm14", "xmm15", "cc");
  return LOOPS * 10.0 * 8.0 / (now() - t0) / 1e9;
}

/* 4 independent accumulators, each fed by vpmaddubsw (32 u8 x s8 products summed in pairs into
 * int16) -> vpmaddwd by ones (pairs of int16 into int32) -> vpaddd. */
__attribute__((target("avx2"))) static double u8s8_avx2(void) {
  long n = LOOPS;
  double t0 = now();
  __asm__ volatile(
      "vpxor %%ymm4, %%ymm4, %%ymm4\n vpxor %%ymm5, %%ymm5, %%ymm5\n"
      "vpxor %%ymm6, %%ymm6, %%ymm6\n vpxor %%ymm7, %%ymm7, %%ymm7\n"
      "vpcmpeqw %%ymm13, %%ymm13, %%ymm13\n vpsrlw $15, %%ymm13, %%ymm13\n" /* int16 ones */
      "vpxor %%ymm10, %%ymm10, %%ymm10\n vpxor %%ymm11, %%ymm11, %%ymm11\n"
      "vpxor %%ymm12, %%ymm12, %%ymm12\n vpxor %%ymm14, %%ymm14, %%ymm14\n"
      "vpxor %%ymm15, %%ymm15, %%ymm15\n"
      "1:\n"
      "vpmaddubsw %%ymm15, %%ymm14, %%ymm0\n vpmaddwd %%ymm13, %%ymm0, %%ymm0\n"
      "vpaddd %%ymm0, %%ymm4, %%ymm4\n"
      "vpmaddubsw %%ymm15, %%ymm12, %%ymm1\n vpmaddwd %%ymm13, %%ymm1, %%ymm1\n"
      "vpaddd %%ymm1, %%ymm5, %%ymm5\n"
      "vpmaddubsw %%ymm15, %%ymm11, %%ymm2\n vpmaddwd %%ymm13, %%ymm2, %%ymm2\n"
      "vpaddd %%ymm2, %%ymm6, %%ymm6\n"
      "vpmaddubsw %%ymm15, %%ymm10, %%ymm3\n vpmaddwd %%ymm13, %%ymm3, %%ymm3\n"
      "vpaddd %%ymm3, %%ymm7, %%ymm7\n"
      "dec %0\n jnz 1b\n"
      : "+r"(n)::"xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm10",
        "xmm11", "xmm12", "xmm13", "xmm14", "xmm15", "cc");
  return LOOPS * 4.0 * 32.0 / (now() - t0) / 1e9;
}

/* 10 independent chains of one instruction each; `INSN` is given its two sources, zmm14/15 or
 * ymm14/15, and accumulates into registers 0-9 of the same width. */
#define TEN_CHAINS(INSN, REG)                                                                  \
  "vpxord %%zmm0, %%zmm0, %%zmm0\n vpxord %%zmm1, %%zmm1, %%zmm1\n"                            \
  "vpxord %%zmm2, %%zmm2, %%zmm2\n vpxord %%zmm3, %%zmm3, %%zmm3\n"                            \
  "vpxord %%zmm4, %%zmm4, %%zmm4\n vpxord %%zmm5, %%zmm5, %%zmm5\n"                            \
  "vpxord %%zmm6, %%zmm6, %%zmm6\n vpxord %%zmm7, %%zmm7, %%zmm7\n"                            \
  "vpxord %%zmm8, %%zmm8, %%zmm8\n vpxord %%zmm9, %%zmm9, %%zmm9\n"                            \
  "vpxord %%zmm14, %%zmm14, %%zmm14\n vpxord %%zmm15, %%zmm15, %%zmm15\n"                      \
  "1:\n"                                                                                       \
  INSN " %%" REG "15, %%" REG "14, %%" REG "0\n " INSN " %%" REG "15, %%" REG "14, %%" REG "1\n" \
  INSN " %%" REG "15, %%" REG "14, %%" REG "2\n " INSN " %%" REG "15, %%" REG "14, %%" REG "3\n" \
  INSN " %%" REG "15, %%" REG "14, %%" REG "4\n " INSN " %%" REG "15, %%" REG "14, %%" REG "5\n" \
  INSN " %%" REG "15, %%" REG "14, %%" REG "6\n " INSN " %%" REG "15, %%" REG "14, %%" REG "7\n" \
  INSN " %%" REG "15, %%" REG "14, %%" REG "8\n " INSN " %%" REG "15, %%" REG "14, %%" REG "9\n" \
  "dec %0\n jnz 1b\n"

#define CLOBBERS                                                                               \
  "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9", "xmm14",       \
      "xmm15", "cc"

__attribute__((target("avx512f"))) static double fp32_fma_zmm(void) {
  long n = LOOPS;
  double t0 = now();
  __asm__ volatile(TEN_CHAINS("vfmadd231ps", "zmm") : "+r"(n)::CLOBBERS);
  return LOOPS * 10.0 * 16.0 / (now() - t0) / 1e9;
}

__attribute__((target("avx512f,avx512vl,avx512vnni"))) static double u8s8_vnni_ymm(void) {
  long n = LOOPS;
  double t0 = now();
  __asm__ volatile(TEN_CHAINS("vpdpbusd", "ymm") : "+r"(n)::CLOBBERS);
  return LOOPS * 10.0 * 32.0 / (now() - t0) / 1e9;
}

__attribute__((target("avx512f,avx512vnni"))) static double u8s8_vnni_zmm(void) {
  long n = LOOPS;
  double t0 = now();
  __asm__ volatile(TEN_CHAINS("vpdpbusd", "zmm") : "+r"(n)::CLOBBERS);
  return LOOPS * 10.0 * 64.0 / (now() - t0) / 1e9;
}

static double best(double (*kernel)(void)) {
  double b = 0.0;
  for (int r = 0; r < 5; ++r) {
    double v = kernel();
    if (v > b) b = v;
  }
  return b;
}

int main(void) {
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    printf("skip this x86-64 CPU has no AVX2 and FMA\n");
    return 0;
  }
  printf("fp32 %.2f\n", best(fp32_fma));
  printf("u8s8 %.2f\n", best(u8s8_avx2));
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
      __builtin_cpu_supports("avx512vnni")) {
    printf("fp32_zmm %.2f\n", best(fp32_fma_zmm));
    printf("vnni_ymm %.2f\n", best(u8s8_vnni_ymm));
    printf("vnni_zmm %.2f\n", best(u8s8_vnni_zmm));
  }
  return 0;
}
#else
int main(void) {
  printf("skip the kernels are written for x86-64 (AVX2) only\n");
  return 0;
}
#endif
