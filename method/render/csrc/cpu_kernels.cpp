// CPU kernels for D-Prism's renderers: tile-based Gaussian compositing (forward + backward, as
// 3DGS's CUDA rasteriser, replaying each pixel back to front) and the soft silhouette of triangles.
//
// Work is cut into tiles, and OpenMP threads take tiles as they come free (dynamic schedule: the
// object covers some tiles and not others). Gradients are accumulated per tile, into a buffer
// indexed by the tile's own list, and the buffers are added up in tile order afterwards, so the
// sums do not depend on which thread ran which tile: the same inputs give the same bits at any
// thread count. `view_forward` / `view_backward` run both renderers of one training view, their
// tile binning included, in one parallel region: a single call per view and direction.
#include <torch/extension.h>
#include <omp.h>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <tuple>
#include <vector>

namespace {
constexpr float ALPHA_MIN = 1.0f / 255.0f, ALPHA_MAX = 0.99f, T_MIN = 1e-4f;
constexpr float POWER_MIN = -5.55f;  // exp(-5.55) = 0.00389 < 1/255, and opacities are <= 1

inline void tile_pixel(int tile_id, int p, int tiles_x, int tile, int& px, int& py) {
  int ty = tile_id / tiles_x, tx = tile_id % tiles_x;
  px = tx * tile + p % tile;
  py = ty * tile + p / tile;
}

inline int list_length(const int64_t* list, int M) {
  int n = 0;
  while (n < M && list[n] >= 0) ++n;
  return n;
}

// ---------------------------------------------------------------------------------------------
// Gaussian splatting, one tile
struct Splat {
  const float *m, *con, *op, *col, *b;
  int C;
};

void splat_tile_forward(const Splat& s, const int64_t* list, int M, int t, int tiles_x, int tile, int H, int W,
                        float* img, float* fT, int* nc) {
  std::vector<float> acc(s.C);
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
      const float dx = fx - s.m[2 * g], dy = fy - s.m[2 * g + 1];
      const float power = -0.5f * (s.con[3 * g] * dx * dx + s.con[3 * g + 2] * dy * dy) - s.con[3 * g + 1] * dx * dy;
      if (power > 0.f || power < POWER_MIN) continue;  // POWER_MIN: alpha < 1/255 even at opacity 1, skip the exp
      const float alpha = std::min(ALPHA_MAX, s.op[g] * std::exp(power));
      if (alpha < ALPHA_MIN) continue;
      const float test_T = T * (1.f - alpha);
      if (test_T < T_MIN) break;
      for (int c = 0; c < s.C; ++c) acc[c] += s.col[g * s.C + c] * alpha * T;
      T = test_T;
      last = j + 1;
    }
    const int64_t pix = (int64_t)py * W + px;
    for (int c = 0; c < s.C; ++c) img[pix * s.C + c] = acc[c] + T * s.b[c];
    fT[pix] = T;
    nc[pix] = last;
  }
}

// per list position j of the tile: d means (2), d conics (3), d opacity (1), d colours (C)
void splat_tile_backward(const Splat& s, const int64_t* list, int t, int tiles_x, int tile, int H, int W,
                         const float* fT, const int* nc, const float* gI, const float* gA, float* buf) {
  const int C = s.C, stride = 6 + C;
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
      bg_dot += s.b[c] * dpix[c];
      accum[c] = 0.f;
      last_col[c] = 0.f;
    }
    const float dA = gA[pix];
    for (int j = nc[pix] - 1; j >= 0; --j) {
      const int64_t g = list[j];
      const float dx = fx - s.m[2 * g], dy = fy - s.m[2 * g + 1];
      const float ca = s.con[3 * g], cb = s.con[3 * g + 1], cc = s.con[3 * g + 2];
      const float power = -0.5f * (ca * dx * dx + cc * dy * dy) - cb * dx * dy;
      if (power > 0.f || power < POWER_MIN) continue;
      const float G = std::exp(power), raw = s.op[g] * G;
      const float alpha = std::min(ALPHA_MAX, raw);
      if (alpha < ALPHA_MIN) continue;
      T = T / (1.f - alpha);
      float* d = buf + (int64_t)j * stride;
      float dL_dalpha = 0.f;
      for (int c = 0; c < C; ++c) {
        // colour seen behind this Gaussian, composited from the ones after it
        accum[c] = last_alpha * last_col[c] + (1.f - last_alpha) * accum[c];
        last_col[c] = s.col[g * C + c];
        dL_dalpha += (s.col[g * C + c] - accum[c]) * dpix[c];
        d[6 + c] += alpha * T * dpix[c];
      }
      dL_dalpha *= T;
      last_alpha = alpha;
      dL_dalpha += (-T_final / (1.f - alpha)) * bg_dot + (T_final / (1.f - alpha)) * dA;
      if (raw > ALPHA_MAX) continue;  // clamped: no gradient to opacity or shape
      d[5] += G * dL_dalpha;
      const float dG_dpower = G * s.op[g] * dL_dalpha;
      // power = -0.5 (a dx^2 + c dy^2) - b dx dy ; dx = px - mean_x
      d[0] += dG_dpower * (ca * dx + cb * dy);
      d[1] += dG_dpower * (cc * dy + cb * dx);
      d[2] += dG_dpower * (-0.5f * dx * dx);
      d[3] += dG_dpower * (-dx * dy);
      d[4] += dG_dpower * (-0.5f * dy * dy);
    }
  }
}

// the per-tile buffers added into the per-Gaussian gradients, tile after tile
std::vector<torch::Tensor> splat_reduce(const int64_t* L, int n_tiles, int M, const std::vector<std::vector<float>>& bufs,
                                        int N, int C) {
  auto d_means = torch::zeros({N, 2}), d_con = torch::zeros({N, 3}), d_op = torch::zeros({N}), d_col = torch::zeros({N, C});
  float *a = d_means.data_ptr<float>(), *bc = d_con.data_ptr<float>(), *o = d_op.data_ptr<float>(), *cl = d_col.data_ptr<float>();
  const int stride = 6 + C;
  for (int t = 0; t < n_tiles; ++t) {
    const int64_t* list = L + (int64_t)t * M;
    const float* buf = bufs[t].data();
    for (int j = 0; j < (int)bufs[t].size() / stride; ++j) {
      const int64_t g = list[j];
      const float* d = buf + (int64_t)j * stride;
      a[2 * g] += d[0];
      a[2 * g + 1] += d[1];
      bc[3 * g] += d[2];
      bc[3 * g + 1] += d[3];
      bc[3 * g + 2] += d[4];
      o[g] += d[5];
      for (int c = 0; c < C; ++c) cl[g * C + c] += d[6 + c];
    }
  }
  return {d_means, d_con, d_op, d_col};
}

// ---------------------------------------------------------------------------------------------
// soft silhouette, one tile

// distance from (x, y) to edge e (v_e, v_e+1) of triangle tri[6], with the nearest point's
// parameter t along the edge and its offset (qx, qy) from (x, y)
inline float edge_nearest(const float* tri, int e, float x, float y, float& t, float& qx, float& qy) {
  const float ax = tri[2 * e], ay = tri[2 * e + 1];
  const float bx = tri[2 * ((e + 1) % 3)], by = tri[2 * ((e + 1) % 3) + 1];
  const float abx = bx - ax, aby = by - ay;
  const float len2 = std::max(abx * abx + aby * aby, 1e-12f);
  t = ((x - ax) * abx + (y - ay) * aby) / len2;
  t = std::min(1.f, std::max(0.f, t));
  qx = ax + t * abx - x;
  qy = ay + t * aby - y;
  return std::sqrt(qx * qx + qy * qy + 1e-12f);
}

inline float edge_distance(const float* tri, int e, float x, float y) {
  float t, qx, qy;
  return edge_nearest(tri, e, x, y, t, qx, qy);
}

inline bool inside_triangle(const float* tri, float x, float y) {
  float cr[3];
  for (int e = 0; e < 3; ++e) {
    const float ax = tri[2 * e], ay = tri[2 * e + 1];
    const float abx = tri[2 * ((e + 1) % 3)] - ax, aby = tri[2 * ((e + 1) % 3) + 1] - ay;
    cr[e] = abx * (y - ay) - aby * (x - ax);
  }
  return (cr[0] >= 0 && cr[1] >= 0 && cr[2] >= 0) || (cr[0] <= 0 && cr[1] <= 0 && cr[2] <= 0);
}

// signed distance from (x, y) to triangle tri[6]; grads of the (outside) distance wrt the 6 coords
inline float tri_distance(const float* tri, float x, float y, float* grad, bool& inside) {
  float best = 1e30f;
  int best_e = 0;
  float best_t = 0.f, best_nx = 0.f, best_ny = 0.f;
  for (int e = 0; e < 3; ++e) {
    float t, qx, qy;
    const float d = edge_nearest(tri, e, x, y, t, qx, qy);
    if (d < best) { best = d; best_e = e; best_t = t; best_nx = qx / d; best_ny = qy / d; }
  }
  inside = inside_triangle(tri, x, y);
  if (grad != nullptr) {
    for (int i = 0; i < 6; ++i) grad[i] = 0.f;
    const int a = best_e, bb = (best_e + 1) % 3;
    grad[2 * a] = (1.f - best_t) * best_nx;
    grad[2 * a + 1] = (1.f - best_t) * best_ny;
    grad[2 * bb] += best_t * best_nx;
    grad[2 * bb + 1] += best_t * best_ny;
  }
  return inside ? -best : best;
}

inline float box_distance2(const float* t6, float x, float y) {
  const float bx = std::max({std::min({t6[0], t6[2], t6[4]}) - x, 0.f, x - std::max({t6[0], t6[2], t6[4]})});
  const float by = std::max({std::min({t6[1], t6[3], t6[5]}) - y, 0.f, y - std::max({t6[1], t6[3], t6[5]})});
  return bx * bx + by * by;
}

struct Silhouette {
  const float *tri, *alpha;
  const int64_t* group;
  std::vector<uint8_t> edges;  // per face, bit e: edge (v_e, v_e+1) may bound its primitive's silhouette (outline_edges)
  int G;
  float inv_sigma;
};

// A tile's faces grouped by primitive (one segment each; within one, by the distance of the
// face's box from the tile's centre, which fixes the order the outline edges are collected in).
struct Segment {
  int64_t group;
  int start, end;
};

void order_faces(const Silhouette& s, int64_t* list, int n, int t, int tiles_x, int tile, std::vector<Segment>& segments) {
  const float cx = (t % tiles_x + 0.5f) * tile, cy = (t / tiles_x + 0.5f) * tile;
  std::vector<std::pair<std::pair<int64_t, float>, int64_t>> keyed(n);
  for (int j = 0; j < n; ++j)
    keyed[j] = {{s.group[list[j]], std::sqrt(box_distance2(s.tri + 6 * list[j], cx, cy))}, list[j]};
  std::sort(keyed.begin(), keyed.end());
  segments.clear();
  for (int j = 0; j < n; ++j) {
    list[j] = keyed[j].second;
    if (segments.empty() || segments.back().group != keyed[j].first.first) segments.push_back({keyed[j].first.first, j, j});
    segments.back().end = j + 1;
  }
}

// Per pixel and primitive g: d_g = min over g's faces of the signed distance, a_g = exp(-max(d_g,0)/sigma) alpha_g,
// mask = 1 - prod_g (1 - a_g). Each pixel's nearest face per primitive (its list position) and
// distance are kept for the backward pass: rec_j / rec_d [H W, G], n_seen [H W].
// Per primitive, the pixels inside one of its faces are found by rasterising the faces over the
// tile (there d_g <= 0, a_g = alpha_g and no distance gradient: the record keeps d = 0); outside
// them the nearest point of the faces' union lies on an edge that bounds the union, so only the
// marked edges are searched, nearest to the tile's centre first, stopping where no later edge can
// be nearer. Outside pixels get the same distance as a search of every listed face's every edge
// wherever that distance is within the lists' margin (a_g >= 1e-4); beyond it both searches may
// miss the union's nearest face, which is what the tile lists' truncation already allows.
struct Edge {
  float key;  // distance of the edge's box from the tile's centre
  int j, e;  // the face's list position, the edge
};

void silhouette_tile_forward(const Silhouette& s, int64_t* list, int M, int t, int tiles_x, int tile, int H, int W,
                             float* out, int* rec_j, float* rec_d, int* n_seen) {
  std::vector<Segment> segments;
  order_faces(s, list, list_length(list, M), t, tiles_x, tile, segments);
  const int x0 = (t % tiles_x) * tile, y0 = (t / tiles_x) * tile;
  const float cx = x0 + 0.5f * tile, cy = y0 + 0.5f * tile;
  const float R = 0.5f * std::sqrt(2.f) * tile * (1.f + 1e-6f);
  const int P = tile * tile;
  std::vector<float> keep(P, 1.f);
  std::vector<int> count(P, 0);
  std::vector<uint8_t> inside(P);
  std::vector<Edge> edges;
  for (const Segment& seg : segments) {
    std::fill(inside.begin(), inside.end(), 0);
    edges.clear();
    for (int j = seg.start; j < seg.end; ++j) {
      const float* t6 = s.tri + 6 * list[j];
      const float lx = std::min({t6[0], t6[2], t6[4]}), hx = std::max({t6[0], t6[2], t6[4]});
      const float ly = std::min({t6[1], t6[3], t6[5]}), hy = std::max({t6[1], t6[3], t6[5]});
      const int px0 = std::max(x0, (int)std::ceil(lx - 0.5f)), px1 = std::min({x0 + tile - 1, (int)W - 1, (int)std::floor(hx - 0.5f)});
      const int py0 = std::max(y0, (int)std::ceil(ly - 0.5f)), py1 = std::min({y0 + tile - 1, (int)H - 1, (int)std::floor(hy - 0.5f)});
      for (int py = py0; py <= py1; ++py)
        for (int px = px0; px <= px1; ++px)
          if (inside_triangle(t6, px + 0.5f, py + 0.5f)) inside[(py - y0) * tile + (px - x0)] = 1;
      const uint8_t marks = s.edges[list[j]];
      for (int e = 0; e < 3; ++e) {
        if (!(marks >> e & 1)) continue;
        const float ax = t6[2 * e], ay = t6[2 * e + 1], bx = t6[2 * ((e + 1) % 3)], by = t6[2 * ((e + 1) % 3) + 1];
        const float dx = std::max({std::min(ax, bx) - cx, 0.f, cx - std::max(ax, bx)});
        const float dy = std::max({std::min(ay, by) - cy, 0.f, cy - std::max(ay, by)});
        edges.push_back({std::sqrt(dx * dx + dy * dy), j, e});
      }
    }
    std::sort(edges.begin(), edges.end(), [](const Edge& a, const Edge& b) { return a.key < b.key || (a.key == b.key && (a.j < b.j || (a.j == b.j && a.e < b.e))); });
    const float al = s.alpha[seg.group];
    for (int p = 0; p < P; ++p) {
      const int px = x0 + p % tile, py = y0 + p / tile;
      if (px >= W || py >= H) continue;
      float best;
      int arg = seg.start;
      if (inside[p]) {
        best = 0.f;
      } else {
        const float x = px + 0.5f, y = py + 0.5f;
        best = 1e30f;
        for (const Edge& ed : edges) {
          if (ed.key - R >= best) break;
          const float d = edge_distance(s.tri + 6 * list[ed.j], ed.e, x, y);
          if (d < best) { best = d; arg = ed.j; }
        }
      }
      keep[p] *= 1.f - std::min(1.f - 1e-6f, std::exp(-std::max(best, 0.f) * s.inv_sigma) * al);
      const int64_t pix = (int64_t)py * W + px;
      rec_j[pix * s.G + count[p]] = arg;
      rec_d[pix * s.G + count[p]] = best;
      ++count[p];
    }
  }
  for (int p = 0; p < P; ++p) {
    const int px = x0 + p % tile, py = y0 + p / tile;
    if (px >= W || py >= H) continue;
    const int64_t pix = (int64_t)py * W + px;
    n_seen[pix] = count[p];
    out[pix] = 1.f - keep[p];
  }
}

// buf: 6 floats per list position of the tile (d tri), then G floats (d alpha)
void silhouette_tile_backward(const Silhouette& s, const int64_t* list, int M, int t, int tiles_x, int tile, int H, int W,
                              const float* mask, const float* gm, const int* rec_j, const float* rec_d, const int* n_seen,
                              float* buf) {
  float* dal = buf + 6 * (int64_t)M;
  float grad[6];
  bool inside;
  for (int p = 0; p < tile * tile; ++p) {
    int px, py;
    tile_pixel(t, p, tiles_x, tile, px, py);
    if (px >= W || py >= H) continue;
    const int64_t pix = (int64_t)py * W + px;
    const float g_out = gm[pix], keep = 1.f - mask[pix];
    if (g_out == 0.f) continue;
    for (int k = 0; k < n_seen[pix]; ++k) {
      const int j = rec_j[pix * s.G + k];
      const int64_t f = list[j], g = s.group[f];
      const float d = rec_d[pix * s.G + k];
      const float e = std::exp(-std::max(d, 0.f) * s.inv_sigma);
      const float raw = e * s.alpha[g];
      if (raw >= 1.f - 1e-6f) continue;  // clamped: no gradient
      const float dL_da = g_out * keep / (1.f - raw);  // d mask / d a_g = prod_{k != g} (1 - a_k)
      dal[g] += dL_da * e;
      if (d > 0.f) {
        tri_distance(s.tri + 6 * f, px + 0.5f, py + 0.5f, grad, inside);
        const float dL_dd = dL_da * (-raw * s.inv_sigma);
        for (int i = 0; i < 6; ++i) buf[6 * (int64_t)j + i] += dL_dd * grad[i];
      }
    }
  }
}

std::vector<torch::Tensor> silhouette_reduce(const int64_t* L, int n_tiles, int M, const std::vector<std::vector<float>>& bufs,
                                             int F, int G) {
  auto d_tri = torch::zeros({F, 3, 2}), d_alpha = torch::zeros({G});
  float *a = d_tri.data_ptr<float>(), *o = d_alpha.data_ptr<float>();
  for (int t = 0; t < n_tiles; ++t) {
    if (bufs[t].empty()) continue;
    const int64_t* list = L + (int64_t)t * M;
    const float* buf = bufs[t].data();
    for (int j = 0; j < M && list[j] >= 0; ++j)
      for (int i = 0; i < 6; ++i) a[6 * list[j] + i] += buf[6 * j + i];
    for (int g = 0; g < G; ++g) o[g] += buf[6 * (int64_t)M + g];
  }
  return {d_tri, d_alpha};
}

// ---------------------------------------------------------------------------------------------
// tile binning (the same lists as splat_torch.tile_lists and silhouette_torch.face_tile_lists)
inline int floor_clamp(float v, int tile, int lo, int hi) {
  return std::min(hi, std::max(lo, (int)std::floor(v / tile)));
}

torch::Tensor pad_lists(const std::vector<std::vector<int64_t>>& lists) {
  size_t M = 1;
  for (const auto& l : lists) M = std::max(M, l.size());
  auto out = torch::full({(int64_t)lists.size(), (int64_t)M}, -1, torch::dtype(torch::kInt64));
  int64_t* o = out.data_ptr<int64_t>();
  for (size_t t = 0; t < lists.size(); ++t) std::copy(lists[t].begin(), lists[t].end(), o + t * M);
  return out;
}

// Gaussians by depth (stable), each in every tile its footprint box (radius in pixels) touches
torch::Tensor gaussian_tile_lists(const float* m, const float* radii, const float* depths, int N, int tiles_x, int tiles_y, int tile) {
  std::vector<int64_t> order(N);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return depths[a] < depths[b]; });
  std::vector<std::vector<int64_t>> lists(tiles_x * tiles_y);
  for (int64_t g : order) {
    const float r = radii[g];
    if (!(r > 0.f)) continue;
    const int x0 = floor_clamp(m[2 * g] - r, tile, 0, tiles_x), x1 = floor_clamp(m[2 * g] + r, tile, -1, tiles_x - 1);
    const int y0 = floor_clamp(m[2 * g + 1] - r, tile, 0, tiles_y), y1 = floor_clamp(m[2 * g + 1] + r, tile, -1, tiles_y - 1);
    for (int ty = y0; ty <= y1; ++ty)
      for (int tx = x0; tx <= x1; ++tx) lists[ty * tiles_x + tx].push_back(g);
  }
  return pad_lists(lists);
}

// faces in ascending order, each in every tile its box grown by `grow` pixels touches
torch::Tensor face_tile_lists(const float* tri, int F, int tiles_x, int tiles_y, int tile, float grow) {
  std::vector<std::vector<int64_t>> lists(tiles_x * tiles_y);
  for (int64_t f = 0; f < F; ++f) {
    const float* t6 = tri + 6 * f;
    const float lx = std::min({t6[0], t6[2], t6[4]}) - grow, hx = std::max({t6[0], t6[2], t6[4]}) + grow;
    const float ly = std::min({t6[1], t6[3], t6[5]}) - grow, hy = std::max({t6[1], t6[3], t6[5]}) + grow;
    const int x0 = floor_clamp(lx, tile, 0, tiles_x), x1 = floor_clamp(hx, tile, -1, tiles_x - 1);
    const int y0 = floor_clamp(ly, tile, 0, tiles_y), y1 = floor_clamp(hy, tile, -1, tiles_y - 1);
    for (int ty = y0; ty <= y1; ++ty)
      for (int tx = x0; tx <= x1; ++tx) lists[ty * tiles_x + tx].push_back(f);
  }
  return pad_lists(lists);
}

Splat splat_of(const torch::Tensor& means2d, const torch::Tensor& conics, const torch::Tensor& opac,
               const torch::Tensor& colours, const torch::Tensor& bg) {
  return {means2d.data_ptr<float>(), conics.data_ptr<float>(), opac.data_ptr<float>(), colours.data_ptr<float>(),
          bg.data_ptr<float>(), (int)colours.size(1)};
}

// Which edges can bound the silhouette of a set of projected triangles: an edge that two faces of
// one primitive share (as (a, b) and (b, a)) with the same nonzero 2D winding has one face on each
// side, so it lies inside their union and no outside point is nearest to it. Every other edge is
// kept (unshared, shared by faces folded onto one side, degenerate faces). For the front half of a
// closed mesh, the kept edges are those it shares with the faces turned away.
std::vector<uint8_t> outline_edges(const float* tri, const int64_t* fv, const int64_t* group, int F) {
  std::vector<uint8_t> marks(F, 7);
  std::vector<float> wind(F);
  for (int f = 0; f < F; ++f) {
    const float* t6 = tri + 6 * f;
    wind[f] = (t6[2] - t6[0]) * (t6[5] - t6[1]) - (t6[3] - t6[1]) * (t6[4] - t6[0]);
  }
  struct Half { int64_t lo, hi, g; int f, e; bool forward; };
  std::vector<Half> halves;
  halves.reserve(3 * (size_t)F);
  for (int f = 0; f < F; ++f)
    for (int e = 0; e < 3; ++e) {
      const int64_t a = fv[3 * f + e], b = fv[3 * f + (e + 1) % 3];
      halves.push_back({std::min(a, b), std::max(a, b), group[f], f, e, a < b});
    }
  std::sort(halves.begin(), halves.end(), [](const Half& x, const Half& y) {
    return std::tie(x.g, x.lo, x.hi, x.f, x.e) < std::tie(y.g, y.lo, y.hi, y.f, y.e);
  });
  for (size_t i = 0; i < halves.size();) {
    size_t k = i + 1;
    while (k < halves.size() && halves[k].g == halves[i].g && halves[k].lo == halves[i].lo && halves[k].hi == halves[i].hi) ++k;
    if (k - i == 2) {
      const Half &x = halves[i], &y = halves[i + 1];
      const float wx = wind[x.f], wy = wind[y.f];
      if (x.forward != y.forward && ((wx > 0 && wy > 0) || (wx < 0 && wy < 0))) {
        marks[x.f] &= ~(1 << x.e);
        marks[y.f] &= ~(1 << y.e);
      }
    }
    i = k;
  }
  return marks;
}

// without its outline edges (the backward pass needs none); outline_edges adds them for a forward pass
Silhouette silhouette_of(const torch::Tensor& tri, const torch::Tensor& group, const torch::Tensor& alpha, double sigma) {
  return {tri.data_ptr<float>(), alpha.data_ptr<float>(), group.data_ptr<int64_t>(), {}, (int)alpha.size(0), 1.f / (float)sigma};
}
}  // namespace

// ---------------------------------------------------------------------------------------------
// entry points

// means2d [N,2], conics [N,3], opac [N], colours [N,C], lists [n_tiles, M] (-1 padded), bg [C]
// -> image [H,W,C], final_T [H,W], n_contrib [H,W] (int32)
std::vector<torch::Tensor> splat_forward(torch::Tensor means2d, torch::Tensor conics, torch::Tensor opac,
                                         torch::Tensor colours, torch::Tensor lists, torch::Tensor bg,
                                         int64_t H, int64_t W, int64_t tile, int64_t n_threads) {
  const Splat s = splat_of(means2d, conics, opac, colours, bg);
  const int n_tiles = lists.size(0), M = lists.size(1), tiles_x = (W + tile - 1) / tile;
  auto image = torch::empty({H, W, s.C}), final_T = torch::empty({H, W});
  auto n_contrib = torch::zeros({H, W}, torch::dtype(torch::kInt32));
  const int64_t* L = lists.data_ptr<int64_t>();
  float *img = image.data_ptr<float>(), *fT = final_T.data_ptr<float>();
  int* nc = n_contrib.data_ptr<int>();
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
  for (int t = 0; t < n_tiles; ++t) splat_tile_forward(s, L + (int64_t)t * M, M, t, tiles_x, tile, H, W, img, fT, nc);
  return {image, final_T, n_contrib};
}

// grad_image [H,W,C], grad_alpha [H,W] (alpha = 1 - final_T) -> d means2d, d conics, d opac, d colours
std::vector<torch::Tensor> splat_backward(torch::Tensor means2d, torch::Tensor conics, torch::Tensor opac,
                                          torch::Tensor colours, torch::Tensor lists, torch::Tensor bg,
                                          torch::Tensor final_T, torch::Tensor n_contrib, torch::Tensor grad_image,
                                          torch::Tensor grad_alpha, int64_t H, int64_t W, int64_t tile, int64_t n_threads) {
  const Splat s = splat_of(means2d, conics, opac, colours, bg);
  const int n_tiles = lists.size(0), M = lists.size(1), tiles_x = (W + tile - 1) / tile;
  const int64_t* L = lists.data_ptr<int64_t>();
  const float *fT = final_T.data_ptr<float>(), *gI = grad_image.data_ptr<float>(), *gA = grad_alpha.data_ptr<float>();
  const int* nc = n_contrib.data_ptr<int>();
  std::vector<std::vector<float>> bufs(n_tiles);
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
  for (int t = 0; t < n_tiles; ++t) {
    const int64_t* list = L + (int64_t)t * M;
    bufs[t].assign((size_t)list_length(list, M) * (6 + s.C), 0.f);
    splat_tile_backward(s, list, t, tiles_x, tile, H, W, fT, nc, gI, gA, bufs[t].data());
  }
  return splat_reduce(L, n_tiles, M, bufs, means2d.size(0), s.C);
}

// tri [F,3,2] pixels, group [F] (primitive of each face), alpha [G], lists [n_tiles, M]
// -> mask [H,W], and for the backward pass: the lists in search order, rec_j, rec_d, n_seen
std::vector<torch::Tensor> silhouette_forward(torch::Tensor tri, torch::Tensor group, torch::Tensor face_vertices, torch::Tensor alpha,
                                              torch::Tensor lists, double sigma, int64_t H, int64_t W, int64_t tile, int64_t n_threads) {
  Silhouette s = silhouette_of(tri, group, alpha, sigma);
  s.edges = outline_edges(s.tri, face_vertices.data_ptr<int64_t>(), s.group, tri.size(0));
  auto ordered = lists.clone();
  const int n_tiles = ordered.size(0), M = ordered.size(1), tiles_x = (W + tile - 1) / tile;
  auto mask = torch::zeros({H, W});
  auto rec_j = torch::empty({H * W, s.G}, torch::dtype(torch::kInt32)), n_seen = torch::zeros({H * W}, torch::dtype(torch::kInt32));
  auto rec_d = torch::empty({H * W, s.G});
  int64_t* L = ordered.data_ptr<int64_t>();
  float *out = mask.data_ptr<float>(), *rd = rec_d.data_ptr<float>();
  int *rj = rec_j.data_ptr<int>(), *ns = n_seen.data_ptr<int>();
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
  for (int t = 0; t < n_tiles; ++t) {
    silhouette_tile_forward(s, L + (int64_t)t * M, M, t, tiles_x, tile, H, W, out, rj, rd, ns);
  }
  return {mask, ordered, rec_j, rec_d, n_seen};
}

std::vector<torch::Tensor> silhouette_backward(torch::Tensor tri, torch::Tensor group, torch::Tensor alpha,
                                               torch::Tensor lists, double sigma, torch::Tensor mask, torch::Tensor grad_mask,
                                               torch::Tensor rec_j, torch::Tensor rec_d, torch::Tensor n_seen,
                                               int64_t H, int64_t W, int64_t tile, int64_t n_threads) {
  const Silhouette s = silhouette_of(tri, group, alpha, sigma);
  const int n_tiles = lists.size(0), M = lists.size(1), tiles_x = (W + tile - 1) / tile;
  const int64_t* L = lists.data_ptr<int64_t>();
  const float *mk = mask.data_ptr<float>(), *gm = grad_mask.data_ptr<float>(), *rd = rec_d.data_ptr<float>();
  const int *rj = rec_j.data_ptr<int>(), *ns = n_seen.data_ptr<int>();
  std::vector<std::vector<float>> bufs(n_tiles);
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
  for (int t = 0; t < n_tiles; ++t) {
    bufs[t].assign(6 * (size_t)M + s.G, 0.f);
    silhouette_tile_backward(s, L + (int64_t)t * M, M, t, tiles_x, tile, H, W, mk, gm, rj, rd, ns, bufs[t].data());
  }
  return silhouette_reduce(L, n_tiles, M, bufs, tri.size(0), s.G);
}

// Both renderers of one view in one parallel region, their tile binning included; each has its
// own tile size (the splat's only sets how the work is cut: a pixel composites the same Gaussians
// in the same order at any size; the silhouette's also bounds which faces a pixel sees).
// Splat: means2d [N,2], conics [N,3], opac [N], colours [N,C], radii [N] (0 = culled), depths [N], bg [C].
// Silhouette: tri [F,3,2], group [F], alpha [G], sigma, grow (the face boxes' margin in pixels).
// -> image, final_T, n_contrib, gaussian lists, mask, ordered face lists, rec_j, rec_d, n_seen
std::vector<torch::Tensor> view_forward(torch::Tensor means2d, torch::Tensor conics, torch::Tensor opac, torch::Tensor colours,
                                        torch::Tensor radii, torch::Tensor depths, torch::Tensor bg, torch::Tensor tri,
                                        torch::Tensor group, torch::Tensor face_vertices, torch::Tensor alpha, double sigma,
                                        double grow, int64_t H, int64_t W, int64_t tile_splat, int64_t tile_sil, int64_t n_threads) {
  const Splat s = splat_of(means2d, conics, opac, colours, bg);
  Silhouette q = silhouette_of(tri, group, alpha, sigma);
  const int gx = (W + tile_splat - 1) / tile_splat, gy = (H + tile_splat - 1) / tile_splat;
  const int fx = (W + tile_sil - 1) / tile_sil, fy = (H + tile_sil - 1) / tile_sil;
  torch::Tensor glists, flists;
  // the two binnings are independent: one thread each (the same lists at any thread count)
#pragma omp parallel sections num_threads(std::min<int64_t>(n_threads, 2))
  {
#pragma omp section
    glists = gaussian_tile_lists(s.m, radii.data_ptr<float>(), depths.data_ptr<float>(), means2d.size(0), gx, gy, tile_splat);
#pragma omp section
    {
      q.edges = outline_edges(q.tri, face_vertices.data_ptr<int64_t>(), q.group, tri.size(0));
      flists = face_tile_lists(q.tri, tri.size(0), fx, fy, tile_sil, (float)grow);
    }
  }
  const int Mg = glists.size(1), Mf = flists.size(1), n_sil = fx * fy, n_work = fx * fy + gx * gy;
  auto image = torch::empty({H, W, s.C}), final_T = torch::empty({H, W});
  auto n_contrib = torch::zeros({H, W}, torch::dtype(torch::kInt32));
  auto mask = torch::zeros({H, W});
  auto rec_j = torch::empty({H * W, q.G}, torch::dtype(torch::kInt32)), n_seen = torch::zeros({H * W}, torch::dtype(torch::kInt32));
  auto rec_d = torch::empty({H * W, q.G});
  const int64_t* LG = glists.data_ptr<int64_t>();
  int64_t* LF = flists.data_ptr<int64_t>();
  float *img = image.data_ptr<float>(), *fT = final_T.data_ptr<float>(), *out = mask.data_ptr<float>(), *rd = rec_d.data_ptr<float>();
  int *nc = n_contrib.data_ptr<int>(), *rj = rec_j.data_ptr<int>(), *ns = n_seen.data_ptr<int>();
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
  for (int w = 0; w < n_work; ++w) {  // the silhouette's (larger) tiles first
    if (w < n_sil) {
      silhouette_tile_forward(q, LF + (int64_t)w * Mf, Mf, w, fx, tile_sil, H, W, out, rj, rd, ns);
    } else {
      const int t = w - n_sil;
      splat_tile_forward(s, LG + (int64_t)t * Mg, Mg, t, gx, tile_splat, H, W, img, fT, nc);
    }
  }
  return {image, final_T, n_contrib, glists, mask, flists, rec_j, rec_d, n_seen};
}

// -> d means2d, d conics, d opac, d colours, d tri, d alpha
std::vector<torch::Tensor> view_backward(torch::Tensor means2d, torch::Tensor conics, torch::Tensor opac, torch::Tensor colours,
                                         torch::Tensor bg, torch::Tensor glists, torch::Tensor final_T, torch::Tensor n_contrib,
                                         torch::Tensor grad_image, torch::Tensor grad_alpha, torch::Tensor tri, torch::Tensor group,
                                         torch::Tensor alpha, double sigma, torch::Tensor flists, torch::Tensor mask,
                                         torch::Tensor grad_mask, torch::Tensor rec_j, torch::Tensor rec_d, torch::Tensor n_seen,
                                         int64_t H, int64_t W, int64_t tile_splat, int64_t tile_sil, int64_t n_threads) {
  const Splat s = splat_of(means2d, conics, opac, colours, bg);
  const Silhouette q = silhouette_of(tri, group, alpha, sigma);
  const int n_gtiles = glists.size(0), n_sil = flists.size(0), Mg = glists.size(1), Mf = flists.size(1);
  const int gx = (W + tile_splat - 1) / tile_splat, fx = (W + tile_sil - 1) / tile_sil;
  const int64_t *LG = glists.data_ptr<int64_t>(), *LF = flists.data_ptr<int64_t>();
  const float *fT = final_T.data_ptr<float>(), *gI = grad_image.data_ptr<float>(), *gA = grad_alpha.data_ptr<float>();
  const float *mk = mask.data_ptr<float>(), *gm = grad_mask.data_ptr<float>(), *rd = rec_d.data_ptr<float>();
  const int *nc = n_contrib.data_ptr<int>(), *rj = rec_j.data_ptr<int>(), *ns = n_seen.data_ptr<int>();
  std::vector<std::vector<float>> gbufs(n_gtiles), fbufs(n_sil);
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
  for (int w = 0; w < n_sil + n_gtiles; ++w) {
    if (w < n_sil) {
      fbufs[w].assign(6 * (size_t)Mf + q.G, 0.f);
      silhouette_tile_backward(q, LF + (int64_t)w * Mf, Mf, w, fx, tile_sil, H, W, mk, gm, rj, rd, ns, fbufs[w].data());
    } else {
      const int t = w - n_sil;
      const int64_t* list = LG + (int64_t)t * Mg;
      gbufs[t].assign((size_t)list_length(list, Mg) * (6 + s.C), 0.f);
      splat_tile_backward(s, list, t, gx, tile_splat, H, W, fT, nc, gI, gA, gbufs[t].data());
    }
  }
  auto g = splat_reduce(LG, n_gtiles, Mg, gbufs, means2d.size(0), s.C);
  auto f = silhouette_reduce(LF, n_sil, Mf, fbufs, tri.size(0), q.G);
  return {g[0], g[1], g[2], g[3], f[0], f[1]};
}

// surfels.cpp
std::vector<torch::Tensor> surfel_project_forward(torch::Tensor centres, torch::Tensor neighbours, torch::Tensor sh,
                                                  torch::Tensor w2c, double fx, double fy, double cx, double cy, double near,
                                                  int64_t width, int64_t height, int64_t n_threads);
std::vector<torch::Tensor> surfel_project_backward(torch::Tensor centres, torch::Tensor neighbours, torch::Tensor sh,
                                                   torch::Tensor w2c, double fx, double fy, double cx, double cy, double near,
                                                   int64_t width, int64_t height, torch::Tensor g_means2d,
                                                   torch::Tensor g_conics, torch::Tensor g_colours, int64_t n_threads);

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  // the GIL is released: the kernels touch no Python object
  namespace py = pybind11;
  m.def("splat_forward", &splat_forward, py::call_guard<py::gil_scoped_release>());
  m.def("splat_backward", &splat_backward, py::call_guard<py::gil_scoped_release>());
  m.def("silhouette_forward", &silhouette_forward, py::call_guard<py::gil_scoped_release>());
  m.def("silhouette_backward", &silhouette_backward, py::call_guard<py::gil_scoped_release>());
  m.def("view_forward", &view_forward, py::call_guard<py::gil_scoped_release>());
  m.def("view_backward", &view_backward, py::call_guard<py::gil_scoped_release>());
  m.def("surfel_project_forward", &surfel_project_forward, py::call_guard<py::gil_scoped_release>());
  m.def("surfel_project_backward", &surfel_project_backward, py::call_guard<py::gil_scoped_release>());
}
