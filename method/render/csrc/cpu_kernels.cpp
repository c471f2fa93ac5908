// CPU kernels for D-Prism's renderers: tile-based Gaussian compositing (forward + backward, as
// 3DGS's CUDA rasteriser, replaying each pixel back to front) and the soft silhouette of triangles.
// Projection and tile binning stay in PyTorch; these kernels take per-tile index lists.
// Each OpenMP thread accumulates gradients into its own buffer; buffers are summed at the end.
#include <torch/extension.h>
#include <omp.h>
#include <cmath>
#include <vector>
#include <algorithm>

namespace {
constexpr float ALPHA_MIN = 1.0f / 255.0f, ALPHA_MAX = 0.99f, T_MIN = 1e-4f;
constexpr float POWER_MIN = -5.55f;  // exp(-5.55) = 0.00389 < 1/255, and opacities are <= 1

inline void tile_pixel(int tile_id, int p, int tiles_x, int tile, int& px, int& py) {
  int ty = tile_id / tiles_x, tx = tile_id % tiles_x;
  px = tx * tile + p % tile;
  py = ty * tile + p / tile;
}
}  // namespace

// means2d [N,2], conics [N,3], opac [N], colours [N,C], lists [n_tiles, M] (-1 padded), bg [C]
// -> image [H,W,C], final_T [H,W], n_contrib [H,W] (int32)
std::vector<torch::Tensor> splat_forward(torch::Tensor means2d, torch::Tensor conics, torch::Tensor opac,
                                         torch::Tensor colours, torch::Tensor lists, torch::Tensor bg,
                                         int64_t H, int64_t W, int64_t tile) {
  const int C = colours.size(1), n_tiles = lists.size(0), M = lists.size(1);
  const int tiles_x = (W + tile - 1) / tile;
  auto image = torch::empty({H, W, C}, colours.options());
  auto final_T = torch::empty({H, W}, colours.options());
  auto n_contrib = torch::zeros({H, W}, torch::dtype(torch::kInt32));
  const float *m = means2d.data_ptr<float>(), *con = conics.data_ptr<float>(), *op = opac.data_ptr<float>();
  const float *col = colours.data_ptr<float>(), *b = bg.data_ptr<float>();
  const int64_t* L = lists.data_ptr<int64_t>();
  float *img = image.data_ptr<float>(), *fT = final_T.data_ptr<float>();
  int* nc = n_contrib.data_ptr<int>();
#pragma omp parallel for schedule(static, 1)  // static: a fixed tile-to-thread map keeps the gradient sums deterministic
  for (int t = 0; t < n_tiles; ++t) {
    const int64_t* list = L + (int64_t)t * M;
    std::vector<float> acc(C);
    for (int p = 0; p < tile * tile; ++p) {
      int px, py;
      tile_pixel(t, p, tiles_x, tile, px, py);
      if (px >= W || py >= H) continue;
      const float fx = px + 0.5f, fy = py + 0.5f;
      float T = 1.f;
      int last = 0;
      std::fill(acc.begin(), acc.end(), 0.f);
      for (int j = 0; j < M; ++j) {
        const int64_t g = list[j];
        if (g < 0) break;
        const float dx = fx - m[2 * g], dy = fy - m[2 * g + 1];
        const float power = -0.5f * (con[3 * g] * dx * dx + con[3 * g + 2] * dy * dy) - con[3 * g + 1] * dx * dy;
        if (power > 0.f || power < POWER_MIN) continue;  // POWER_MIN: alpha < 1/255 even at opacity 1, skip the exp
        const float alpha = std::min(ALPHA_MAX, op[g] * std::exp(power));
        if (alpha < ALPHA_MIN) continue;
        const float test_T = T * (1.f - alpha);
        if (test_T < T_MIN) break;
        for (int c = 0; c < C; ++c) acc[c] += col[g * C + c] * alpha * T;
        T = test_T;
        last = j + 1;
      }
      const int64_t pix = (int64_t)py * W + px;
      for (int c = 0; c < C; ++c) img[pix * C + c] = acc[c] + T * b[c];
      fT[pix] = T;
      nc[pix] = last;
    }
  }
  return {image, final_T, n_contrib};
}

// grad_image [H,W,C], grad_alpha [H,W] (alpha = 1 - final_T) -> d means2d, d conics, d opac, d colours
std::vector<torch::Tensor> splat_backward(torch::Tensor means2d, torch::Tensor conics, torch::Tensor opac,
                                          torch::Tensor colours, torch::Tensor lists, torch::Tensor bg,
                                          torch::Tensor final_T, torch::Tensor n_contrib, torch::Tensor grad_image,
                                          torch::Tensor grad_alpha, int64_t H, int64_t W, int64_t tile) {
  const int N = means2d.size(0), C = colours.size(1), n_tiles = lists.size(0), M = lists.size(1);
  const int tiles_x = (W + tile - 1) / tile;
  const int n_threads = omp_get_max_threads();
  std::vector<std::vector<float>> gm(n_threads, std::vector<float>(2 * N)), gc(n_threads, std::vector<float>(3 * N)),
      go(n_threads, std::vector<float>(N)), gcol(n_threads, std::vector<float>((size_t)N * C));
  const float *m = means2d.data_ptr<float>(), *con = conics.data_ptr<float>(), *op = opac.data_ptr<float>();
  const float *col = colours.data_ptr<float>(), *b = bg.data_ptr<float>(), *fT = final_T.data_ptr<float>();
  const float *gI = grad_image.data_ptr<float>(), *gA = grad_alpha.data_ptr<float>();
  const int64_t* L = lists.data_ptr<int64_t>();
  const int* nc = n_contrib.data_ptr<int>();
#pragma omp parallel for schedule(static, 1)  // static: a fixed tile-to-thread map keeps the gradient sums deterministic
  for (int t = 0; t < n_tiles; ++t) {
    const int tid = omp_get_thread_num();
    float *dm = gm[tid].data(), *dcon = gc[tid].data(), *dop = go[tid].data(), *dcol = gcol[tid].data();
    const int64_t* list = L + (int64_t)t * M;
    std::vector<float> accum(C), last_col(C), dpix(C);
    for (int p = 0; p < tile * tile; ++p) {
      int px, py;
      tile_pixel(t, p, tiles_x, tile, px, py);
      if (px >= W || py >= H) continue;
      const int64_t pix = (int64_t)py * W + px;
      const float fx = px + 0.5f, fy = py + 0.5f, T_final = fT[pix];
      float T = T_final, last_alpha = 0.f, bg_dot = 0.f;
      for (int c = 0; c < C; ++c) {
        dpix[c] = gI[pix * C + c];
        bg_dot += b[c] * dpix[c];
        accum[c] = 0.f;
        last_col[c] = 0.f;
      }
      const float dA = gA[pix];
      for (int j = nc[pix] - 1; j >= 0; --j) {
        const int64_t g = list[j];
        const float dx = fx - m[2 * g], dy = fy - m[2 * g + 1];
        const float ca = con[3 * g], cb = con[3 * g + 1], cc = con[3 * g + 2];
        const float power = -0.5f * (ca * dx * dx + cc * dy * dy) - cb * dx * dy;
        if (power > 0.f || power < POWER_MIN) continue;
        const float G = std::exp(power), raw = op[g] * G;
        const float alpha = std::min(ALPHA_MAX, raw);
        if (alpha < ALPHA_MIN) continue;
        T = T / (1.f - alpha);
        float dL_dalpha = 0.f;
        for (int c = 0; c < C; ++c) {
          // colour seen behind this Gaussian, composited from the ones after it
          accum[c] = last_alpha * last_col[c] + (1.f - last_alpha) * accum[c];
          last_col[c] = col[g * C + c];
          dL_dalpha += (col[g * C + c] - accum[c]) * dpix[c];
          dcol[g * C + c] += alpha * T * dpix[c];
        }
        dL_dalpha *= T;
        last_alpha = alpha;
        dL_dalpha += (-T_final / (1.f - alpha)) * bg_dot + (T_final / (1.f - alpha)) * dA;
        if (raw > ALPHA_MAX) continue;  // clamped: no gradient to opacity or shape
        dop[g] += G * dL_dalpha;
        const float dL_dG = op[g] * dL_dalpha;
        const float dG_dpower = G * dL_dG;
        // power = -0.5 (a dx^2 + c dy^2) - b dx dy ; dx = px - mean_x
        dm[2 * g] += dG_dpower * (ca * dx + cb * dy);
        dm[2 * g + 1] += dG_dpower * (cc * dy + cb * dx);
        dcon[3 * g] += dG_dpower * (-0.5f * dx * dx);
        dcon[3 * g + 1] += dG_dpower * (-dx * dy);
        dcon[3 * g + 2] += dG_dpower * (-0.5f * dy * dy);
      }
    }
  }
  auto d_means = torch::zeros({N, 2}), d_con = torch::zeros({N, 3}), d_op = torch::zeros({N}), d_col = torch::zeros({N, C});
  float *a = d_means.data_ptr<float>(), *bc = d_con.data_ptr<float>(), *o = d_op.data_ptr<float>(), *cl = d_col.data_ptr<float>();
  for (int tid = 0; tid < n_threads; ++tid) {
    for (int i = 0; i < 2 * N; ++i) a[i] += gm[tid][i];
    for (int i = 0; i < 3 * N; ++i) bc[i] += gc[tid][i];
    for (int i = 0; i < N; ++i) o[i] += go[tid][i];
    for (int64_t i = 0; i < (int64_t)N * C; ++i) cl[i] += gcol[tid][i];
  }
  return {d_means, d_con, d_op, d_col};
}

namespace {
// signed distance from (x, y) to triangle tri[6]; grads of the (outside) distance wrt the 6 coords
inline float tri_distance(const float* tri, float x, float y, float* grad, bool& inside) {
  float best = 1e30f;
  int best_e = 0;
  float best_t = 0.f, best_nx = 0.f, best_ny = 0.f;
  float cr[3];
  for (int e = 0; e < 3; ++e) {
    const float ax = tri[2 * e], ay = tri[2 * e + 1];
    const float bx = tri[2 * ((e + 1) % 3)], by = tri[2 * ((e + 1) % 3) + 1];
    const float abx = bx - ax, aby = by - ay;
    const float len2 = std::max(abx * abx + aby * aby, 1e-12f);
    float t = ((x - ax) * abx + (y - ay) * aby) / len2;
    t = std::min(1.f, std::max(0.f, t));
    const float qx = ax + t * abx - x, qy = ay + t * aby - y;
    const float d = std::sqrt(qx * qx + qy * qy + 1e-12f);
    if (d < best) { best = d; best_e = e; best_t = t; best_nx = qx / d; best_ny = qy / d; }
    cr[e] = abx * (y - ay) - aby * (x - ax);
  }
  inside = (cr[0] >= 0 && cr[1] >= 0 && cr[2] >= 0) || (cr[0] <= 0 && cr[1] <= 0 && cr[2] <= 0);
  for (int i = 0; i < 6; ++i) grad[i] = 0.f;
  const int a = best_e, bb = (best_e + 1) % 3;
  grad[2 * a] = (1.f - best_t) * best_nx;
  grad[2 * a + 1] = (1.f - best_t) * best_ny;
  grad[2 * bb] += best_t * best_nx;
  grad[2 * bb + 1] += best_t * best_ny;
  return inside ? -best : best;
}
}  // namespace

// Per pixel and primitive g: d_g = min over g's faces of the signed distance, a_g = exp(-max(d_g,0)/sigma) alpha_g,
// mask = 1 - prod_g (1 - a_g). tri [F,3,2] pixels, group [F] (primitive of each face), alpha [G],
// lists [n_tiles, M] -> mask [H,W]
namespace {
// nearest face of each primitive at one pixel; returns the primitives seen in `seen`
inline void nearest_per_group(const float* tr, const int64_t* grp, const int64_t* list, int M, float x, float y,
                              std::vector<float>& dmin, std::vector<int64_t>& arg, std::vector<int>& seen) {
  float grad[6];
  bool inside;
  seen.clear();
  for (int j = 0; j < M && list[j] >= 0; ++j) {
    const int64_t f = list[j];
    const int64_t g = grp[f];
    if (arg[g] >= 0) {
      // exact skip: inside already (a = alpha, no distance gradient), or the face's box is no
      // nearer than the best face so far
      if (dmin[g] <= 0.f) continue;
      const float* t6 = tr + 6 * f;
      const float bx = std::max({std::min({t6[0], t6[2], t6[4]}) - x, 0.f, x - std::max({t6[0], t6[2], t6[4]})});
      const float by = std::max({std::min({t6[1], t6[3], t6[5]}) - y, 0.f, y - std::max({t6[1], t6[3], t6[5]})});
      if (bx * bx + by * by >= dmin[g] * dmin[g]) continue;
    }
    const float d = tri_distance(tr + 6 * f, x, y, grad, inside);
    if (arg[g] < 0) { seen.push_back((int)g); dmin[g] = d; arg[g] = f; }
    else if (d < dmin[g]) { dmin[g] = d; arg[g] = f; }
  }
}
}  // namespace

torch::Tensor silhouette_forward(torch::Tensor tri, torch::Tensor group, torch::Tensor alpha, torch::Tensor lists,
                                 double sigma, int64_t H, int64_t W, int64_t tile) {
  const int n_tiles = lists.size(0), M = lists.size(1), tiles_x = (W + tile - 1) / tile, G = alpha.size(0);
  auto mask = torch::zeros({H, W});
  const float *tr = tri.data_ptr<float>(), *al = alpha.data_ptr<float>();
  const int64_t *L = lists.data_ptr<int64_t>(), *grp = group.data_ptr<int64_t>();
  float* out = mask.data_ptr<float>();
  const float inv_sigma = 1.f / (float)sigma;
#pragma omp parallel for schedule(static, 1)  // static: a fixed tile-to-thread map keeps the gradient sums deterministic
  for (int t = 0; t < n_tiles; ++t) {
    const int64_t* list = L + (int64_t)t * M;
    std::vector<float> dmin(G);
    std::vector<int64_t> arg(G, -1);
    std::vector<int> seen;
    for (int p = 0; p < tile * tile; ++p) {
      int px, py;
      tile_pixel(t, p, tiles_x, tile, px, py);
      if (px >= W || py >= H) continue;
      nearest_per_group(tr, grp, list, M, px + 0.5f, py + 0.5f, dmin, arg, seen);
      float keep = 1.f;
      for (int g : seen) {
        keep *= 1.f - std::min(1.f - 1e-6f, std::exp(-std::max(dmin[g], 0.f) * inv_sigma) * al[g]);
        arg[g] = -1;
      }
      out[(int64_t)py * W + px] = 1.f - keep;
    }
  }
  return mask;
}

std::vector<torch::Tensor> silhouette_backward(torch::Tensor tri, torch::Tensor group, torch::Tensor alpha,
                                               torch::Tensor lists, double sigma, torch::Tensor mask,
                                               torch::Tensor grad_mask, int64_t H, int64_t W, int64_t tile) {
  const int F = tri.size(0), n_tiles = lists.size(0), M = lists.size(1), tiles_x = (W + tile - 1) / tile, G = alpha.size(0);
  const int n_threads = omp_get_max_threads();
  std::vector<std::vector<float>> gt(n_threads, std::vector<float>(6 * F)), ga(n_threads, std::vector<float>(G));
  const float *tr = tri.data_ptr<float>(), *al = alpha.data_ptr<float>(), *mk = mask.data_ptr<float>(), *gm = grad_mask.data_ptr<float>();
  const int64_t *L = lists.data_ptr<int64_t>(), *grp = group.data_ptr<int64_t>();
  const float inv_sigma = 1.f / (float)sigma;
#pragma omp parallel for schedule(static, 1)  // static: a fixed tile-to-thread map keeps the gradient sums deterministic
  for (int t = 0; t < n_tiles; ++t) {
    const int tid = omp_get_thread_num();
    float *dtri = gt[tid].data(), *dal = ga[tid].data();
    const int64_t* list = L + (int64_t)t * M;
    std::vector<float> dmin(G);
    std::vector<int64_t> arg(G, -1);
    std::vector<int> seen;
    float grad[6];
    bool inside;
    for (int p = 0; p < tile * tile; ++p) {
      int px, py;
      tile_pixel(t, p, tiles_x, tile, px, py);
      if (px >= W || py >= H) continue;
      const int64_t pix = (int64_t)py * W + px;
      const float g_out = gm[pix], keep = 1.f - mk[pix];
      nearest_per_group(tr, grp, list, M, px + 0.5f, py + 0.5f, dmin, arg, seen);
      for (int g : seen) {
        const int64_t f = arg[g];
        arg[g] = -1;
        if (g_out == 0.f) continue;
        const float d = dmin[g];
        const float e = std::exp(-std::max(d, 0.f) * inv_sigma);
        const float raw = e * al[g];
        if (raw >= 1.f - 1e-6f) continue;  // clamped: no gradient
        const float dL_da = g_out * keep / (1.f - raw);  // d mask / d a_g = prod_{k != g} (1 - a_k)
        dal[g] += dL_da * e;
        if (d > 0.f) {
          tri_distance(tr + 6 * f, px + 0.5f, py + 0.5f, grad, inside);
          const float dL_dd = dL_da * (-raw * inv_sigma);
          for (int i = 0; i < 6; ++i) dtri[6 * f + i] += dL_dd * grad[i];
        }
      }
    }
  }
  auto d_tri = torch::zeros({F, 3, 2}), d_alpha = torch::zeros({G});
  float *a = d_tri.data_ptr<float>(), *bb = d_alpha.data_ptr<float>();
  for (int tid = 0; tid < n_threads; ++tid) {
    for (int i = 0; i < 6 * F; ++i) a[i] += gt[tid][i];
    for (int i = 0; i < G; ++i) bb[i] += ga[tid][i];
  }
  return {d_tri, d_alpha};
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("splat_forward", &splat_forward);
  m.def("splat_backward", &splat_backward);
  m.def("silhouette_forward", &silhouette_forward);
  m.def("silhouette_backward", &silhouette_backward);
}
