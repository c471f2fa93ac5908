// Bound Gaussians from their centres to the rasteriser's 2D inputs, forward and backward in one
// pass per Gaussian: the frame of its three neighbour centres, its covariance, its SH colour
// (degree 0 or 1) and the EWA projection of 3DGS. The PyTorch twin is gaussians.BoundGaussians
// (gaussian_frames, covariances, colours) followed by splat_torch.project_gaussians.
//
// The covariance R diag(tau^2, dmax^2, dmax^2) R^T of an orthonormal frame R = (n, r2, r3) is
// dmax^2 I + (tau^2 - dmax^2) n n^T: only the normal n and dmax matter, so the projected 2D
// covariance T Sigma T^T (T = J W) is dmax^2 T T^T + (tau^2 - dmax^2) (T n)(T n)^T.
#include <torch/extension.h>
#include <omp.h>
#include <algorithm>
#include <cmath>
#include <vector>

namespace {
constexpr float TAU_S = 1e-8f, DILATION = 0.3f, NORM_EPS = 1e-12f, DET_MIN = 1e-12f;
constexpr float SH_C0 = 0.28209479177387814f, SH_C1 = 0.4886025119029199f;

struct Cam {
  float W[9], t[3], centre[3], fx, fy, cx, cy, near, lim_x, lim_y;
};

Cam cam_of(const torch::Tensor& w2c, double fx, double fy, double cx, double cy, double near, int64_t width, int64_t height) {
  Cam c;
  auto a = w2c.accessor<float, 2>();
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) c.W[3 * r + k] = a[r][k];
    c.t[r] = a[r][3];
  }
  for (int k = 0; k < 3; ++k) c.centre[k] = -(c.W[k] * c.t[0] + c.W[3 + k] * c.t[1] + c.W[6 + k] * c.t[2]);
  c.fx = fx; c.fy = fy; c.cx = cx; c.cy = cy; c.near = near;
  c.lim_x = 1.3f * (width / 2.f) / (float)fx;
  c.lim_y = 1.3f * (height / 2.f) / (float)fy;
  return c;
}

inline float dot3(const float* a, const float* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline void cross3(const float* a, const float* b, float* o) {
  o[0] = a[1] * b[2] - a[2] * b[1];
  o[1] = a[2] * b[0] - a[0] * b[2];
  o[2] = a[0] * b[1] - a[1] * b[0];
}

// everything the backward pass needs of one Gaussian, recomputed from its inputs
struct Surfel {
  float e1[3], e2[3], m[3], mn, n[3];  // neighbour edges, their cross product, its norm, the normal
  float D[3], dmax;  // the farthest neighbour's offset and distance
  int kmax;
  float x[3], zc, ux, uy, tx, ty, zp;  // camera-space centre and the clamped quantities
  float T0[3], T1[3], p0, p1, A, q, a, b, c, det_raw, det;
  float u[3], ur, dir[3];  // centre minus camera centre, its norm, the view direction
};

void surfel_forward(const float* C, const int64_t* nb, int64_t i, const Cam& cam, Surfel& s) {
  const float* c = C + 3 * i;
  const float *v1 = C + 3 * nb[3 * i], *v2 = C + 3 * nb[3 * i + 1], *v3 = C + 3 * nb[3 * i + 2];
  for (int k = 0; k < 3; ++k) { s.e1[k] = v2[k] - v1[k]; s.e2[k] = v3[k] - v1[k]; }
  cross3(s.e1, s.e2, s.m);
  s.mn = std::sqrt(dot3(s.m, s.m));
  const float inv = 1.f / std::max(s.mn, NORM_EPS);
  for (int k = 0; k < 3; ++k) s.n[k] = s.m[k] * inv;
  const float* vs[3] = {v1, v2, v3};
  s.dmax = -1.f;
  for (int j = 0; j < 3; ++j) {
    float d[3] = {vs[j][0] - c[0], vs[j][1] - c[1], vs[j][2] - c[2]};
    const float L = std::sqrt(dot3(d, d));
    if (L > s.dmax) { s.dmax = L; s.kmax = j; std::copy(d, d + 3, s.D); }
  }
  for (int r = 0; r < 3; ++r) s.x[r] = cam.W[3 * r] * c[0] + cam.W[3 * r + 1] * c[1] + cam.W[3 * r + 2] * c[2] + cam.t[r];
  s.zc = std::max(s.x[2], cam.near);
  s.ux = s.x[0] / s.zc;
  s.uy = s.x[1] / s.zc;
  s.tx = std::min(cam.lim_x, std::max(-cam.lim_x, s.ux)) * s.zc;
  s.ty = std::min(cam.lim_y, std::max(-cam.lim_y, s.uy)) * s.zc;
  const float a0 = cam.fx / s.zc, b0 = -cam.fx * s.tx / (s.zc * s.zc);
  const float a1 = cam.fy / s.zc, b1 = -cam.fy * s.ty / (s.zc * s.zc);
  for (int k = 0; k < 3; ++k) {
    s.T0[k] = a0 * cam.W[k] + b0 * cam.W[6 + k];
    s.T1[k] = a1 * cam.W[3 + k] + b1 * cam.W[6 + k];
  }
  s.p0 = dot3(s.T0, s.n);
  s.p1 = dot3(s.T1, s.n);
  s.A = s.dmax * s.dmax;
  s.q = TAU_S * TAU_S - s.A;
  s.a = s.A * dot3(s.T0, s.T0) + s.q * s.p0 * s.p0 + DILATION;
  s.b = s.A * dot3(s.T0, s.T1) + s.q * s.p0 * s.p1;
  s.c = s.A * dot3(s.T1, s.T1) + s.q * s.p1 * s.p1 + DILATION;
  s.det_raw = s.a * s.c - s.b * s.b;
  s.det = std::max(s.det_raw, DET_MIN);
  s.zp = std::max(s.x[2], 1e-6f);
  for (int k = 0; k < 3; ++k) s.u[k] = c[k] - cam.centre[k];
  s.ur = std::sqrt(dot3(s.u, s.u));
  const float iu = 1.f / std::max(s.ur, NORM_EPS);
  for (int k = 0; k < 3; ++k) s.dir[k] = s.u[k] * iu;
}
}  // namespace

// centres [N,3], neighbours [N,3], sh [N,S,3] (S = 1 or 4), w2c [4,4]
// -> means2d [N,2], conics [N,3], depths [N], radii [N] (0 = behind the near plane), colours [N,3]
std::vector<torch::Tensor> surfel_project_forward(torch::Tensor centres, torch::Tensor neighbours, torch::Tensor sh,
                                                  torch::Tensor w2c, double fx, double fy, double cx, double cy, double near,
                                                  int64_t width, int64_t height, int64_t n_threads) {
  const int64_t N = centres.size(0), S = sh.size(1);
  const Cam cam = cam_of(w2c, fx, fy, cx, cy, near, width, height);
  auto means2d = torch::empty({N, 2}), conics = torch::empty({N, 3}), depths = torch::empty({N}), radii = torch::empty({N});
  auto colours = torch::empty({N, 3});
  const float *C = centres.data_ptr<float>(), *SH = sh.data_ptr<float>();
  const int64_t* nb = neighbours.data_ptr<int64_t>();
  float *m2 = means2d.data_ptr<float>(), *con = conics.data_ptr<float>(), *dep = depths.data_ptr<float>();
  float *rad = radii.data_ptr<float>(), *col = colours.data_ptr<float>();
  const float radius_sigmas = std::sqrt(2.f * std::log(255.f));
#pragma omp parallel for schedule(static) num_threads(n_threads)
  for (int64_t i = 0; i < N; ++i) {
    Surfel s;
    surfel_forward(C, nb, i, cam, s);
    con[3 * i] = s.c / s.det;
    con[3 * i + 1] = -s.b / s.det;
    con[3 * i + 2] = s.a / s.det;
    const float mid = 0.5f * (s.a + s.c);
    const float lam = mid + std::sqrt(std::max(mid * mid - s.det, 0.1f));
    rad[i] = s.x[2] > cam.near ? std::ceil(radius_sigmas * std::sqrt(lam)) : 0.f;
    m2[2 * i] = cam.fx * s.x[0] / s.zp + cam.cx;
    m2[2 * i + 1] = cam.fy * s.x[1] / s.zp + cam.cy;
    dep[i] = s.x[2];
    const float* h = SH + i * S * 3;
    for (int k = 0; k < 3; ++k) {
      float v = SH_C0 * h[k];
      if (S == 4) v += -SH_C1 * s.dir[1] * h[3 + k] + SH_C1 * s.dir[2] * h[6 + k] - SH_C1 * s.dir[0] * h[9 + k];
      col[3 * i + k] = std::max(v + 0.5f, 0.f);
    }
  }
  return {means2d, conics, depths, radii, colours};
}

// -> d centres [N,3], d sh [N,S,3]
std::vector<torch::Tensor> surfel_project_backward(torch::Tensor centres, torch::Tensor neighbours, torch::Tensor sh,
                                                   torch::Tensor w2c, double fx, double fy, double cx, double cy, double near,
                                                   int64_t width, int64_t height, torch::Tensor g_means2d,
                                                   torch::Tensor g_conics, torch::Tensor g_colours, int64_t n_threads) {
  const int64_t N = centres.size(0), S = sh.size(1);
  const Cam cam = cam_of(w2c, fx, fy, cx, cy, near, width, height);
  const float *C = centres.data_ptr<float>(), *SH = sh.data_ptr<float>();
  const float *gm = g_means2d.data_ptr<float>(), *gk = g_conics.data_ptr<float>(), *gc = g_colours.data_ptr<float>();
  const int64_t* nb = neighbours.data_ptr<int64_t>();
  auto d_sh = torch::zeros_like(sh);
  float* dsh = d_sh.data_ptr<float>();
  std::vector<float> self_grad(3 * N), nb_grad(9 * N);  // per Gaussian: its own centre, its three neighbours
#pragma omp parallel for schedule(static) num_threads(n_threads)
  for (int64_t i = 0; i < N; ++i) {
    Surfel s;
    surfel_forward(C, nb, i, cam, s);
    float g_c[3] = {0.f, 0.f, 0.f}, g_x[3] = {0.f, 0.f, 0.f};
    // colour: clamp_min(raw, 0) passes where raw >= 0
    const float* h = SH + i * S * 3;
    float* dh = dsh + i * S * 3;
    float g_dir[3] = {0.f, 0.f, 0.f};
    for (int k = 0; k < 3; ++k) {
      float v = SH_C0 * h[k];
      if (S == 4) v += -SH_C1 * s.dir[1] * h[3 + k] + SH_C1 * s.dir[2] * h[6 + k] - SH_C1 * s.dir[0] * h[9 + k];
      const float g = v + 0.5f >= 0.f ? gc[3 * i + k] : 0.f;
      dh[k] = SH_C0 * g;
      if (S == 4) {
        dh[3 + k] = -SH_C1 * s.dir[1] * g;
        dh[6 + k] = SH_C1 * s.dir[2] * g;
        dh[9 + k] = -SH_C1 * s.dir[0] * g;
        g_dir[0] += -SH_C1 * h[9 + k] * g;
        g_dir[1] += -SH_C1 * h[3 + k] * g;
        g_dir[2] += SH_C1 * h[6 + k] * g;
      }
    }
    if (s.ur > NORM_EPS) {
      const float dd = dot3(s.dir, g_dir);
      for (int k = 0; k < 3; ++k) g_c[k] += (g_dir[k] - s.dir[k] * dd) / s.ur;
    } else {
      for (int k = 0; k < 3; ++k) g_c[k] += g_dir[k] / NORM_EPS;
    }
    // means2d = (fx x0 / zp + cx, fy x1 / zp + cy), zp = clamp_min(z, 1e-6)
    g_x[0] += gm[2 * i] * cam.fx / s.zp;
    g_x[1] += gm[2 * i + 1] * cam.fy / s.zp;
    if (s.x[2] >= 1e-6f) g_x[2] += -(gm[2 * i] * cam.fx * s.x[0] + gm[2 * i + 1] * cam.fy * s.x[1]) / (s.zp * s.zp);
    // conics = (c, -b, a) / det, det = clamp_min(a c - b^2, DET_MIN)
    const float g0 = gk[3 * i], g1 = gk[3 * i + 1], g2 = gk[3 * i + 2];
    float g_a = g2 / s.det, g_b = -g1 / s.det, g_cc = g0 / s.det;
    if (s.det_raw >= DET_MIN) {
      const float g_det = -(g0 * s.c - g1 * s.b + g2 * s.a) / (s.det * s.det);
      g_a += g_det * s.c;
      g_cc += g_det * s.a;
      g_b += g_det * (-2.f * s.b);
    }
    // a = A T0.T0 + q p0^2 + 0.3, b = A T0.T1 + q p0 p1, c = A T1.T1 + q p1^2 + 0.3
    const float g_A = g_a * dot3(s.T0, s.T0) + g_b * dot3(s.T0, s.T1) + g_cc * dot3(s.T1, s.T1);
    const float g_q = g_a * s.p0 * s.p0 + g_b * s.p0 * s.p1 + g_cc * s.p1 * s.p1;
    const float g_p0 = 2.f * g_a * s.q * s.p0 + g_b * s.q * s.p1, g_p1 = g_b * s.q * s.p0 + 2.f * g_cc * s.q * s.p1;
    float g_T0[3], g_T1[3], g_n[3];
    for (int k = 0; k < 3; ++k) {
      g_T0[k] = 2.f * g_a * s.A * s.T0[k] + g_b * s.A * s.T1[k] + g_p0 * s.n[k];
      g_T1[k] = g_b * s.A * s.T0[k] + 2.f * g_cc * s.A * s.T1[k] + g_p1 * s.n[k];
      g_n[k] = g_p0 * s.T0[k] + g_p1 * s.T1[k];
    }
    const float g_dmax = 2.f * s.dmax * (g_A - g_q);
    // T0 = (fx / zc) W0 - (fx tx / zc^2) W2, T1 = (fy / zc) W1 - (fy ty / zc^2) W2
    const float z2 = s.zc * s.zc, z3 = z2 * s.zc;
    const float ga0 = dot3(g_T0, cam.W), gb0 = dot3(g_T0, cam.W + 6);
    const float ga1 = dot3(g_T1, cam.W + 3), gb1 = dot3(g_T1, cam.W + 6);
    float g_zc = ga0 * (-cam.fx / z2) + gb0 * (2.f * cam.fx * s.tx / z3) + ga1 * (-cam.fy / z2) + gb1 * (2.f * cam.fy * s.ty / z3);
    const float g_tx = gb0 * (-cam.fx / z2), g_ty = gb1 * (-cam.fy / z2);
    // tx = clamp(x0 / zc, -lim, lim) zc
    g_zc += g_tx * std::min(cam.lim_x, std::max(-cam.lim_x, s.ux)) + g_ty * std::min(cam.lim_y, std::max(-cam.lim_y, s.uy));
    if (s.ux >= -cam.lim_x && s.ux <= cam.lim_x) {
      g_x[0] += g_tx;  // d tx / d x0 = zc * (1 / zc)
      g_zc += -g_tx * s.zc * s.x[0] / z2;
    }
    if (s.uy >= -cam.lim_y && s.uy <= cam.lim_y) {
      g_x[1] += g_ty;
      g_zc += -g_ty * s.zc * s.x[1] / z2;
    }
    if (s.x[2] >= cam.near) g_x[2] += g_zc;
    for (int k = 0; k < 3; ++k) g_c[k] += cam.W[k] * g_x[0] + cam.W[3 + k] * g_x[1] + cam.W[6 + k] * g_x[2];
    // n = m / max(|m|, eps), m = e1 x e2
    float g_m[3];
    if (s.mn > NORM_EPS) {
      const float nd = dot3(s.n, g_n);
      for (int k = 0; k < 3; ++k) g_m[k] = (g_n[k] - s.n[k] * nd) / s.mn;
    } else {
      for (int k = 0; k < 3; ++k) g_m[k] = g_n[k] / NORM_EPS;
    }
    float g_e1[3], g_e2[3];
    cross3(s.e2, g_m, g_e1);
    cross3(g_m, s.e1, g_e2);
    float* gv = nb_grad.data() + 9 * i;
    for (int k = 0; k < 3; ++k) {
      gv[k] = -(g_e1[k] + g_e2[k]);
      gv[3 + k] = g_e1[k];
      gv[6 + k] = g_e2[k];
    }
    // dmax = |v_kmax - c|
    if (s.dmax > 0.f) {
      for (int k = 0; k < 3; ++k) {
        const float g = g_dmax * s.D[k] / s.dmax;
        gv[3 * s.kmax + k] += g;
        g_c[k] -= g;
      }
    }
    std::copy(g_c, g_c + 3, self_grad.data() + 3 * i);
  }
  // neighbour gradients land on other Gaussians' centres: added in index order, one thread
  auto d_centres = torch::zeros({N, 3});
  float* dc = d_centres.data_ptr<float>();
  for (int64_t i = 0; i < N; ++i) {
    for (int k = 0; k < 3; ++k) dc[3 * i + k] += self_grad[3 * i + k];
    for (int j = 0; j < 3; ++j) {
      const int64_t o = nb[3 * i + j];
      for (int k = 0; k < 3; ++k) dc[3 * o + k] += nb_grad[9 * i + 3 * j + k];
    }
  }
  return {d_centres, d_sh};
}
