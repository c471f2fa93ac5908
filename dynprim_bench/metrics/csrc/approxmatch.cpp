// DG-Mesh's approximate EMD (approxmatch + matchcost of Fan et al.'s approxmatch.cu) on the CPU.
// The loop is written out in approxmatch.py's docstring and, readably, in approxmatch_reference;
// this is the same arithmetic in float32 without storing the n x n match: W is recomputed from
// the coordinates in each of two passes per level. Rows are cut into a fixed number of chunks
// whose column sums are added in chunk order, so the result does not depend on the thread count.
#include <torch/extension.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

constexpr int kChunks = 64;

// e^x for x <= 0 in plain arithmetic so that the loops vectorise (a libm call per element does
// not): x = n ln2 + r, |r| <= ln2 / 2, e^r by its degree-6 Taylor polynomial (relative error
// < 2e-7, float32 rounding level; CUDA's __expf is of the same order), 2^n through the exponent
// bits. Below -87 it returns 0 where expf gives a denormal < 1.2e-38: no match weight changes.
inline float exp_nonpositive(float x) {
  const bool tiny = x < -87.f;
  x = tiny ? -87.f : x;
  const float n = std::nearbyint(x * 1.44269504f);
  const float r = (x - n * 0.693145751953125f) - n * 1.428606765330187e-06f;
  const float p = 1.f + r * (1.f + r * (0.5f + r * (1.f / 6 + r * (1.f / 24 + r * (1.f / 120 + r * (1.f / 720))))));
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return tiny ? 0.f : p * scale;
}

double approx_match_cost(torch::Tensor a, torch::Tensor b) {
  TORCH_CHECK(a.dim() == 2 && a.size(1) == 3 && a.sizes() == b.sizes(), "approxmatch: two [n, 3] sets of one size");
  a = a.to(torch::kFloat32).contiguous();
  b = b.to(torch::kFloat32).contiguous();
  const int64_t n = a.size(0);
  const float* pa = a.data_ptr<float>();
  const float* pb = b.data_ptr<float>();
  std::vector<float> bx(n), by(n), bz(n), remain_l(n, 1.f), remain_r(n, 1.f), ratio_l(n), ratio_r(n), sum_r(n);
  for (int64_t l = 0; l < n; ++l) bx[l] = pb[3 * l], by[l] = pb[3 * l + 1], bz[l] = pb[3 * l + 2];
  const int64_t chunk = (n + kChunks - 1) / kChunks;
  std::vector<float> col_part(static_cast<size_t>(kChunks) * n);
  std::vector<double> cost_part(kChunks);

  for (int j = 7; j >= -2; --j) {
    const float level = j == -2 ? 0.f : -std::pow(4.f, static_cast<float>(j));
    // pass 1: ratioL_k = remainL_k / (1e-9 + sum_l W_kl remainR_l); column sums of W_kl ratioL_k
#pragma omp parallel for schedule(static)
    for (int c = 0; c < kChunks; ++c) {
      float* col = col_part.data() + static_cast<size_t>(c) * n;
      std::fill(col, col + n, 0.f);
      std::vector<float> w(n);
      for (int64_t k = c * chunk; k < std::min(n, (c + 1) * chunk); ++k) {
        const float x = pa[3 * k], y = pa[3 * k + 1], z = pa[3 * k + 2];
        float s = 1e-9f;
#pragma omp simd reduction(+ : s)
        for (int64_t l = 0; l < n; ++l) {
          const float dx = bx[l] - x, dy = by[l] - y, dz = bz[l] - z;
          w[l] = exp_nonpositive(level * (dx * dx + dy * dy + dz * dz));
          s += w[l] * remain_r[l];
        }
        const float r = remain_l[k] / s;
        ratio_l[k] = r;
#pragma omp simd
        for (int64_t l = 0; l < n; ++l) col[l] += w[l] * r;
      }
    }
    for (int64_t l = 0; l < n; ++l) {
      float s = 0.f;
      for (int c = 0; c < kChunks; ++c) s += col_part[static_cast<size_t>(c) * n + l];
      sum_r[l] = remain_r[l] * s;
      ratio_r[l] = std::min(remain_r[l] / (sum_r[l] + 1e-9f), 1.f) * remain_r[l];
      remain_r[l] = std::max(0.f, remain_r[l] - sum_r[l]);
    }
    // pass 2: match_kl = W_kl ratioL_k ratioR_l; cost += match_kl d_kl^(1/2); remainL_k -= sum_l match_kl
#pragma omp parallel for schedule(static)
    for (int c = 0; c < kChunks; ++c) {
      double cost = 0.0;
      for (int64_t k = c * chunk; k < std::min(n, (c + 1) * chunk); ++k) {
        const float x = pa[3 * k], y = pa[3 * k + 1], z = pa[3 * k + 2];
        float matched = 0.f, weighted = 0.f;
#pragma omp simd reduction(+ : matched, weighted)
        for (int64_t l = 0; l < n; ++l) {
          const float dx = bx[l] - x, dy = by[l] - y, dz = bz[l] - z;
          const float d = dx * dx + dy * dy + dz * dz;
          const float m = exp_nonpositive(level * d) * ratio_r[l];
          matched += m;
          weighted += m * std::sqrt(d);
        }
        cost += static_cast<double>(ratio_l[k]) * weighted;
        remain_l[k] = std::max(0.f, remain_l[k] - ratio_l[k] * matched);
      }
      cost_part[c] += cost;
    }
  }
  double total = 0.0;
  for (double c : cost_part) total += c;
  return total;
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("approx_match_cost", &approx_match_cost, "sum of match * distance of DG-Mesh's approxmatch");
}
