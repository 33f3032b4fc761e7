#include "headloc/pose/pose_net.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <sstream>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define HEADLOC_POSE_NET_AVX2 1
#endif

namespace headloc {
namespace {

int round_up8(int n) { return (n + 7) / 8 * 8; }

// An index computed in int (every size here is far below 2^31) as a container's index.
size_t at(int i) { return static_cast<size_t>(i); }

// ---- the reference: channels first, the stored layout, plain loops -----------------------------

// Same convolution + bias + ReLU of c x side x side (channels first) into f x side x side.
void conv_reference(const std::vector<float>& in, int c, int side, const PoseNetConv& layer,
                    std::vector<float>& out) {
  const int k = layer.size, pad = k / 2, f = layer.filters;
  out.assign(static_cast<size_t>(f) * static_cast<size_t>(side * side), 0.0f);
  for (int o = 0; o < f; ++o) {
    const float* w = layer.weights.ptr<float>(o);
    for (int y = 0; y < side; ++y) {
      for (int x = 0; x < side; ++x) {
        float s = layer.bias.at<float>(o);
        for (int i = 0; i < c; ++i) {
          for (int dy = 0; dy < k; ++dy) {
            const int yy = y + dy - pad;
            if (yy < 0 || yy >= side) continue;
            for (int dx = 0; dx < k; ++dx) {
              const int xx = x + dx - pad;
              if (xx < 0 || xx >= side) continue;
              s += w[(i * k + dy) * k + dx] * in[at((i * side + yy) * side + xx)];
            }
          }
        }
        out[at((o * side + y) * side + x)] = std::max(s, 0.0f);
      }
    }
  }
}

// 2 x 2 max pool of stride 2, channels first.
void pool_reference(const std::vector<float>& in, int c, int side, std::vector<float>& out) {
  const int h = side / 2;
  out.assign(at(c * h * h), 0.0f);
  for (int i = 0; i < c; ++i) {
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < h; ++x) {
        const auto v = [&](int yy, int xx) { return in[at((i * side + yy) * side + xx)]; };
        out[at((i * h + y) * h + x)] =
            std::max(std::max(v(2 * y, 2 * x), v(2 * y, 2 * x + 1)),
                     std::max(v(2 * y + 1, 2 * x), v(2 * y + 1, 2 * x + 1)));
      }
    }
  }
}

// ---- the run-time path: channels last ----------------------------------------------------------

// Channels-last same convolution + bias + ReLU, filters padded to fp (a multiple of 8):
// in is the zero-padded (side + k - 1)^2 x c input, w [dy][dx][i][fp], out side^2 x f.
void conv_hwc_plain(const float* in, int c, int side, int k, const float* w, const float* bias,
                    int f, int fp, float* out) {
  const int wp = side + k - 1;
  std::vector<float> acc(static_cast<size_t>(fp));
  for (int y = 0; y < side; ++y) {
    for (int x = 0; x < side; ++x) {
      std::copy(bias, bias + fp, acc.begin());
      for (int dy = 0; dy < k; ++dy) {
        for (int dx = 0; dx < k; ++dx) {
          const float* ip = in + static_cast<size_t>(((y + dy) * wp + x + dx) * c);
          const float* wr = w + static_cast<size_t>((dy * k + dx) * c * fp);
          for (int i = 0; i < c; ++i) {
            const float v = ip[i];
            const float* wi = wr + static_cast<size_t>(i * fp);
            for (int o = 0; o < fp; ++o) acc[static_cast<size_t>(o)] += v * wi[o];
          }
        }
      }
      float* op = out + static_cast<size_t>((y * side + x) * f);
      for (int o = 0; o < f; ++o) op[o] = std::max(acc[static_cast<size_t>(o)], 0.0f);
    }
  }
}

// out[o] = bias[o] + sum_i in[i] w[i][o] (w n x op), ReLU when relu; o < outputs written.
void dense_plain(const float* in, int n, const float* w, const float* bias, int outputs, int op,
                 bool relu, float* out) {
  std::vector<float> acc(bias, bias + op);
  for (int i = 0; i < n; ++i) {
    const float v = in[i];
    const float* wi = w + static_cast<size_t>(i) * static_cast<size_t>(op);
    for (int o = 0; o < op; ++o) acc[static_cast<size_t>(o)] += v * wi[o];
  }
  for (int o = 0; o < outputs; ++o) {
    out[o] = relu ? std::max(acc[static_cast<size_t>(o)], 0.0f) : acc[static_cast<size_t>(o)];
  }
}

#if HEADLOC_POSE_NET_AVX2
// P output pixels of one row from column x: their P x NV accumulators (fp = 8 NV filters) in
// registers, each weight vector loaded once for the P pixels (AVX2 + FMA).
template <int NV, int P>
__attribute__((target("avx2,fma"))) inline void conv_pixels_avx2(const float* in, int c, int wp,
                                                                 int k, const float* w,
                                                                 const float* bias, int f, int y,
                                                                 int x, float* out, int side) {
  constexpr int kFp = 8 * NV;
  __m256 acc[P][NV];
#pragma GCC unroll 8
  for (int p = 0; p < P; ++p)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) acc[p][v] = _mm256_loadu_ps(bias + 8 * v);
  for (int dy = 0; dy < k; ++dy) {
    for (int dx = 0; dx < k; ++dx) {
      const float* ip = in + static_cast<size_t>(((y + dy) * wp + x + dx) * c);
      const float* wr = w + static_cast<size_t>((dy * k + dx) * c * kFp);
      for (int i = 0; i < c; ++i) {
        const float* wi = wr + static_cast<size_t>(i * kFp);
        if constexpr (NV * (P + 1) + 1 <= 16) {
          // The weights in registers, then one broadcast per pixel.
          __m256 wv[NV];
#pragma GCC unroll 8
          for (int v = 0; v < NV; ++v) wv[v] = _mm256_loadu_ps(wi + 8 * v);
#pragma GCC unroll 8
          for (int p = 0; p < P; ++p) {
            const __m256 b = _mm256_broadcast_ss(ip + p * c + i);
#pragma GCC unroll 8
            for (int v = 0; v < NV; ++v) acc[p][v] = _mm256_fmadd_ps(b, wv[v], acc[p][v]);
          }
        } else {
          // Too few of the 16 registers for the weights too: each read by its multiply-add.
          __m256 b[P];
#pragma GCC unroll 8
          for (int p = 0; p < P; ++p) b[p] = _mm256_broadcast_ss(ip + p * c + i);
#pragma GCC unroll 8
          for (int v = 0; v < NV; ++v) {
            const __m256 wv = _mm256_loadu_ps(wi + 8 * v);
#pragma GCC unroll 8
            for (int p = 0; p < P; ++p) acc[p][v] = _mm256_fmadd_ps(b[p], wv, acc[p][v]);
          }
        }
      }
    }
  }
  const __m256 zero = _mm256_setzero_ps();
  if (f == kFp) {
#pragma GCC unroll 8
    for (int p = 0; p < P; ++p) {
      float* o = out + static_cast<size_t>((y * side + x + p) * f);
#pragma GCC unroll 8
      for (int v = 0; v < NV; ++v) _mm256_storeu_ps(o + 8 * v, _mm256_max_ps(acc[p][v], zero));
    }
    return;
  }
  alignas(32) float tmp[kFp];
#pragma GCC unroll 8
  for (int p = 0; p < P; ++p) {
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) _mm256_store_ps(tmp + 8 * v, _mm256_max_ps(acc[p][v], zero));
    std::memcpy(out + static_cast<size_t>((y * side + x + p) * f), tmp,
                sizeof(float) * static_cast<size_t>(f));
  }
}

// The same with AVX-512 (F): 16 filters a vector, NV vectors (f = 16 NV exactly), P pixels;
// 32 vector registers hold more accumulators. Each output's sum is taken in the same order as
// conv_pixels_avx2's (dy, dx, input channel), so both give the same floats.
template <int NV, int P>
__attribute__((target("avx512f"))) inline void conv_pixels_avx512(const float* in, int c, int wp,
                                                                  int k, const float* w,
                                                                  const float* bias, int y, int x,
                                                                  float* out, int side) {
  constexpr int kF = 16 * NV;
  __m512 acc[P][NV];
  for (int p = 0; p < P; ++p)
    for (int v = 0; v < NV; ++v) acc[p][v] = _mm512_loadu_ps(bias + 16 * v);
  for (int dy = 0; dy < k; ++dy) {
    for (int dx = 0; dx < k; ++dx) {
      const float* ip = in + static_cast<size_t>(((y + dy) * wp + x + dx) * c);
      const float* wr = w + static_cast<size_t>((dy * k + dx) * c * kF);
      for (int i = 0; i < c; ++i) {
        const float* wi = wr + static_cast<size_t>(i * kF);
        __m512 wv[NV];
#pragma GCC unroll 8
        for (int v = 0; v < NV; ++v) wv[v] = _mm512_loadu_ps(wi + 16 * v);
#pragma GCC unroll 16
        for (int p = 0; p < P; ++p) {
          const __m512 b = _mm512_set1_ps(ip[p * c + i]);
#pragma GCC unroll 8
          for (int v = 0; v < NV; ++v) acc[p][v] = _mm512_fmadd_ps(b, wv[v], acc[p][v]);
        }
      }
    }
  }
  // (maskz: GCC 12's _mm512_max_ps reads an "undefined" vector and -Werror rejects that.)
  const __m512 zero = _mm512_setzero_ps();
  for (int p = 0; p < P; ++p) {
    float* o = out + static_cast<size_t>((y * side + x + p) * kF);
    for (int v = 0; v < NV; ++v)
      _mm512_storeu_ps(o + 16 * v, _mm512_maskz_max_ps(0xFFFF, acc[p][v], zero));
  }
}

// The channels-last convolution with 8 NV filters: kPixels at a time, 8 / NV of them (at
// least 8 independent multiply-add chains: an FMA's latency is about 4 cycles and two issue a
// cycle), the row's rest one by one. (Blocks of at most 32 filters with two pixels each for the
// 64-filter layer measured slower: 115 against 100 us a forward pass.)
template <int NV>
__attribute__((target("avx2,fma"))) void conv_hwc_avx2(const float* in, int c, int side, int k,
                                                       const float* w, const float* bias, int f,
                                                       float* out) {
  constexpr int kPixels = NV >= 8 ? 1 : 8 / NV;
  const int wp = side + k - 1;
  for (int y = 0; y < side; ++y) {
    int x = 0;
    for (; x + kPixels <= side; x += kPixels)
      conv_pixels_avx2<NV, kPixels>(in, c, wp, k, w, bias, f, y, x, out, side);
    for (; x < side; ++x) conv_pixels_avx2<NV, 1>(in, c, wp, k, w, bias, f, y, x, out, side);
  }
}

// Pixels per call of conv_pixels_avx512: about 16 accumulators for every filter count.
template <int NV>
__attribute__((target("avx512f"))) void conv_hwc_avx512(const float* in, int c, int side, int k,
                                                        const float* w, const float* bias, int f,
                                                        float* out) {
  constexpr int kPixels = NV >= 4 ? 4 : 16 / NV / 2 * 2;
  const int wp = side + k - 1;
  (void)f;
  for (int y = 0; y < side; ++y) {
    int x = 0;
    for (; x + kPixels <= side; x += kPixels)
      conv_pixels_avx512<NV, kPixels>(in, c, wp, k, w, bias, y, x, out, side);
    for (; x < side; ++x) conv_pixels_avx512<NV, 1>(in, c, wp, k, w, bias, y, x, out, side);
  }
}

template <int NV>
__attribute__((target("avx2,fma"))) void dense_avx2(const float* in, int n, const float* w,
                                                    const float* bias, int outputs, bool relu,
                                                    float* out) {
  constexpr int kOp = 8 * NV;
  __m256 acc[NV];
  for (int v = 0; v < NV; ++v) acc[v] = _mm256_loadu_ps(bias + 8 * v);
  for (int i = 0; i < n; ++i) {
    const __m256 b = _mm256_broadcast_ss(in + i);
    const float* wi = w + static_cast<size_t>(i) * kOp;
    for (int v = 0; v < NV; ++v) acc[v] = _mm256_fmadd_ps(b, _mm256_loadu_ps(wi + 8 * v), acc[v]);
  }
  alignas(32) float tmp[kOp];
  const __m256 zero = _mm256_setzero_ps();
  for (int v = 0; v < NV; ++v)
    _mm256_store_ps(tmp + 8 * v, relu ? _mm256_max_ps(acc[v], zero) : acc[v]);
  std::memcpy(out, tmp, sizeof(float) * static_cast<size_t>(outputs));
}

bool has_avx2_fma() {
  static const bool yes = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return yes;
}
bool has_avx512f() {
  static const bool yes = has_avx2_fma() && __builtin_cpu_supports("avx512f");
  return yes;
}

// PoseNetSimd::kBest as HEADLOC_SIMD (generic, avx2; as the SAD engine reads it) narrows it.
PoseNetSimd best_simd() {
  static const PoseNetSimd simd = [] {
    const char* forced = std::getenv("HEADLOC_SIMD");
    if (forced != nullptr && std::strcmp(forced, "generic") == 0) return PoseNetSimd::kPlain;
    if (forced != nullptr && std::strcmp(forced, "avx2") == 0) return PoseNetSimd::kAvx2;
    return PoseNetSimd::kBest;
  }();
  return simd;
}

using ConvFn = void (*)(const float*, int, int, int, const float*, const float*, int, float*);
using DenseFn = void (*)(const float*, int, const float*, const float*, int, bool, float*);
ConvFn conv_avx2_for(int nv) {
  static constexpr ConvFn kTable[] = {nullptr,          conv_hwc_avx2<1>, conv_hwc_avx2<2>,
                                      conv_hwc_avx2<3>, conv_hwc_avx2<4>, conv_hwc_avx2<5>,
                                      conv_hwc_avx2<6>, conv_hwc_avx2<7>, conv_hwc_avx2<8>};
  return nv >= 1 && nv <= 8 && has_avx2_fma() ? kTable[nv] : nullptr;
}
// For filters in 16s (f = 16 nv, 16..64).
ConvFn conv_avx512_for(int f) {
  static constexpr ConvFn kTable[] = {nullptr, conv_hwc_avx512<1>, conv_hwc_avx512<2>,
                                      conv_hwc_avx512<3>, conv_hwc_avx512<4>};
  return f % 16 == 0 && f / 16 <= 4 && has_avx512f() ? kTable[f / 16] : nullptr;
}
DenseFn dense_avx2_for(int nv) {
  static constexpr DenseFn kTable[] = {
      nullptr,       dense_avx2<1>, dense_avx2<2>, dense_avx2<3>, dense_avx2<4>, dense_avx2<5>,
      dense_avx2<6>, dense_avx2<7>, dense_avx2<8>, nullptr,       nullptr,       nullptr,
      nullptr,       nullptr,       nullptr,       nullptr,       dense_avx2<16>};
  return nv >= 1 && nv <= 16 && has_avx2_fma() ? kTable[nv] : nullptr;
}
#endif

// 2 x 2 max pool of stride 2, channels last, of side x side x c into the interior of a
// zero-padded (side / 2 + 2 pad)^2 x c buffer (pad 0: no border).
void pool_hwc(const float* in, int c, int side, int pad, float* out) {
  const int h = side / 2, wp = h + 2 * pad;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < h; ++x) {
      const float* a = in + static_cast<size_t>(((2 * y) * side + 2 * x) * c);
      const float* b = a + c;
      const float* d = a + static_cast<size_t>(side * c);
      const float* e = d + c;
      float* o = out + static_cast<size_t>(((y + pad) * wp + x + pad) * c);
      for (int i = 0; i < c; ++i) o[i] = std::max(std::max(a[i], b[i]), std::max(d[i], e[i]));
    }
  }
}

// A 1 x n bias row zero-padded to `padded` values.
std::vector<float> padded_bias(const cv::Mat& bias, int padded) {
  std::vector<float> out(static_cast<size_t>(padded), 0.0f);
  std::copy(bias.ptr<float>(0), bias.ptr<float>(0) + bias.cols, out.begin());
  return out;
}

void check_matrix(const cv::Mat& m, int rows, int cols, const std::string& what) {
  if (m.type() != CV_32FC1 || m.rows != rows || m.cols != cols) {
    throw Error("pose network: " + what + " must be a " + std::to_string(rows) + " x " +
                std::to_string(cols) + " float matrix");
  }
  if (!cv::checkRange(m)) throw Error("pose network: " + what + " holds a non-finite number");
}

}  // namespace

PoseNet::PoseNet(int input_side, const std::vector<std::pair<int, int>>& conv,
                 const std::vector<int>& dense)
    : input_side_(input_side) {
  int c = 1, side = input_side;
  for (const auto& [filters, size] : conv) {
    if (filters < 1 || size < 1) throw Error("pose network: a convolution needs filters and size");
    PoseNetConv l;
    l.filters = filters;
    l.size = size;
    l.weights = cv::Mat::zeros(filters, c * size * size, CV_32F);
    l.bias = cv::Mat::zeros(1, filters, CV_32F);
    conv_.push_back(l);
    c = filters;
    side /= 2;
  }
  int n = c * side * side;
  for (int outputs : dense) {
    if (outputs < 1) throw Error("pose network: a dense layer needs outputs");
    dense_.push_back({cv::Mat::zeros(outputs, n, CV_32F), cv::Mat::zeros(1, outputs, CV_32F)});
    n = outputs;
  }
  prepare();
}

int PoseNet::flat_inputs() const {
  int c = 1, side = input_side_;
  for (const PoseNetConv& l : conv_) {
    c = l.filters;
    side /= 2;
  }
  return c * side * side;
}

long long PoseNet::multiply_adds() const {
  long long n = 0;
  int c = 1, side = input_side_;
  for (const PoseNetConv& l : conv_) {
    n += static_cast<long long>(side) * side * c * l.size * l.size * l.filters;
    c = l.filters;
    side /= 2;
  }
  for (const PoseNetDense& d : dense_) n += static_cast<long long>(d.weights.rows) * d.weights.cols;
  return n;
}

std::string PoseNet::summary() const {
  std::ostringstream s;
  s << input_side_ << "x" << input_side_;
  for (const PoseNetConv& l : conv_) s << " conv" << l.size << "x" << l.filters;
  for (const PoseNetDense& d : dense_) s << " fc" << d.weights.rows;
  return s.str();
}

void PoseNet::prepare() {
  if (input_side_ < 4 || input_side_ > 128) {
    throw Error("pose network: input side " + std::to_string(input_side_) + ", expected 4..128");
  }
  if (dense_.empty()) throw Error("pose network: no dense layer");
  int c = 1, side = input_side_;
  conv_rt_.clear();
  conv_bias_rt_.clear();
  for (size_t li = 0; li < conv_.size(); ++li) {
    const PoseNetConv& l = conv_[li];
    const std::string name = "convolution " + std::to_string(li + 1);
    if (l.size < 1 || l.size > 7 || l.size % 2 == 0)
      throw Error("pose network: " + name + " size must be odd, 1..7");
    if (side < 2) throw Error("pose network: " + name + " pools a window smaller than 2");
    check_matrix(l.weights, l.filters, c * l.size * l.size, name + " weights");
    check_matrix(l.bias, 1, l.filters, name + " bias");
    const int fp = round_up8(l.filters), k = l.size;
    std::vector<float> w(static_cast<size_t>(k * k * c * fp), 0.0f);
    for (int o = 0; o < l.filters; ++o)
      for (int i = 0; i < c; ++i)
        for (int dy = 0; dy < k; ++dy)
          for (int dx = 0; dx < k; ++dx)
            w[at(((dy * k + dx) * c + i) * fp + o)] = l.weights.at<float>(o, (i * k + dy) * k + dx);
    conv_rt_.push_back(std::move(w));
    conv_bias_rt_.push_back(padded_bias(l.bias, fp));
    c = l.filters;
    side /= 2;
  }
  dense_rt_.clear();
  dense_bias_rt_.clear();
  int n = c * side * side;
  for (size_t li = 0; li < dense_.size(); ++li) {
    const PoseNetDense& d = dense_[li];
    const std::string name = "dense layer " + std::to_string(li + 1);
    const int outputs = d.weights.rows;
    if (outputs < 1) throw Error("pose network: " + name + " has no outputs");
    check_matrix(d.weights, outputs, n, name + " weights");
    check_matrix(d.bias, 1, outputs, name + " bias");
    const int op = round_up8(outputs);
    std::vector<float> w(static_cast<size_t>(n) * static_cast<size_t>(op), 0.0f);
    for (int o = 0; o < outputs; ++o) {
      for (int i = 0; i < n; ++i) {
        // The first dense layer reads the last pool channels last: input (y, x, ch) is stored
        // at [ch][y][x].
        int stored = i;
        if (li == 0 && !conv_.empty()) {
          const int ch = i % c, pix = i / c;
          stored = ch * side * side + pix;
        }
        w[static_cast<size_t>(i) * static_cast<size_t>(op) + static_cast<size_t>(o)] =
            d.weights.at<float>(o, stored);
      }
    }
    dense_rt_.push_back(std::move(w));
    dense_bias_rt_.push_back(padded_bias(d.bias, op));
    n = outputs;
  }
}

void PoseNet::forward_reference(const float* in, float* out) const {
  CV_Assert(!empty());
  std::vector<float> a(in, in + static_cast<size_t>(input_side_ * input_side_)), b;
  int c = 1, side = input_side_;
  for (const PoseNetConv& l : conv_) {
    conv_reference(a, c, side, l, b);
    pool_reference(b, l.filters, side, a);
    c = l.filters;
    side /= 2;
  }
  for (size_t li = 0; li < dense_.size(); ++li) {
    const PoseNetDense& d = dense_[li];
    b.assign(static_cast<size_t>(d.weights.rows), 0.0f);
    for (int o = 0; o < d.weights.rows; ++o) {
      float s = d.bias.at<float>(o);
      const float* w = d.weights.ptr<float>(o);
      for (int i = 0; i < d.weights.cols; ++i) s += w[i] * a[static_cast<size_t>(i)];
      b[static_cast<size_t>(o)] = li + 1 < dense_.size() ? std::max(s, 0.0f) : s;
    }
    a.swap(b);
  }
  std::copy(a.begin(), a.end(), out);
}

void PoseNet::forward(const float* in, float* out, PoseNetSimd simd) const {
  CV_Assert(!empty() && conv_rt_.size() == conv_.size() && dense_rt_.size() == dense_.size());
#if HEADLOC_POSE_NET_AVX2
  if (simd == PoseNetSimd::kBest) simd = best_simd();
#endif
  // The padded input of each convolution and its output (per call: a few allocations of at
  // most 64 KB, no state shared between callers; the padded biases are prepare()'s).
  std::vector<float> padded, conv_out;
  int c = 1, side = input_side_;
  if (!conv_.empty()) {
    const int pad = conv_[0].size / 2, wp = side + 2 * pad;
    padded.assign(at(wp * wp), 0.0f);
    for (int y = 0; y < side; ++y)
      std::copy(in + y * side, in + (y + 1) * side, padded.data() + (y + pad) * wp + pad);
  } else {
    padded.assign(in, in + side * side);
  }
  for (size_t li = 0; li < conv_.size(); ++li) {
    const PoseNetConv& l = conv_[li];
    const std::vector<float>& bias = conv_bias_rt_[li];
    const int fp = static_cast<int>(bias.size());
    conv_out.resize(at(side * side * l.filters));
    bool done = false;
#if HEADLOC_POSE_NET_AVX2
    ConvFn fn = nullptr;
    if (simd == PoseNetSimd::kBest) fn = conv_avx512_for(l.filters);
    if (fn == nullptr && simd != PoseNetSimd::kPlain) fn = conv_avx2_for(fp / 8);
    if (fn != nullptr) {
      fn(padded.data(), c, side, l.size, conv_rt_[li].data(), bias.data(), l.filters,
         conv_out.data());
      done = true;
    }
#endif
    if (!done) {
      conv_hwc_plain(padded.data(), c, side, l.size, conv_rt_[li].data(), bias.data(), l.filters,
                     fp, conv_out.data());
    }
    const int next_pad = li + 1 < conv_.size() ? conv_[li + 1].size / 2 : 0;
    const int h = side / 2, wp = h + 2 * next_pad;
    padded.assign(at(wp * wp * l.filters), 0.0f);
    pool_hwc(conv_out.data(), l.filters, side, next_pad, padded.data());
    c = l.filters;
    side = h;
  }
  // padded now holds the flattened channels-last input of the first dense layer.
  std::vector<float>& a = padded;
  std::vector<float>& b = conv_out;
  for (size_t li = 0; li < dense_.size(); ++li) {
    const PoseNetDense& d = dense_[li];
    const std::vector<float>& bias = dense_bias_rt_[li];
    const int op = static_cast<int>(bias.size()), outputs = d.weights.rows, n = d.weights.cols;
    const bool relu = li + 1 < dense_.size();
    b.resize(static_cast<size_t>(outputs));
    bool done = false;
#if HEADLOC_POSE_NET_AVX2
    if (DenseFn fn = simd != PoseNetSimd::kPlain ? dense_avx2_for(op / 8) : nullptr) {
      fn(a.data(), n, dense_rt_[li].data(), bias.data(), outputs, relu, b.data());
      done = true;
    }
#endif
    if (!done) {
      dense_plain(a.data(), n, dense_rt_[li].data(), bias.data(), outputs, op, relu, b.data());
    }
    a.swap(b);
  }
  std::copy(a.begin(), a.begin() + outputs(), out);
}

void PoseNet::write(cv::FileStorage& fs) const {
  fs << "input_side" << input_side_;
  fs << "conv"
     << "[";
  for (const PoseNetConv& l : conv_) {
    fs << "{"
       << "filters" << l.filters << "size" << l.size << "weights" << l.weights << "bias" << l.bias
       << "}";
  }
  fs << "]";
  fs << "dense"
     << "[";
  for (const PoseNetDense& d : dense_)
    fs << "{"
       << "weights" << d.weights << "bias" << d.bias << "}";
  fs << "]";
}

PoseNet PoseNet::read(const cv::FileNode& node,
                      const std::function<FileError(const std::string&)>& bad) {
  if (!node.isMap()) throw bad("has no 'network' map");
  PoseNet net;
  if (!node["input_side"].isInt()) throw bad("'network.input_side' must be an integer");
  net.input_side_ = static_cast<int>(node["input_side"]);
  const cv::FileNode conv = node["conv"], dense = node["dense"];
  if (!conv.isSeq()) throw bad("'network.conv' must be a list");
  if (!dense.isSeq() || dense.size() < 1) throw bad("'network.dense' must be a non-empty list");
  for (const cv::FileNode& l : conv) {
    PoseNetConv c;
    if (!l["filters"].isInt() || !l["size"].isInt()) {
      throw bad("a 'network.conv' entry needs integer 'filters' and 'size'");
    }
    c.filters = static_cast<int>(l["filters"]);
    c.size = static_cast<int>(l["size"]);
    l["weights"] >> c.weights;
    l["bias"] >> c.bias;
    net.conv_.push_back(c);
  }
  for (const cv::FileNode& l : dense) {
    PoseNetDense d;
    l["weights"] >> d.weights;
    l["bias"] >> d.bias;
    net.dense_.push_back(d);
  }
  try {
    net.prepare();
  } catch (const Error& e) {
    throw bad(e.what());
  }
  return net;
}

}  // namespace headloc
