/* A 256-entry uint8 table lookup as an ONNX Runtime custom operator (one pass per element).
 *
 * Operator ``ai.saccade_ros.Lookup(X: uint8[...], table: uint8[256]) -> Y: uint8[...]`` with
 * Y[i] = table[X[i]]. saccade_ros/perception/silu_lookup.py rewrites every INT8 SiLU of an
 * optimised YOLO graph (ORT's QLinearSigmoid followed by QLinearMul) into this operator, with
 * the table computed by ORT's own kernels, so the outputs stay bit-identical. The same domain
 * holds the operators built on it: LookupConcat, BlocksNHWC, LookupSoftmax, BlocksConv,
 * DownsampleConv and Conv3x3 (each described where it is defined below).
 *
 * Built on demand by silu_lookup.py with the system C compiler (no ORT headers needed: the few
 * ONNX Runtime C API declarations used are written out below; all of them are from API
 * version 1 and keep their slot in every later version, and OrtCustomOp is used at its
 * version 16 layout, which onnxruntime >= 1.16 reads).
 */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define SACCADE_X86 1
#elif defined(__aarch64__)
#include <arm_neon.h>
#define SACCADE_NEON 1
#endif

/* ---- The parts of the ONNX Runtime C API this operator uses (opaque handles). ---- */

typedef struct OrtStatus OrtStatus;
typedef struct OrtApi OrtApi;
typedef struct OrtSessionOptions OrtSessionOptions;
typedef struct OrtCustomOpDomain OrtCustomOpDomain;
typedef struct OrtKernelInfo OrtKernelInfo;
typedef struct OrtKernelContext OrtKernelContext;
typedef struct OrtValue OrtValue;
typedef struct OrtTensorTypeAndShapeInfo OrtTensorTypeAndShapeInfo;

typedef struct OrtApiBase {
  const OrtApi *(*GetApi)(uint32_t version);
  const char *(*GetVersionString)(void);
} OrtApiBase;

/* OrtApi is a table of function pointers; these are the slots (0-based) used here. */
enum {
  SLOT_CREATE_STATUS = 0,
  SLOT_CREATE_CUSTOM_OP_DOMAIN = 26,
  SLOT_CUSTOM_OP_DOMAIN_ADD = 27,
  SLOT_ADD_CUSTOM_OP_DOMAIN = 28,
  SLOT_GET_TENSOR_MUTABLE_DATA = 51,
  SLOT_GET_DIMENSIONS_COUNT = 61,
  SLOT_GET_DIMENSIONS = 62,
  SLOT_GET_TENSOR_SHAPE_ELEMENT_COUNT = 64,
  SLOT_GET_TENSOR_TYPE_AND_SHAPE = 65,
  SLOT_KERNEL_INFO_GET_ATTRIBUTE_INT64 = 86,
  SLOT_KERNEL_CONTEXT_GET_INPUT_COUNT = 88,
  SLOT_KERNEL_CONTEXT_GET_INPUT = 90,
  SLOT_KERNEL_CONTEXT_GET_OUTPUT = 91,
  SLOT_RELEASE_STATUS = 93,
  SLOT_RELEASE_TENSOR_TYPE_AND_SHAPE_INFO = 99,
};

#define ORT_FAIL 1 /* OrtErrorCode ORT_FAIL */
#define ORT_INVALID_ARGUMENT 2
#define ELEMENT_FLOAT 1 /* ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT */
#define ELEMENT_UINT8 2 /* ONNX_TENSOR_ELEMENT_DATA_TYPE_UINT8 */
#define ELEMENT_INT8 3  /* ONNX_TENSOR_ELEMENT_DATA_TYPE_INT8 */
#define ELEMENT_INT32 6 /* ONNX_TENSOR_ELEMENT_DATA_TYPE_INT32 */
#define CHARACTERISTIC_REQUIRED 0
#define CHARACTERISTIC_VARIADIC 2
#define API_VERSION 16u

typedef OrtStatus *(*CreateStatusFn)(int code, const char *msg);
typedef OrtStatus *(*CreateCustomOpDomainFn)(const char *domain, OrtCustomOpDomain **out);
typedef OrtStatus *(*CustomOpDomainAddFn)(OrtCustomOpDomain *domain, const void *op);
typedef OrtStatus *(*AddCustomOpDomainFn)(OrtSessionOptions *options, OrtCustomOpDomain *domain);
typedef OrtStatus *(*GetTensorMutableDataFn)(OrtValue *value, void **out);
typedef OrtStatus *(*GetDimensionsCountFn)(const OrtTensorTypeAndShapeInfo *info, size_t *out);
typedef OrtStatus *(*GetDimensionsFn)(const OrtTensorTypeAndShapeInfo *info, int64_t *dims,
                                      size_t count);
typedef OrtStatus *(*GetElementCountFn)(const OrtTensorTypeAndShapeInfo *info, size_t *out);
typedef OrtStatus *(*GetTypeAndShapeFn)(const OrtValue *value, OrtTensorTypeAndShapeInfo **out);
typedef OrtStatus *(*GetAttributeInt64Fn)(const OrtKernelInfo *info, const char *name,
                                           int64_t *out);
typedef OrtStatus *(*GetInputCountFn)(const OrtKernelContext *ctx, size_t *out);
typedef OrtStatus *(*GetInputFn)(const OrtKernelContext *ctx, size_t index, const OrtValue **out);
typedef OrtStatus *(*GetOutputFn)(OrtKernelContext *ctx, size_t index, const int64_t *dims,
                                  size_t count, OrtValue **out);
typedef void (*ReleaseTypeAndShapeFn)(OrtTensorTypeAndShapeInfo *info);

#define API_FN(api, slot, type) ((type)(((void *const *)(api))[slot]))

/* OrtCustomOp at its version 16 layout (members after KernelComputeV2 are read by ORT only
 * from version 17 on). */
typedef struct CustomOp {
  uint32_t version;
  void *(*CreateKernel)(const struct CustomOp *op, const OrtApi *api, const OrtKernelInfo *info);
  const char *(*GetName)(const struct CustomOp *op);
  const char *(*GetExecutionProviderType)(const struct CustomOp *op);
  int (*GetInputType)(const struct CustomOp *op, size_t index);
  size_t (*GetInputTypeCount)(const struct CustomOp *op);
  int (*GetOutputType)(const struct CustomOp *op, size_t index);
  size_t (*GetOutputTypeCount)(const struct CustomOp *op);
  void (*KernelCompute)(void *kernel, OrtKernelContext *ctx);
  void (*KernelDestroy)(void *kernel);
  int (*GetInputCharacteristic)(const struct CustomOp *op, size_t index);
  int (*GetOutputCharacteristic)(const struct CustomOp *op, size_t index);
  int (*GetInputMemoryType)(const struct CustomOp *op, size_t index);
  int (*GetVariadicInputMinArity)(const struct CustomOp *op);
  int (*GetVariadicInputHomogeneity)(const struct CustomOp *op);
  int (*GetVariadicOutputMinArity)(const struct CustomOp *op);
  int (*GetVariadicOutputHomogeneity)(const struct CustomOp *op);
  OrtStatus *(*CreateKernelV2)(const struct CustomOp *op, const OrtApi *api,
                               const OrtKernelInfo *info, void **kernel);
  OrtStatus *(*KernelComputeV2)(void *kernel, OrtKernelContext *ctx);
} CustomOp;

/* ---- The lookup itself. ---- */

static void lookup_scalar(const uint8_t *x, uint8_t *y, size_t n, const uint8_t *table) {
  size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    uint8_t a = table[x[i]], b = table[x[i + 1]], c = table[x[i + 2]], d = table[x[i + 3]];
    y[i] = a;
    y[i + 1] = b;
    y[i + 2] = c;
    y[i + 3] = d;
  }
  for (; i < n; ++i) y[i] = table[x[i]];
}

#if defined(SACCADE_X86)
/* AVX2: 16 in-lane byte shuffles (one per 16-entry row of the table, indexed by the low
 * nibble), then a tree of byte blends that picks the row from the high nibble's four bits
 * (each shifted into the blend's selecting bit 7). Written out in full on purpose: with the
 * shuffles and blends as loops over arrays, gcc -O2 (the build's default compiler on most
 * Linux systems) keeps the arrays on the stack and runs 2.3x slower (~1.1 instead of ~0.5
 * cycles per byte); clang unrolls either form. */
#define ROW(r) _mm256_shuffle_epi8(rows[r], lo)
#define PICK(a, b, bit) _mm256_blendv_epi8(a, b, bit)
__attribute__((target("avx2"))) static void lookup_avx2(const uint8_t *x, uint8_t *y, size_t n,
                                                         const uint8_t *table) {
  __m256i rows[16];
  for (int r = 0; r < 16; ++r)
    rows[r] = _mm256_broadcastsi128_si256(_mm_loadu_si128((const __m128i *)(table + 16 * r)));
  const __m256i low_nibble = _mm256_set1_epi8(0x0f);
  size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    __m256i v = _mm256_loadu_si256((const __m256i *)(x + i));
    __m256i lo = _mm256_and_si256(v, low_nibble);
    __m256i bit4 = _mm256_slli_epi16(v, 3), bit5 = _mm256_slli_epi16(v, 2);
    __m256i bit6 = _mm256_slli_epi16(v, 1);
    /* rows 4q .. 4q + 3, chosen by bits 4 and 5 */
    __m256i q0 = PICK(PICK(ROW(0), ROW(1), bit4), PICK(ROW(2), ROW(3), bit4), bit5);
    __m256i q1 = PICK(PICK(ROW(4), ROW(5), bit4), PICK(ROW(6), ROW(7), bit4), bit5);
    __m256i q2 = PICK(PICK(ROW(8), ROW(9), bit4), PICK(ROW(10), ROW(11), bit4), bit5);
    __m256i q3 = PICK(PICK(ROW(12), ROW(13), bit4), PICK(ROW(14), ROW(15), bit4), bit5);
    /* then the quarter, by bits 6 and 7 (bit 7 selects as it is) */
    _mm256_storeu_si256((__m256i *)(y + i), PICK(PICK(q0, q1, bit6), PICK(q2, q3, bit6), v));
  }
  lookup_scalar(x + i, y + i, n - i, table);
}
#undef ROW
#undef PICK
#endif

#if defined(SACCADE_NEON)
/* NEON: four 64-entry table lookups; TBX leaves lanes whose index is out of its range alone. */
static void lookup_neon(const uint8_t *x, uint8_t *y, size_t n, const uint8_t *table) {
  uint8x16x4_t q0 = vld1q_u8_x4(table), q1 = vld1q_u8_x4(table + 64);
  uint8x16x4_t q2 = vld1q_u8_x4(table + 128), q3 = vld1q_u8_x4(table + 192);
  const uint8x16_t k64 = vdupq_n_u8(64);
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    uint8x16_t v = vld1q_u8(x + i);
    uint8x16_t r = vqtbl4q_u8(q0, v);
    v = vsubq_u8(v, k64);
    r = vqtbx4q_u8(r, q1, v);
    v = vsubq_u8(v, k64);
    r = vqtbx4q_u8(r, q2, v);
    v = vsubq_u8(v, k64);
    r = vqtbx4q_u8(r, q3, v);
    vst1q_u8(y + i, r);
  }
  lookup_scalar(x + i, y + i, n - i, table);
}
#endif

typedef void (*LookupFn)(const uint8_t *, uint8_t *, size_t, const uint8_t *);

static LookupFn pick_lookup(int force_scalar) {
  if (force_scalar) return lookup_scalar;
#if defined(SACCADE_X86)
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx2")) return lookup_avx2;
#elif defined(SACCADE_NEON)
  return lookup_neon;
#endif
  return lookup_scalar;
}

/* For tests: the lookup the operator uses (force_scalar = 0) or the portable one (1). */
int saccade_lookup(const uint8_t *x, uint8_t *y, size_t n, const uint8_t *table,
                   int force_scalar) {
  pick_lookup(force_scalar)(x, y, n, table);
  return force_scalar ? 0 : (pick_lookup(0) != lookup_scalar);
}

/* ---- The operator. ---- */

typedef struct Kernel {
  const OrtApi *api;
  LookupFn lookup;
} Kernel;

static Kernel g_kernel_template; /* read-only after RegisterCustomOps */

static OrtStatus *fail(const OrtApi *api, int code, const char *msg) {
  return API_FN(api, SLOT_CREATE_STATUS, CreateStatusFn)(code, msg);
}

#define CHECK(call)                                                                         \
  do {                                                                                      \
    OrtStatus *status_ = (call);                                                            \
    if (status_) return status_;                                                            \
  } while (0)

static OrtStatus *element_count(const OrtApi *api, const OrtValue *value, int64_t *dims,
                                size_t *ndim, size_t *count) {
  OrtTensorTypeAndShapeInfo *info = NULL;
  CHECK(API_FN(api, SLOT_GET_TENSOR_TYPE_AND_SHAPE, GetTypeAndShapeFn)(value, &info));
  OrtStatus *status = API_FN(api, SLOT_GET_DIMENSIONS_COUNT, GetDimensionsCountFn)(info, ndim);
  if (!status && *ndim > 8) status = fail(api, ORT_INVALID_ARGUMENT, "Lookup: X has > 8 dims");
  if (!status && dims)
    status = API_FN(api, SLOT_GET_DIMENSIONS, GetDimensionsFn)(info, dims, *ndim);
  if (!status)
    status = API_FN(api, SLOT_GET_TENSOR_SHAPE_ELEMENT_COUNT, GetElementCountFn)(info, count);
  API_FN(api, SLOT_RELEASE_TENSOR_TYPE_AND_SHAPE_INFO, ReleaseTypeAndShapeFn)(info);
  return status;
}

static OrtStatus *compute(void *kernel_ptr, OrtKernelContext *ctx) {
  const Kernel *kernel = (const Kernel *)kernel_ptr;
  const OrtApi *api = kernel->api;
  const OrtValue *x = NULL, *table = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 0, &x));
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 1, &table));
  if (!x || !table) return fail(api, ORT_INVALID_ARGUMENT, "Lookup: X and table are required");
  int64_t dims[8];
  size_t ndim = 0, n = 0, table_ndim = 0, table_n = 0;
  CHECK(element_count(api, x, dims, &ndim, &n));
  CHECK(element_count(api, table, NULL, &table_ndim, &table_n));
  if (table_n != 256)
    return fail(api, ORT_INVALID_ARGUMENT, "Lookup: the table must hold 256 uint8 values");
  OrtValue *y = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_OUTPUT, GetOutputFn)(ctx, 0, dims, ndim, &y));
  void *xd = NULL, *td = NULL, *yd = NULL;
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)x, &xd));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)table,
                                                                          &td));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)(y, &yd));
  if (n) kernel->lookup((const uint8_t *)xd, (uint8_t *)yd, n, (const uint8_t *)td);
  return NULL;
}

static OrtStatus *create_kernel(const CustomOp *op, const OrtApi *api, const OrtKernelInfo *info,
                                void **kernel) {
  (void)op;
  (void)info;
  (void)api;
  *kernel = &g_kernel_template; /* stateless: every node shares it */
  return NULL;
}

static void destroy_kernel(void *kernel) { (void)kernel; }
static const char *op_name(const CustomOp *op) { (void)op; return "Lookup"; }
static const char *op_provider(const CustomOp *op) { (void)op; return "CPUExecutionProvider"; }
static int op_uint8(const CustomOp *op, size_t i) { (void)op; (void)i; return ELEMENT_UINT8; }
static size_t two(const CustomOp *op) { (void)op; return 2; }
static size_t one(const CustomOp *op) { (void)op; return 1; }
static int required(const CustomOp *op, size_t i) { (void)op; (void)i; return CHARACTERISTIC_REQUIRED; }
static int mem_default(const CustomOp *op, size_t i) { (void)op; (void)i; return 0; }
static int zero_arity(const CustomOp *op) { (void)op; return 0; }

/* One operator's OrtCustomOp: CPU, uint8 output, optionally a variadic uint8 input list. */
#define CUSTOM_OP(name_fn, input_type_fn, input_count_fn, input_kind_fn, min_arity_fn,          \
                  homogeneity_fn, create_fn, compute_fn, destroy_fn)                           \
  {                                                                                         \
      .version = API_VERSION,                                                               \
      .GetName = name_fn,                                                                   \
      .GetExecutionProviderType = op_provider,                                              \
      .GetInputType = input_type_fn,                                                        \
      .GetInputTypeCount = input_count_fn,                                                  \
      .GetOutputType = op_uint8,                                                            \
      .GetOutputTypeCount = one,                                                            \
      .KernelDestroy = destroy_fn,                                                          \
      .GetInputCharacteristic = input_kind_fn,                                              \
      .GetOutputCharacteristic = required,                                                  \
      .GetInputMemoryType = mem_default,                                                    \
      .GetVariadicInputMinArity = min_arity_fn,                                             \
      .GetVariadicInputHomogeneity = homogeneity_fn,                                        \
      .GetVariadicOutputMinArity = zero_arity,                                              \
      .GetVariadicOutputHomogeneity = zero_arity,                                           \
      .CreateKernelV2 = create_fn,                                                          \
      .KernelComputeV2 = compute_fn,                                                        \
  }

static CustomOp g_lookup_op = CUSTOM_OP(op_name, op_uint8, two, required, zero_arity, zero_arity,
                                   create_kernel, compute, destroy_kernel);

/* ---- The concatenation: ai.saccade_ros.LookupConcat(X0, T0, X1, T1, ...; axis) -> Y. ----
 *
 * Concat along ``axis`` where part i is table_i[X_i] when T_i holds 256 values and X_i itself
 * when T_i is empty: ORT's QLinearConcat with its per-input requantisation given as tables
 * (computed by ORT's own QLinearConcat, so the outputs stay bit-identical), run with the
 * SIMD lookup above instead of a byte-at-a-time loop. */

#define CONCAT_MAX_PARTS 16
#define CONCAT_TILE 4096 /* bytes looked up per step into a buffer that stays in L1 */

/* The kernel of an operator with one int64 attribute (LookupConcat's axis, BlocksNHWC's
 * blocksize, BlocksConv's saturate). */
typedef struct AttrKernel {
  const OrtApi *api;
  LookupFn lookup;
  int64_t value;
} AttrKernel;

static OrtStatus *create_attr_kernel(const OrtApi *api, const OrtKernelInfo *info,
                                     const char *attribute, const char *out_of_memory,
                                     void **kernel) {
  int64_t value = 0;
  CHECK(API_FN(api, SLOT_KERNEL_INFO_GET_ATTRIBUTE_INT64, GetAttributeInt64Fn)(info, attribute,
                                                                              &value));
  AttrKernel *k = (AttrKernel *)malloc(sizeof(AttrKernel));
  if (!k) return fail(api, ORT_FAIL, out_of_memory);
  k->api = api;
  k->lookup = g_kernel_template.lookup;
  k->value = value;
  *kernel = k;
  return NULL;
}

static void copy_row(uint8_t *d, const uint8_t *s, size_t w) {
  size_t j = 0;
  for (; j + 16 <= w; j += 16) memcpy(d + j, s + j, 16); /* a fixed size: inlined moves */
  for (; j < w; ++j) d[j] = s[j];
}

/* ``rows`` blocks of ``w`` bytes from x (contiguous) into y, one block every ``pitch`` bytes;
 * through ``table`` (``buf`` holds ``rows * w`` bytes) or copied when it is NULL. */
static void concat_part(const AttrKernel *k, const uint8_t *x, const uint8_t *table, size_t w,
                        size_t rows, uint8_t *y, size_t pitch, uint8_t *buf) {
  if (!table) {
    for (size_t r = 0; r < rows; ++r) copy_row(y + r * pitch, x + r * w, w);
  } else if (w >= CONCAT_TILE / 2) { /* long blocks: straight into the output */
    for (size_t r = 0; r < rows; ++r) k->lookup(x + r * w, y + r * pitch, w, table);
  } else {
    k->lookup(x, buf, rows * w, table);
    for (size_t r = 0; r < rows; ++r) copy_row(y + r * pitch, buf + r * w, w);
  }
}

static OrtStatus *compute_concat(void *kernel_ptr, OrtKernelContext *ctx) {
  const AttrKernel *kernel = (const AttrKernel *)kernel_ptr;
  const OrtApi *api = kernel->api;
  size_t inputs = 0;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT_COUNT, GetInputCountFn)(ctx, &inputs));
  if (inputs < 2 || inputs % 2 || inputs / 2 > CONCAT_MAX_PARTS)
    return fail(api, ORT_INVALID_ARGUMENT,
                "LookupConcat: inputs must be 1 to 16 (X, table) pairs");
  const size_t parts = inputs / 2;
  const uint8_t *xs[CONCAT_MAX_PARTS], *tables[CONCAT_MAX_PARTS];
  size_t widths[CONCAT_MAX_PARTS];
  int64_t dims[8], out_dims[8];
  size_t ndim = 0, axis = 0, outer = 1, inner = 1, pitch = 0;
  for (size_t i = 0; i < parts; ++i) {
    const OrtValue *x = NULL, *table = NULL;
    CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 2 * i, &x));
    CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 2 * i + 1, &table));
    if (!x || !table)
      return fail(api, ORT_INVALID_ARGUMENT, "LookupConcat: every X and table is required");
    size_t n = 0, part_ndim = 0, table_ndim = 0, table_n = 0;
    CHECK(element_count(api, x, dims, &part_ndim, &n));
    CHECK(element_count(api, table, NULL, &table_ndim, &table_n));
    if (table_n != 0 && table_n != 256)
      return fail(api, ORT_INVALID_ARGUMENT,
                  "LookupConcat: a table holds 256 uint8 values, or none for a copy");
    if (i == 0) {
      ndim = part_ndim;
      int64_t a = kernel->value < 0 ? kernel->value + (int64_t)ndim : kernel->value; /* axis */
      if (ndim == 0 || a < 0 || a >= (int64_t)ndim)
        return fail(api, ORT_INVALID_ARGUMENT, "LookupConcat: axis out of range");
      axis = (size_t)a;
      memcpy(out_dims, dims, sizeof(int64_t) * ndim);
      out_dims[axis] = 0;
      for (size_t d = 0; d < axis; ++d) outer *= (size_t)dims[d];
      for (size_t d = axis + 1; d < ndim; ++d) inner *= (size_t)dims[d];
    } else {
      int same = part_ndim == ndim;
      for (size_t d = 0; same && d < ndim; ++d) same = d == axis || dims[d] == out_dims[d];
      if (!same)
        return fail(api, ORT_INVALID_ARGUMENT,
                    "LookupConcat: the inputs differ in a dimension other than the axis");
    }
    out_dims[axis] += dims[axis];
    widths[i] = (size_t)dims[axis] * inner;
    pitch += widths[i];
    void *xd = NULL, *td = NULL;
    CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)x, &xd));
    CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)table,
                                                                            &td));
    xs[i] = (const uint8_t *)xd;
    tables[i] = table_n ? (const uint8_t *)td : NULL;
  }
  OrtValue *y = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_OUTPUT, GetOutputFn)(ctx, 0, out_dims, ndim, &y));
  void *yd = NULL;
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)(y, &yd));
  /* Tiles of whole output rows, every part in turn, so that a tile of the output stays in
   * cache while its parts are written. */
  size_t widest = 1;
  for (size_t i = 0; i < parts; ++i)
    if (tables[i] && widths[i] < CONCAT_TILE / 2 && widths[i] > widest) widest = widths[i];
  const size_t tile_rows = CONCAT_TILE / widest;
  uint8_t buf[CONCAT_TILE];
  for (size_t r0 = 0; r0 < outer; r0 += tile_rows) {
    const size_t rows = outer - r0 < tile_rows ? outer - r0 : tile_rows;
    uint8_t *out = (uint8_t *)yd + r0 * pitch;
    for (size_t i = 0; i < parts; ++i) {
      if (widths[i])
        concat_part(kernel, xs[i] + r0 * widths[i], tables[i], widths[i], rows, out, pitch, buf);
      out += widths[i];
    }
  }
  return NULL;
}

static OrtStatus *create_concat(const CustomOp *op, const OrtApi *api, const OrtKernelInfo *info,
                                void **kernel) {
  (void)op;
  return create_attr_kernel(api, info, "axis", "LookupConcat: out of memory", kernel);
}

static void free_kernel(void *kernel) { free(kernel); } /* any malloc'ed kernel */
static const char *concat_name(const CustomOp *op) { (void)op; return "LookupConcat"; }
static int variadic(const CustomOp *op, size_t i) { (void)op; (void)i; return CHARACTERISTIC_VARIADIC; }
static int two_arity(const CustomOp *op) { (void)op; return 2; }
static int homogeneous(const CustomOp *op) { (void)op; return 1; }

static CustomOp g_concat_op = CUSTOM_OP(concat_name, op_uint8, one, variadic, two_arity, homogeneous,
                                   create_concat, compute_concat, free_kernel);

/* ---- ai.saccade_ros.BlocksNHWC(X: uint8[N, C, H, W]; blocksize b) -> Y: uint8[N, H/b, W/b,
 * b*b*C]: ONNX SpaceToDepth followed by the Transpose to channels-last that ORT's NHWC
 * convolutions need, in one pass: Y[n, i, j, (dy*b + dx)*C + c] = X[n, c, b*i + dy, b*j + dx]. */

static void blocks_nhwc(const uint8_t *x, uint8_t *y, size_t n, size_t c, size_t h, size_t w,
                        size_t b) {
  const size_t oh = h / b, ow = w / b, depth = b * b * c;
  for (size_t img = 0; img < n; ++img) {
    const uint8_t *xi = x + img * c * h * w;
    uint8_t *yi = y + img * oh * ow * depth;
    for (size_t i = 0; i < oh; ++i) {
      uint8_t *row = yi + i * ow * depth;
      for (size_t dy = 0; dy < b; ++dy)
        for (size_t ch = 0; ch < c; ++ch) {
          const uint8_t *src = xi + (ch * h + b * i + dy) * w;
          uint8_t *dst = row + dy * b * c + ch;
          if (b == 2) { /* the 2x2 stem: a pixel pair at a time */
            for (size_t j = 0; j < ow; ++j) {
              dst[j * depth] = src[2 * j];
              dst[j * depth + c] = src[2 * j + 1];
            }
          } else {
            for (size_t j = 0; j < ow; ++j)
              for (size_t dx = 0; dx < b; ++dx) dst[j * depth + dx * c] = src[j * b + dx];
          }
        }
    }
  }
}

static OrtStatus *compute_blocks(void *kernel_ptr, OrtKernelContext *ctx) {
  const AttrKernel *kernel = (const AttrKernel *)kernel_ptr;
  const OrtApi *api = kernel->api;
  const OrtValue *x = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 0, &x));
  if (!x) return fail(api, ORT_INVALID_ARGUMENT, "BlocksNHWC: X is required");
  int64_t dims[8];
  size_t ndim = 0, count = 0;
  CHECK(element_count(api, x, dims, &ndim, &count));
  const int64_t b = kernel->value; /* blocksize */
  if (ndim != 4 || b < 1 || dims[2] % b || dims[3] % b)
    return fail(api, ORT_INVALID_ARGUMENT,
                "BlocksNHWC: X must be N x C x H x W with H and W multiples of the blocksize");
  const int64_t out_dims[4] = {dims[0], dims[2] / b, dims[3] / b, dims[1] * b * b};
  OrtValue *y = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_OUTPUT, GetOutputFn)(ctx, 0, out_dims, 4, &y));
  void *xd = NULL, *yd = NULL;
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)x, &xd));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)(y, &yd));
  if (count)
    blocks_nhwc((const uint8_t *)xd, (uint8_t *)yd, (size_t)dims[0], (size_t)dims[1],
                (size_t)dims[2], (size_t)dims[3], (size_t)b);
  return NULL;
}

static OrtStatus *create_blocks(const CustomOp *op, const OrtApi *api, const OrtKernelInfo *info,
                                void **kernel) {
  (void)op;
  return create_attr_kernel(api, info, "blocksize", "BlocksNHWC: out of memory", kernel);
}

static const char *blocks_name(const CustomOp *op) { (void)op; return "BlocksNHWC"; }

static CustomOp g_blocks_op = CUSTOM_OP(blocks_name, op_uint8, one, required, zero_arity, zero_arity,
                                   create_blocks, compute_blocks, free_kernel);

/* ---- ai.saccade_ros.LookupSoftmax(X: uint8[..., D], X_scale, Y_scale: float, Y_zp: uint8)
 * -> Y: uint8[..., D]: ORT's com.microsoft.QLinearSoftmax (opset 13, last axis, uint8), the same
 * arithmetic in the same order, so the same bytes: a table of exp over the 256 levels (built in
 * double, stored as float, shifted so that a row's maximum reads its last entry), each row's sum
 * added up one element after the other in float, then round(e * floor(1 / Y_scale) / sum) +
 * Y_zp, saturated at 255. Faster by summing eight rows side by side (each still in order) and
 * dividing eight elements per instruction with AVX. */

static void softmax_table(float table[256], float x_scale, size_t d) {
  double shift = log((double)(FLT_MAX / (float)d));
  shift = (shift - 5.0 > 0.0 ? shift - 5.0 : 0.0) / (double)x_scale;
  for (int i = 0; i < 256; ++i) table[i] = (float)exp(((double)i - 255 + shift) * (double)x_scale);
}

static uint8_t row_max(const uint8_t *x, size_t d) {
  uint8_t m = 0;
  size_t j = 0;
#if defined(SACCADE_X86) /* SSE2: part of every x86-64 */
  __m128i v = _mm_setzero_si128();
  for (; j + 16 <= d; j += 16) v = _mm_max_epu8(v, _mm_loadu_si128((const __m128i *)(x + j)));
  v = _mm_max_epu8(v, _mm_srli_si128(v, 8));
  v = _mm_max_epu8(v, _mm_srli_si128(v, 4));
  v = _mm_max_epu8(v, _mm_srli_si128(v, 2));
  v = _mm_max_epu8(v, _mm_srli_si128(v, 1));
  m = (uint8_t)_mm_cvtsi128_si32(v);
#elif defined(SACCADE_NEON)
  uint8x16_t v = vdupq_n_u8(0);
  for (; j + 16 <= d; j += 16) v = vmaxq_u8(v, vld1q_u8(x + j));
  m = vmaxvq_u8(v);
#endif
  for (; j < d; ++j) m = x[j] > m ? x[j] : m;
  return m;
}

/* out[v] for the levels v < n: round(shifted[v] * scale / sum) + zp, saturated at 255, with
 * ORT's two float roundings (the product, then the quotient) and nearbyintf's ties-to-even. A
 * product that overflows to infinity (one element per row, or a tiny Y_scale) saturates, as in
 * ORT: its integer conversion gives 2^31 there, as cvtps2dq does. */
static void softmax_levels_scalar(const float *shifted, size_t n, float scale, float sum,
                                  uint32_t zp, uint8_t *out, size_t v) {
  for (; v < n; ++v) {
    const float f = nearbyintf((shifted[v] * scale) / sum);
    const uint32_t q = (f < 2147483648.0f ? (uint32_t)(int32_t)f : 0x80000000u) + zp;
    out[v] = q > 255 ? 255 : (uint8_t)q;
  }
}

#if defined(SACCADE_X86)
__attribute__((target("avx2"))) static void softmax_levels_avx2(const float *shifted, size_t n,
                                                                float scale, float sum,
                                                                uint32_t zp, uint8_t *out) {
  const __m256 vs = _mm256_set1_ps(scale), vsum = _mm256_set1_ps(sum);
  const __m256i vzp = _mm256_set1_epi32((int)zp), top = _mm256_set1_epi32(255);
  size_t v = 0;
  for (; v + 8 <= n; v += 8) {
    /* the same two roundings as the scalar path; cvtps rounds to nearest even */
    __m256 q = _mm256_div_ps(_mm256_mul_ps(_mm256_loadu_ps(shifted + v), vs), vsum);
    __m256i i = _mm256_min_epu32(_mm256_add_epi32(_mm256_cvtps_epi32(q), vzp), top);
    __m128i i16 = _mm_packus_epi32(_mm256_castsi256_si128(i), _mm256_extracti128_si256(i, 1));
    _mm_storel_epi64((__m128i *)(out + v), _mm_packus_epi16(i16, i16));
  }
  softmax_levels_scalar(shifted, n, scale, sum, zp, out, v);
}
#endif

typedef void (*LevelsFn)(const float *, size_t, float, float, uint32_t, uint8_t *);

static void softmax_levels_portable(const float *shifted, size_t n, float scale, float sum,
                                    uint32_t zp, uint8_t *out) {
  softmax_levels_scalar(shifted, n, scale, sum, zp, out, 0);
}

/* One row's output bytes: an element's result depends on its level alone (given the row's
 * sum), so the levels up to the row's maximum are computed once into a 256-entry table and the
 * row is looked up through it. */
static void softmax_finish_row(const uint8_t *x, uint8_t *y, size_t d, const float *shifted,
                               uint8_t xmax, float scale, float sum, uint32_t zp,
                               LevelsFn levels, LookupFn lookup) {
  uint8_t out[256];
  const size_t n = (size_t)xmax + 1;
  levels(shifted, n, scale, sum, zp, out);
  memset(out + n, 0, 256 - n); /* no element is above the row's maximum */
  lookup(x, y, d, out);
}

/* Eight rows' sums at once: eight independent float chains, each in element order. */
static void softmax_rows(const uint8_t *x, uint8_t *y, size_t rows, size_t d,
                         const float table[256], float scale, uint32_t zp, LevelsFn levels,
                         LookupFn lookup) {
  size_t r = 0;
  for (; r + 8 <= rows; r += 8) {
    const uint8_t *xr = x + r * d;
    const float *t[8];
    uint8_t m[8];
    for (int k = 0; k < 8; ++k) {
      m[k] = row_max(xr + k * d, d);
      t[k] = table + 255 - m[k];
    }
    float s0 = 0, s1 = 0, s2 = 0, s3 = 0, s4 = 0, s5 = 0, s6 = 0, s7 = 0;
    for (size_t j = 0; j < d; ++j) {
      s0 += t[0][xr[j]];
      s1 += t[1][xr[d + j]];
      s2 += t[2][xr[2 * d + j]];
      s3 += t[3][xr[3 * d + j]];
      s4 += t[4][xr[4 * d + j]];
      s5 += t[5][xr[5 * d + j]];
      s6 += t[6][xr[6 * d + j]];
      s7 += t[7][xr[7 * d + j]];
    }
    const float sums[8] = {s0, s1, s2, s3, s4, s5, s6, s7};
    for (int k = 0; k < 8; ++k)
      if (sums[k] != 0)
        softmax_finish_row(xr + k * d, y + (r + k) * d, d, t[k], m[k], scale, sums[k], zp,
                           levels, lookup);
  }
  for (; r < rows; ++r) {
    const uint8_t *xr = x + r * d;
    const uint8_t m = row_max(xr, d);
    const float *t = table + 255 - m;
    float sum = 0;
    for (size_t j = 0; j < d; ++j) sum += t[xr[j]];
    if (sum != 0) softmax_finish_row(xr, y + r * d, d, t, m, scale, sum, zp, levels, lookup);
  }
}

typedef struct SoftmaxKernel {
  const OrtApi *api;
  LevelsFn levels;
} SoftmaxKernel;

/* The data of input ``index``, which must be present (else ``missing``) and hold ``want``
 * values (else ``wrong_size``). */
static OrtStatus *sized_input(const OrtApi *api, OrtKernelContext *ctx, size_t index, size_t want,
                              const char *missing, const char *wrong_size, void **data) {
  const OrtValue *v = NULL;
  size_t ndim = 0, n = 0;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, index, &v));
  if (!v) return fail(api, ORT_INVALID_ARGUMENT, missing);
  CHECK(element_count(api, v, NULL, &ndim, &n));
  if (n != want) return fail(api, ORT_INVALID_ARGUMENT, wrong_size);
  return API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)v, data);
}

static OrtStatus *scalar_input(const OrtApi *api, OrtKernelContext *ctx, size_t index,
                               void **data) {
  return sized_input(api, ctx, index, 1, "LookupSoftmax: every input is required",
                     "LookupSoftmax: scales and zero point are scalars", data);
}

static OrtStatus *compute_softmax(void *kernel_ptr, OrtKernelContext *ctx) {
  const SoftmaxKernel *kernel = (const SoftmaxKernel *)kernel_ptr;
  const OrtApi *api = kernel->api;
  const OrtValue *x = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 0, &x));
  if (!x) return fail(api, ORT_INVALID_ARGUMENT, "LookupSoftmax: X is required");
  int64_t dims[8];
  size_t ndim = 0, count = 0;
  CHECK(element_count(api, x, dims, &ndim, &count));
  void *xs = NULL, *ys = NULL, *zp = NULL, *xd = NULL, *yd = NULL;
  CHECK(scalar_input(api, ctx, 1, &xs));
  CHECK(scalar_input(api, ctx, 2, &ys));
  CHECK(scalar_input(api, ctx, 3, &zp));
  OrtValue *y = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_OUTPUT, GetOutputFn)(ctx, 0, dims, ndim, &y));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)x, &xd));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)(y, &yd));
  if (ndim == 0 || count == 0) return NULL;
  const size_t d = (size_t)dims[ndim - 1];
  float table[256];
  softmax_table(table, *(const float *)xs, d);
  const float scale = floorf(1.0f / *(const float *)ys);
  softmax_rows((const uint8_t *)xd, (uint8_t *)yd, count / d, d, table, scale,
               *(const uint8_t *)zp, kernel->levels, g_kernel_template.lookup);
  return NULL;
}

static OrtStatus *create_softmax(const CustomOp *op, const OrtApi *api,
                                 const OrtKernelInfo *info, void **kernel) {
  (void)op;
  (void)info;
  SoftmaxKernel *k = (SoftmaxKernel *)malloc(sizeof(SoftmaxKernel));
  if (!k) return fail(api, ORT_FAIL, "LookupSoftmax: out of memory");
  k->api = api;
  k->levels = softmax_levels_portable;
#if defined(SACCADE_X86)
  if (g_kernel_template.lookup != lookup_scalar) k->levels = softmax_levels_avx2; /* AVX2 seen */
#endif
  *kernel = k;
  return NULL;
}

static const char *softmax_name(const CustomOp *op) { (void)op; return "LookupSoftmax"; }
static int softmax_input_type(const CustomOp *op, size_t i) {
  (void)op;
  return (i == 1 || i == 2) ? ELEMENT_FLOAT : ELEMENT_UINT8;
}
static size_t four(const CustomOp *op) { (void)op; return 4; }

static CustomOp g_softmax_op = CUSTOM_OP(softmax_name, softmax_input_type, four, required, zero_arity, zero_arity,
                                   create_softmax, compute_softmax, free_kernel);

/* For tests: a row's maximum (SSE2 / NEON / plain C); ``rows`` softmaxes of ``d`` levels with
 * the AVX2 levels (portable = 0, where available) or plain C, returning 1 when AVX2 ran. */
int saccade_row_max(const uint8_t *x, size_t d) { return row_max(x, d); }

int saccade_softmax(const uint8_t *x, uint8_t *y, size_t rows, size_t d, float x_scale,
                    float y_scale, uint8_t zp, int portable) {
  float table[256];
  LevelsFn levels = softmax_levels_portable;
  int simd = 0;
#if defined(SACCADE_X86)
  if (!portable && pick_lookup(0) != lookup_scalar) levels = softmax_levels_avx2, simd = 1;
#endif
  if (rows == 0 || d == 0) return simd;
  softmax_table(table, x_scale, d);
  softmax_rows(x, y, rows, d, table, floorf(1.0f / y_scale), zp, levels, pick_lookup(portable));
  return simd;
}

/* ---- ai.saccade_ros.BlocksConv(X: uint8[N, C, H, W], W: int8[M, 4C, 2, 2], B: int32[M],
 * S: float[M], Z: uint8, T: uint8[256]; saturate) -> Y: uint8[N, H/2, W/2, M]: the 2x2-block
 * stem as ORT runs it, in one pass: BlocksNHWC (2x2 blocks of X as 4C channels), ORT's NHWC
 * QLinearConv with a 2x2 kernel, stride 1, one block of zero padding at the top and left
 * (input zero point 0, symmetric int8 weights), its requantisation (acc + B, times S =
 * x_scale * w_scale / y_scale in float, clamped, rounded half to even, + Z) and the SiLU
 * lookup T that follows it.
 *
 * ORT sums each tap's 4C channels in adjacent pairs; with ``saturate`` each pair's sum is
 * saturated to int16 first, as MLAS's AVX2 u8s8 kernels (vpmaddubsw) do on CPUs without VNNI.
 * Here the products are taken in another order, (kernel row, block row, kernel column, block
 * column, channel), so that each (kernel row, block row) is 4C bytes in a row of X interleaved
 * pixel by pixel; the pairs are the same (each tap and block row is 2C bytes, an even number),
 * only the order in which the pair sums are added (exactly, in int32) differs. Steps of four
 * bytes whose weights are all zero are skipped (the zero taps of a 3x3 stride-2 kernel written
 * as 2x2 blocks). */

/* Row ``r`` of the C planes of x interleaved pixel by pixel after 2C zero bytes (the padding
 * block): dst[2C + px * C + ch] = x[ch][r][px]. */
static void stem_interleave_portable(const uint8_t *x, uint8_t *dst, size_t c, size_t h, size_t w,
                                     size_t r) {
  memset(dst, 0, 2 * c);
  for (size_t ch = 0; ch < c; ++ch) {
    const uint8_t *src = x + (ch * h + r) * w;
    uint8_t *out = dst + 2 * c + ch;
    for (size_t px = 0; px < w; ++px) out[px * c] = src[px];
  }
}

static inline int32_t load4(const uint8_t *p) {
  int32_t v;
  memcpy(&v, p, 4);
  return v;
}

static inline int32_t sat16(int32_t v) { return v > 32767 ? 32767 : (v < -32768 ? -32768 : v); }

static inline uint8_t stem_requantise(int32_t acc, int32_t bias, float scale, uint8_t zp) {
  float v = (float)(acc + bias) * scale;
  const float lo = (float)(0 - (int)zp), hi = (float)(255 - (int)zp);
  v = v < lo ? lo : v;
  v = v > hi ? hi : v;
  return (uint8_t)(lrintf(v) + zp);
}

/* The weights in the product order above: k[o * 16C + q]. */
static void stem_pack_weights(const int8_t *weights, int8_t *k, size_t c, size_t m) {
  const size_t taps = 16 * c;
  for (size_t o = 0; o < m; ++o)
    for (size_t q = 0; q < taps; ++q) {
      const size_t kh = q / (8 * c), dy = (q / (4 * c)) % 2, kw = (q / (2 * c)) % 2;
      const size_t dx = (q / c) % 2, ch = (dy * 2 + dx) * c + q % c;
      k[o * taps + q] = weights[((o * 4 * c + ch) * 2 + kh) * 2 + kw];
    }
}

/* The same order from a 3x3 stride-2 kernel w[o][ch][r][s] (M x C x 3 x 3): the 2x2 kernel
 * over 2x2 blocks with one block of padding at the top and left reads image row 2i - 2 + 2kh +
 * dy for output row i, which is tap r = 2kh + dy - 1 (none for kh = dy = 0), and likewise for
 * the columns. */
static void down_pack_weights(const int8_t *weights, int8_t *k, size_t c, size_t m) {
  const size_t taps = 16 * c;
  for (size_t o = 0; o < m; ++o)
    for (size_t q = 0; q < taps; ++q) {
      const size_t kh = q / (8 * c), dy = (q / (4 * c)) % 2, kw = (q / (2 * c)) % 2;
      const size_t dx = (q / c) % 2, ch = q % c;
      const ptrdiff_t r = (ptrdiff_t)(2 * kh + dy) - 1, s = (ptrdiff_t)(2 * kw + dx) - 1;
      k[o * taps + q] = r < 0 || s < 0 ? 0 : weights[((o * c + ch) * 3 + (size_t)r) * 3 + (size_t)s];
    }
}

/* One output row from its ``nrows`` interleaved rows: output pixel j reads ``seg`` bytes of
 * each, from byte j * ``block`` on (the stem: four rows, kernel row kh and block row dy at
 * rows[2kh + dy], seg 4C, block 2C; a 3x3 stride-1 convolution: three rows, seg 3C, block C). */
static void stem_row_portable(uint8_t *const rows[4], uint8_t *y, size_t ow, size_t nrows,
                              size_t seg, size_t block, size_t m, const int8_t *k,
                              const int32_t *bias, const float *scale, uint8_t zp, int saturate) {
  const size_t taps = nrows * seg;
  for (size_t j = 0; j < ow; ++j)
    for (size_t o = 0; o < m; ++o) {
      const int8_t *wk = k + o * taps;
      int32_t acc = 0;
      for (size_t q = 0; q < taps; q += 2) {
        const uint8_t *src = rows[q / seg] + j * block + q % seg;
        const int32_t pair = (int32_t)src[0] * wk[q] + (int32_t)src[1] * wk[q + 1];
        acc += saturate ? sat16(pair) : pair;
      }
      y[j * m + o] = stem_requantise(acc, bias[o], scale[o], zp);
    }
}

#if defined(SACCADE_X86)
/* SSSE3 interleave of three planes, 16 pixels (48 bytes) per step. */
__attribute__((target("ssse3"))) static void stem_interleave3(const uint8_t *x, uint8_t *dst,
                                                              size_t h, size_t w, size_t r) {
  memset(dst, 0, 6);
  const uint8_t *p[3] = {x + r * w, x + (h + r) * w, x + (2 * h + r) * w};
  int8_t idx[3][3][16]; /* [output vector][plane][byte] */
  for (int v = 0; v < 3; ++v)
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 16; ++j) {
        const int b = 16 * v + j;
        idx[v][k][j] = (int8_t)(b % 3 == k ? b / 3 : -128);
      }
  __m128i mask[3][3];
  for (int v = 0; v < 3; ++v)
    for (int k = 0; k < 3; ++k) mask[v][k] = _mm_loadu_si128((const __m128i *)idx[v][k]);
  uint8_t *out = dst + 6;
  size_t px = 0;
  for (; px + 16 <= w; px += 16) {
    const __m128i a = _mm_loadu_si128((const __m128i *)(p[0] + px));
    const __m128i b = _mm_loadu_si128((const __m128i *)(p[1] + px));
    const __m128i cc = _mm_loadu_si128((const __m128i *)(p[2] + px));
    for (int v = 0; v < 3; ++v) {
      const __m128i o = _mm_or_si128(
          _mm_or_si128(_mm_shuffle_epi8(a, mask[v][0]), _mm_shuffle_epi8(b, mask[v][1])),
          _mm_shuffle_epi8(cc, mask[v][2]));
      _mm_storeu_si128((__m128i *)(out + 3 * px + 16 * v), o);
    }
  }
  for (; px < w; ++px)
    for (int k = 0; k < 3; ++k) out[3 * px + k] = p[k][px];
}

/* AVX2 (saturating only): eight output channels per register, four weight bytes per channel
 * per step; the step's four input bytes are broadcast, vpmaddubsw makes the saturated pair
 * sums and vpmaddwd with ones adds each channel's two. The channels go in groups of two
 * 8-channel blocks (one broadcast serves both; four pixels at a time), a last odd block alone
 * (eight pixels at a time). ``packed`` holds per group, from its first block's offset
 * ``blk * steps * 32``, its ``active[blk]`` steps of 32 bytes per block (channel j's four bytes
 * at 4j), and ``where`` each step's interleaved row (0-3) and byte offset. Spelled out so that
 * gcc keeps the accumulators in registers. */
#define STEM_MAC(acc, b, wv) acc = _mm256_add_epi32(acc, _mm256_madd_epi16(_mm256_maddubs_epi16(b, wv), ones))
#define STEM_BCAST(p) _mm256_set1_epi32(load4(src + (p) * block))
#define STEM_STORE(acc, px, blk_)                                                           \
  do {                                                                                      \
    const __m256i bv_ = _mm256_loadu_si256((const __m256i *)(bias + 8 * (blk_)));           \
    __m256 f = _mm256_cvtepi32_ps(_mm256_add_epi32(acc, bv_));                              \
    f = _mm256_mul_ps(f, _mm256_loadu_ps(scale + 8 * (blk_)));                              \
    f = _mm256_min_ps(_mm256_max_ps(f, lo), hi);                                            \
    __m256i q = _mm256_add_epi32(_mm256_cvtps_epi32(f), zv);                                \
    __m128i w16 = _mm_packs_epi32(_mm256_castsi256_si128(q), _mm256_extracti128_si256(q, 1)); \
    _mm_storel_epi64((__m128i *)(y + (px) * m + 8 * (blk_)), _mm_packus_epi16(w16, w16));    \
  } while (0)

__attribute__((target("avx2"))) static void stem_row_avx2(
    uint8_t *const rows[4], uint8_t *y, size_t ow, size_t block, size_t steps, size_t m,
    const int8_t *packed, const uint16_t *where, const size_t *active, const int32_t *bias,
    const float *scale, uint8_t zp) {
  const __m256i ones = _mm256_set1_epi16(1), zv = _mm256_set1_epi32(zp);
  const __m256 lo = _mm256_set1_ps((float)(0 - (int)zp));
  const __m256 hi = _mm256_set1_ps((float)(255 - (int)zp));
  size_t blk = 0;
  for (; blk + 2 <= m / 8; blk += 2) { /* two blocks: 16 channels */
    const int8_t *wb = packed + blk * steps * 32;
    const uint16_t *wh = where + blk * steps * 2;
    size_t j = 0;
    for (; j + 3 <= ow; j += 3) { /* three pixels: six accumulators, no spill under gcc */
      __m256i a0 = _mm256_setzero_si256(), a1 = a0, a2 = a0;
      __m256i b0 = a0, b1 = a0, b2 = a0;
      for (size_t g = 0; g < active[blk]; ++g) {
        const __m256i w0 = _mm256_loadu_si256((const __m256i *)(wb + g * 64));
        const __m256i w1 = _mm256_loadu_si256((const __m256i *)(wb + g * 64 + 32));
        const uint8_t *src = rows[wh[2 * g]] + wh[2 * g + 1] + j * block;
        __m256i x = STEM_BCAST(0);
        STEM_MAC(a0, x, w0); STEM_MAC(b0, x, w1);
        x = STEM_BCAST(1);
        STEM_MAC(a1, x, w0); STEM_MAC(b1, x, w1);
        x = STEM_BCAST(2);
        STEM_MAC(a2, x, w0); STEM_MAC(b2, x, w1);
      }
      STEM_STORE(a0, j, blk); STEM_STORE(b0, j, blk + 1);
      STEM_STORE(a1, j + 1, blk); STEM_STORE(b1, j + 1, blk + 1);
      STEM_STORE(a2, j + 2, blk); STEM_STORE(b2, j + 2, blk + 1);
    }
    for (; j < ow; ++j) {
      __m256i a0 = _mm256_setzero_si256(), b0 = a0;
      for (size_t g = 0; g < active[blk]; ++g) {
        const __m256i w0 = _mm256_loadu_si256((const __m256i *)(wb + g * 64));
        const __m256i w1 = _mm256_loadu_si256((const __m256i *)(wb + g * 64 + 32));
        const uint8_t *src = rows[wh[2 * g]] + wh[2 * g + 1] + j * block;
        const __m256i x = STEM_BCAST(0);
        STEM_MAC(a0, x, w0); STEM_MAC(b0, x, w1);
      }
      STEM_STORE(a0, j, blk); STEM_STORE(b0, j, blk + 1);
    }
  }
  if (blk < m / 8) { /* one block left: 8 channels, eight pixels at a time */
    const int8_t *wb = packed + blk * steps * 32;
    const uint16_t *wh = where + blk * steps * 2;
    size_t j = 0;
    for (; j + 8 <= ow; j += 8) {
      __m256i a0 = _mm256_setzero_si256(), a1 = a0, a2 = a0, a3 = a0;
      __m256i a4 = a0, a5 = a0, a6 = a0, a7 = a0;
      for (size_t g = 0; g < active[blk]; ++g) {
        const __m256i w0 = _mm256_loadu_si256((const __m256i *)(wb + g * 32));
        const uint8_t *src = rows[wh[2 * g]] + wh[2 * g + 1] + j * block;
        STEM_MAC(a0, STEM_BCAST(0), w0); STEM_MAC(a1, STEM_BCAST(1), w0);
        STEM_MAC(a2, STEM_BCAST(2), w0); STEM_MAC(a3, STEM_BCAST(3), w0);
        STEM_MAC(a4, STEM_BCAST(4), w0); STEM_MAC(a5, STEM_BCAST(5), w0);
        STEM_MAC(a6, STEM_BCAST(6), w0); STEM_MAC(a7, STEM_BCAST(7), w0);
      }
      STEM_STORE(a0, j, blk); STEM_STORE(a1, j + 1, blk); STEM_STORE(a2, j + 2, blk);
      STEM_STORE(a3, j + 3, blk); STEM_STORE(a4, j + 4, blk); STEM_STORE(a5, j + 5, blk);
      STEM_STORE(a6, j + 6, blk); STEM_STORE(a7, j + 7, blk);
    }
    for (; j < ow; ++j) {
      __m256i a0 = _mm256_setzero_si256();
      for (size_t g = 0; g < active[blk]; ++g) {
        const __m256i w0 = _mm256_loadu_si256((const __m256i *)(wb + g * 32));
        const uint8_t *src = rows[wh[2 * g]] + wh[2 * g + 1] + j * block;
        STEM_MAC(a0, STEM_BCAST(0), w0);
      }
      STEM_STORE(a0, j, blk);
    }
  }
}
#undef STEM_MAC
#undef STEM_BCAST
#undef STEM_STORE

/* The weights k (M x taps, in product order) as stem_row_avx2 reads them: per group of two
 * 8-channel blocks (a last odd block alone) the 4-byte steps with a nonzero weight, 32 bytes
 * per block (channel j's four bytes at 4j), and in ``where`` each step's row (of ``seg``
 * bytes each) and byte offset; ``active`` the number of steps per group. */
static void pack_steps(const int8_t *k, size_t taps, size_t seg, size_t m, int8_t *packed,
                       uint16_t *where, size_t *active) {
  const size_t steps = taps / 4, row_steps = seg / 4;
  for (size_t blk = 0; blk < m / 8;) { /* groups of two blocks, as stem_row_avx2 reads */
    const size_t nb = blk + 2 <= m / 8 ? 2 : 1;
    size_t n = 0;
    for (size_t g = 0; g < steps; ++g) {
      int8_t *dst = packed + blk * steps * 32 + n * nb * 32;
      int nonzero = 0;
      for (size_t jj = 0; jj < 8 * nb; ++jj) {
        memcpy(dst + 4 * jj, k + (8 * blk + jj) * taps + 4 * g, 4);
        nonzero |= load4((const uint8_t *)(dst + 4 * jj)) != 0;
      }
      if (!nonzero) continue; /* all zero in the group: adds nothing */
      where[(blk * steps + n) * 2] = (uint16_t)(g / row_steps);           /* row */
      where[(blk * steps + n) * 2 + 1] = (uint16_t)(4 * (g % row_steps)); /* byte offset */
      ++n;
    }
    active[blk] = n;
    blk += nb;
  }
}
#endif


/* Scratch: five padded interleaved rows (a ring of four and a padding row), the weights in
 * product order, the bias with the padding's products taken out, and for AVX2 the packed
 * steps, their rows/offsets and counts per block. */
static size_t stem_scratch_size(size_t c, size_t w, size_t m) {
  const size_t blocks = m / 8 + 1; /* as stem_image lays it out, with 8 bytes per alignment */
  return 5 * (w + 2) * c + 2 * m * 16 * c + blocks * 4 * c * 2 * sizeof(uint16_t) +
         blocks * sizeof(size_t) + m * sizeof(int32_t) + 3 * 8;
}

/* The parts of the scratch buffer (stem_scratch_size) the row kernels read: a ring of four
 * input rows and a row of the padding byte, the weights in product order, their AVX2 steps
 * with their rows/offsets and counts per block, and the bias less the padding's products. */
typedef struct RowScratch {
  uint8_t *ring, *padding;
  int8_t *k, *packed;
  uint16_t *where;
  size_t *active;
  int32_t *bias;
} RowScratch;

static RowScratch row_scratch(uint8_t *scratch, size_t row, size_t m, size_t taps, uint8_t pad) {
  RowScratch r;
  r.ring = scratch;
  r.padding = scratch + 4 * row;
  r.k = (int8_t *)(r.padding + row);
  r.packed = r.k + m * taps;
  r.where = (uint16_t *)(((uintptr_t)(r.packed + m * taps) + 7) & ~(uintptr_t)7);
  r.active = (size_t *)(((uintptr_t)(r.where + (m / 8 + 1) * (taps / 4) * 2) + 7) & ~(uintptr_t)7);
  r.bias = (int32_t *)(((uintptr_t)(r.active + m / 8 + 1) + 7) & ~(uintptr_t)7);
  memset(r.padding, pad, row);
  return r;
}

/* Once r->k holds the weights: the bias less pad x (each output's weight sum), which leaves the
 * products of x - pad, and the AVX2 steps of rows of ``seg`` bytes where ``simd``. */
static void finish_weights(RowScratch *r, const int32_t *bias, size_t m, size_t taps, size_t seg,
                           uint8_t pad, int simd) {
  for (size_t o = 0; o < m; ++o) {
    int32_t sum = 0;
    for (size_t q = 0; q < taps; ++q) sum += r->k[o * taps + q];
    r->bias[o] = bias[o] - (int32_t)pad * sum;
  }
#if defined(SACCADE_X86)
  if (simd) pack_steps(r->k, taps, seg, m, r->packed, r->where, r->active);
#else
  (void)seg;
  (void)simd;
#endif
}

/* 1 when image rows 2k, 2k + 1 equal rows 2k - 2, 2k - 1 in every plane (1 <= k < h / 2);
 * ``nhwc``: x is H x W x C, where two rows are 2WC contiguous bytes. */
static int stem_pair_repeats(const uint8_t *x, size_t c, size_t h, size_t w, size_t k, int nhwc) {
  if (nhwc) return !memcmp(x + 2 * k * w * c, x + (2 * k - 2) * w * c, 2 * w * c);
  for (size_t p = 0; p < c; ++p) {
    const uint8_t *a = x + p * h * w + 2 * k * w;
    if (memcmp(a, a - 2 * w, 2 * w)) return 0;
  }
  return 1;
}

/* Y for one image; returns 1 when the AVX2 rows ran. ``nhwc`` = 0: x is C planes (BlocksConv),
 * the weights M x 4C x 2 x 2 in blocks; ``nhwc`` = 1: x is H x W x C, the weights M x C x 3 x 3
 * (DownsampleConv). ``pad`` is the byte of the padding, the input's zero point: the sums take
 * it in like any input byte (so that they saturate where ORT's do) and the bias takes out its
 * products, pad x (the weights' sum), which leaves the products of x - pad. Output row i reads
 * image rows 2i - 2 to 2i + 1, so where those equal the previous row's four (a letterbox's
 * padding bands), row i is row i - 1's bytes, copied instead of computed. */
static int stem_image(const uint8_t *x, uint8_t *y, size_t c, size_t h, size_t w, size_t m,
                      const int8_t *weights, const int32_t *bias, const float *scale, uint8_t zp,
                      const uint8_t *table, int saturate, int portable, uint8_t *scratch,
                      LookupFn lookup, int nhwc, uint8_t pad) {
  const size_t taps = 16 * c, oh = h / 2, ow = w / 2, row = (w + 2) * c;
  RowScratch rs = row_scratch(scratch, row, m, taps, pad);
  uint8_t *ring = rs.ring, *zero = rs.padding;
  if (nhwc)
    down_pack_weights(weights, rs.k, c, m);
  else
    stem_pack_weights(weights, rs.k, c, m);
  int simd = 0;
#if defined(SACCADE_X86)
  simd = !portable && saturate && m % 8 == 0 && lookup != lookup_scalar; /* AVX2 seen */
#endif
  finish_weights(&rs, bias, m, taps, 4 * c, pad, simd);
  int repeats = 0; /* row i's newest pair (image rows 2i, 2i + 1) equals the pair before it */
  for (size_t i = 0; i < oh; ++i) {
    const int prev_repeats = repeats; /* the same for row i - 1's newest pair */
    repeats = i > 0 && stem_pair_repeats(x, c, h, w, i, nhwc);
    uint8_t *rows[4];
    for (size_t s = 0; s < 4; ++s) {
      const ptrdiff_t r = (ptrdiff_t)(2 * i + s) - 2; /* image row of kernel row s/2, dy s%2 */
      rows[s] = r < 0 ? zero : ring + (size_t)r % 4 * row;
      if (s < 2) continue; /* rows 2i - 2, 2i - 1: the previous output row's (or padding) */
      if (nhwc) { /* already interleaved: one block of padding, then the row */
        memset(rows[s], pad, 2 * c);
        memcpy(rows[s] + 2 * c, x + (size_t)r * w * c, w * c);
        continue;
      }
#if defined(SACCADE_X86)
      if (simd && c == 3)
        stem_interleave3(x, rows[s], h, w, (size_t)r);
      else
#endif
        stem_interleave_portable(x, rows[s], c, h, w, (size_t)r);
    }
    uint8_t *out = y + i * ow * m;
    if (prev_repeats && repeats) { /* i >= 2: the same four rows as row i - 1 */
      memcpy(out, out - ow * m, ow * m);
      continue;
    }
#if defined(SACCADE_X86)
    if (simd)
      stem_row_avx2(rows, out, ow, 2 * c, 4 * c, m, rs.packed, rs.where, rs.active, rs.bias,
                    scale, zp);
    else
#endif
      stem_row_portable(rows, out, ow, 4, 4 * c, 2 * c, m, rs.k, rs.bias, scale, zp, saturate);
    lookup(out, out, ow * m, table);
  }
  return simd;
}

/* A 3x3 stride-1 kernel w[o][ch][r][s] (M x C x 3 x 3) in the order its rows are read: input
 * row i - 1 + r, the 3C bytes of pixels j - 1 to j + 1 (tap s, then channel): k[o * 9C + q]. */
static void conv3_pack_weights(const int8_t *weights, int8_t *k, size_t c, size_t m) {
  const size_t taps = 9 * c;
  for (size_t o = 0; o < m; ++o)
    for (size_t q = 0; q < taps; ++q) {
      const size_t r = q / (3 * c), tap = (q / c) % 3, ch = q % c;
      k[o * taps + q] = weights[((o * c + ch) * 3 + r) * 3 + tap];
    }
}

/* 1 when row r of the H x W x C image x equals row r - 1 (0 for the first and past the last). */
static int row_repeats(const uint8_t *x, size_t c, size_t h, size_t w, ptrdiff_t r) {
  if (r < 1 || (size_t)r >= h) return 0;
  return !memcmp(x + (size_t)r * w * c, x + (size_t)(r - 1) * w * c, w * c);
}

/* Conv3x3 for one image (H x W x C in, H x W x M out); returns 1 when the AVX2 rows ran. The
 * rows are BlocksConv's with three input rows of 3C bytes per pixel, one pixel apart, and the
 * padding byte ``pad`` around the image; the bias takes out the padding's products as in
 * stem_image. Output row i reads input rows i - 1 to i + 1, so where those equal row i - 1's
 * three (rows i - 2 to i + 1 all equal: a letterbox's padding bands), it copies row i - 1. */
static int conv3_image(const uint8_t *x, uint8_t *y, size_t c, size_t h, size_t w, size_t m,
                       const int8_t *weights, const int32_t *bias, const float *scale, uint8_t zp,
                       const uint8_t *table, int saturate, int portable, uint8_t *scratch,
                       LookupFn lookup, uint8_t pad) {
  const size_t taps = 9 * c, row = (w + 2) * c;
  RowScratch rs = row_scratch(scratch, row, m, taps, pad);
  uint8_t *ring = rs.ring, *padding = rs.padding;
  conv3_pack_weights(weights, rs.k, c, m);
  int simd = 0;
#if defined(SACCADE_X86)
  simd = !portable && saturate && m % 8 == 0 && c % 4 == 0 && lookup != lookup_scalar;
#endif
  finish_weights(&rs, bias, m, taps, 3 * c, pad, simd);
  /* eq[d]: input row i - 1 + d equals the row before it, for d = 0, 1, 2 */
  int eq[3] = {0, 0, row_repeats(x, c, h, w, 0)};
  for (size_t i = 0; i < h; ++i) {
    eq[0] = eq[1];
    eq[1] = eq[2];
    eq[2] = row_repeats(x, c, h, w, (ptrdiff_t)i + 1);
    uint8_t *rows[4];
    for (size_t d = 0; d < 3; ++d) {
      const ptrdiff_t r = (ptrdiff_t)(i + d) - 1;
      rows[d] = r < 0 || (size_t)r >= h ? padding : ring + (size_t)r % 4 * row;
      if (r < 0 || (size_t)r >= h || (d < 2 && i > 0)) continue; /* fetched already */
      memset(rows[d], pad, c); /* one pixel of padding on each side */
      memcpy(rows[d] + c, x + (size_t)r * w * c, w * c);
      memset(rows[d] + (w + 1) * c, pad, c);
    }
    rows[3] = padding;
    uint8_t *out = y + i * w * m;
    if (i >= 2 && eq[0] && eq[1] && eq[2]) { /* the same three rows as row i - 1 */
      memcpy(out, out - w * m, w * m);
      continue;
    }
#if defined(SACCADE_X86)
    if (simd)
      stem_row_avx2(rows, out, w, c, taps / 4, m, rs.packed, rs.where, rs.active, rs.bias, scale,
                    zp);
    else
#endif
      stem_row_portable(rows, out, w, 3, 3 * c, c, m, rs.k, rs.bias, scale, zp, saturate);
    lookup(out, out, w * m, table);
  }
  return simd;
}

/* BlocksConv, DownsampleConv and Conv3x3: the same row kernels on three input forms. */
enum { FORM_BLOCKS = 0, FORM_DOWNSAMPLE = 1, FORM_CONV3 = 2 };
typedef struct StemForm {
  const char *name, *missing, *wrong_size, *wrong_shape;
  size_t inputs; /* 6, or 7 with the input's zero point */
  int kind;      /* FORM_* */
} StemForm;

static const StemForm g_blocks_form = {
    "BlocksConv", "BlocksConv: every input is required",
    "BlocksConv: W must be M x 4C x 2 x 2, B and S hold M values, Z one, T 256",
    "BlocksConv: X must be N x C x H x W (H, W even) and W M x 4C x 2 x 2", 6, FORM_BLOCKS};
static const StemForm g_down_form = {
    "DownsampleConv", "DownsampleConv: every input is required",
    "DownsampleConv: W must be M x C x 3 x 3, B and S hold M values, Z and XZ one, T 256",
    "DownsampleConv: X must be N x H x W x C (H, W even, C even) and W M x C x 3 x 3", 7,
    FORM_DOWNSAMPLE};
static const StemForm g_conv3_form = {
    "Conv3x3", "Conv3x3: every input is required",
    "Conv3x3: W must be M x C x 3 x 3, B and S hold M values, Z and XZ one, T 256",
    "Conv3x3: X must be N x H x W x C (C even) and W M x C x 3 x 3", 7, FORM_CONV3};

/* One image of any form; returns 1 when the AVX2 rows ran. */
static int form_image(int kind, const uint8_t *x, uint8_t *y, size_t c, size_t h, size_t w,
                      size_t m, const int8_t *weights, const int32_t *bias, const float *scale,
                      uint8_t zp, const uint8_t *table, int saturate, int portable,
                      uint8_t *scratch, LookupFn lookup, uint8_t pad) {
  if (kind == FORM_CONV3)
    return conv3_image(x, y, c, h, w, m, weights, bias, scale, zp, table, saturate, portable,
                       scratch, lookup, pad);
  return stem_image(x, y, c, h, w, m, weights, bias, scale, zp, table, saturate, portable,
                    scratch, lookup, kind == FORM_DOWNSAMPLE, pad);
}

static OrtStatus *compute_stem_form(const AttrKernel *kernel, OrtKernelContext *ctx,
                                    const StemForm *form) {
  const OrtApi *api = kernel->api;
  const OrtValue *x = NULL, *wt = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 0, &x));
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_INPUT, GetInputFn)(ctx, 1, &wt));
  if (!x || !wt) return fail(api, ORT_INVALID_ARGUMENT, form->missing);
  int64_t dims[8], wdims[8];
  size_t ndim = 0, count = 0, wndim = 0, wcount = 0;
  CHECK(element_count(api, x, dims, &ndim, &count));
  CHECK(element_count(api, wt, wdims, &wndim, &wcount));
  if (ndim != 4 || wndim != 4) return fail(api, ORT_INVALID_ARGUMENT, form->wrong_shape);
  /* c, h, w of the image whatever the layout */
  const int nhwc = form->kind != FORM_BLOCKS, halves = form->kind != FORM_CONV3;
  const size_t c = (size_t)dims[nhwc ? 3 : 1], h = (size_t)dims[nhwc ? 1 : 2];
  const size_t w = (size_t)dims[nhwc ? 2 : 3], n = (size_t)dims[0], m = (size_t)wdims[0];
  const int shape_ok = nhwc ? c % 2 == 0 && (size_t)wdims[1] == c && wdims[2] == 3 &&
                                  wdims[3] == 3
                            : (size_t)wdims[1] == 4 * c && wdims[2] == 2 && wdims[3] == 2;
  if ((halves && (h % 2 || w % 2)) || !shape_ok)
    return fail(api, ORT_INVALID_ARGUMENT, form->wrong_shape);
  const size_t oh = halves ? h / 2 : h, ow = halves ? w / 2 : w;
  void *wd = NULL, *bd = NULL, *sd = NULL, *zd = NULL, *td = NULL, *pd = NULL, *xd = NULL;
  void *yd = NULL;
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)wt, &wd));
  const size_t want[5] = {m, m, 1, 256, 1};
  void **data[5] = {&bd, &sd, &zd, &td, &pd};
  for (size_t i = 2; i < form->inputs; ++i)
    CHECK(sized_input(api, ctx, i, want[i - 2], form->missing, form->wrong_size, data[i - 2]));
  const int64_t out_dims[4] = {dims[0], (int64_t)oh, (int64_t)ow, (int64_t)m};
  OrtValue *y = NULL;
  CHECK(API_FN(api, SLOT_KERNEL_CONTEXT_GET_OUTPUT, GetOutputFn)(ctx, 0, out_dims, 4, &y));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)((OrtValue *)x, &xd));
  CHECK(API_FN(api, SLOT_GET_TENSOR_MUTABLE_DATA, GetTensorMutableDataFn)(y, &yd));
  if (!count || !m) return NULL;
  uint8_t *scratch = (uint8_t *)malloc(stem_scratch_size(c, w, m));
  if (!scratch) return fail(api, ORT_FAIL, "BlocksConv / DownsampleConv / Conv3x3: out of memory");
  const uint8_t pad = pd ? *(const uint8_t *)pd : 0;
  for (size_t img = 0; img < n; ++img)
    form_image(form->kind, (const uint8_t *)xd + img * c * h * w,
               (uint8_t *)yd + img * oh * ow * m, c, h, w, m, (const int8_t *)wd,
               (const int32_t *)bd, (const float *)sd, *(const uint8_t *)zd, (const uint8_t *)td,
               kernel->value != 0, 0, scratch, kernel->lookup, pad); /* value: saturate */
  free(scratch);
  return NULL;
}

static OrtStatus *compute_stem(void *kernel_ptr, OrtKernelContext *ctx) {
  return compute_stem_form((const AttrKernel *)kernel_ptr, ctx, &g_blocks_form);
}

static OrtStatus *compute_down(void *kernel_ptr, OrtKernelContext *ctx) {
  return compute_stem_form((const AttrKernel *)kernel_ptr, ctx, &g_down_form);
}

static OrtStatus *compute_conv3(void *kernel_ptr, OrtKernelContext *ctx) {
  return compute_stem_form((const AttrKernel *)kernel_ptr, ctx, &g_conv3_form);
}

static OrtStatus *create_stem(const CustomOp *op, const OrtApi *api, const OrtKernelInfo *info,
                              void **kernel) {
  (void)op;
  return create_attr_kernel(api, info, "saturate", "BlocksConv: out of memory", kernel);
}

static const char *stem_name(const CustomOp *op) { (void)op; return "BlocksConv"; }
static const char *down_name(const CustomOp *op) { (void)op; return "DownsampleConv"; }
static const char *conv3_name(const CustomOp *op) { (void)op; return "Conv3x3"; }
static int stem_input_type(const CustomOp *op, size_t i) { /* XZ, the 7th, is uint8 too */
  (void)op;
  static const int types[6] = {ELEMENT_UINT8, ELEMENT_INT8, ELEMENT_INT32,
                               ELEMENT_FLOAT, ELEMENT_UINT8, ELEMENT_UINT8};
  return i < 6 ? types[i] : ELEMENT_UINT8;
}
static size_t six(const CustomOp *op) { (void)op; return 6; }
static size_t seven(const CustomOp *op) { (void)op; return 7; }

static CustomOp g_stem_op = CUSTOM_OP(stem_name, stem_input_type, six, required, zero_arity,
                                      zero_arity, create_stem, compute_stem, free_kernel);

/* ---- ai.saccade_ros.DownsampleConv(X: uint8[N, H, W, C], W: int8[M, C, 3, 3], B: int32[M],
 * S: float[M], Z: uint8, T: uint8[256], XZ: uint8; saturate) -> Y: uint8[N, H/2, W/2, M]: ORT's
 * NHWC QLinearConv with a 3x3 kernel, stride 2 and one pixel of padding on each side (input zero
 * point XZ, symmetric int8 weights), its requantisation and the SiLU lookup T that follows it:
 * YOLO's downsampling convolutions. A 3x3 stride-2 convolution is a 2x2 one over 2x2 blocks with
 * a block of padding at the top and left, so this is BlocksConv's computation on an input that
 * is already interleaved, with the padding bytes XZ; each tap's C channels are summed in
 * adjacent pairs, as ORT does. Rows that repeat (a letterbox's padding bands, still bands of
 * repeated rows after the stem) are copied as in BlocksConv. */
static CustomOp g_down_op = CUSTOM_OP(down_name, stem_input_type, seven, required, zero_arity,
                                      zero_arity, create_stem, compute_down, free_kernel);

/* ---- ai.saccade_ros.Conv3x3(X: uint8[N, H, W, C], W: int8[M, C, 3, 3], B: int32[M], S: float[M],
 * Z: uint8, T: uint8[256], XZ: uint8; saturate) -> Y: uint8[N, H, W, M]: ORT's NHWC QLinearConv
 * with a 3x3 kernel, stride 1 and one pixel of padding (input zero point XZ, symmetric int8
 * weights), its requantisation and the SiLU lookup T: YOLO's bottleneck convolutions. The rows
 * are those of BlocksConv with three input rows whose 3C bytes per output pixel lie one pixel
 * apart; rows whose three input rows repeat the previous row's are copied. */
static CustomOp g_conv3_op = CUSTOM_OP(conv3_name, stem_input_type, seven, required, zero_arity,
                                       zero_arity, create_stem, compute_conv3, free_kernel);

/* For tests: the stem (``kind`` FORM_BLOCKS), the downsampling convolution (FORM_DOWNSAMPLE)
 * or the 3x3 stride-1 one (FORM_CONV3), those two with the padding byte ``pad``, on ``n``
 * images with the AVX2 rows (portable = 0, where they apply) or plain C; returns 1 when AVX2
 * ran, -1 when out of memory. */
int saccade_blocks_conv(const uint8_t *x, uint8_t *y, size_t n, size_t c, size_t h, size_t w,
                        size_t m, const int8_t *weights, const int32_t *bias, const float *scale,
                        uint8_t zp, const uint8_t *table, int saturate, int portable, int kind,
                        uint8_t pad) {
  uint8_t *scratch = (uint8_t *)malloc(stem_scratch_size(c, w, m));
  if (!scratch) return -1;
  const size_t out = kind == FORM_CONV3 ? h * w * m : (h / 2) * (w / 2) * m;
  int simd = 0;
  for (size_t img = 0; img < n; ++img)
    simd = form_image(kind, x + img * c * h * w, y + img * out, c, h, w, m, weights, bias, scale,
                      zp, table, saturate, portable, scratch, pick_lookup(portable), pad);
  free(scratch);
  return simd;
}

/* 1 when this build and CPU have the AVX2 stem rows (the rewrite is only worth it there). */
int saccade_blocks_conv_simd(void) {
#if defined(SACCADE_X86)
  return pick_lookup(0) != lookup_scalar;
#else
  return 0;
#endif
}

/* Called by ONNX Runtime's register_custom_ops_library / RegisterCustomOpsLibrary. */
OrtStatus *RegisterCustomOps(OrtSessionOptions *options, const OrtApiBase *base) {
  const OrtApi *api = base->GetApi(API_VERSION);
  if (!api) return NULL; /* an onnxruntime older than 1.16: nothing can be reported */
  g_kernel_template.api = api;
  g_kernel_template.lookup = pick_lookup(0);
  OrtCustomOpDomain *domain = NULL;
  CHECK(API_FN(api, SLOT_CREATE_CUSTOM_OP_DOMAIN, CreateCustomOpDomainFn)("ai.saccade_ros",
                                                                         &domain));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_lookup_op));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_concat_op));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_blocks_op));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_softmax_op));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_stem_op));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_down_op));
  CHECK(API_FN(api, SLOT_CUSTOM_OP_DOMAIN_ADD, CustomOpDomainAddFn)(domain, &g_conv3_op));
  return API_FN(api, SLOT_ADD_CUSTOM_OP_DOMAIN, AddCustomOpDomainFn)(options, domain);
}
