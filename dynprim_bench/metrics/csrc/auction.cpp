// Bertsekas' forward auction with epsilon scaling for the dense assignment problem
// min_sigma sum_i C[i, sigma(i)], Gauss-Seidel bids (one free row at a time). Person i takes the
// column j minimising C[i, j] + p[j] and raises p[j] by (second best - best) + eps. Each phase ends
// with every row assigned and eps-complementary slackness, so the assignment's total cost is
// within n * eps of the optimum; `assignment_gap` measures the actual gap from the final prices
// (weak duality: u_i = min_j C[i, j] + p[j], v_j = -p[j] is dual feasible). Prices may be given
// (a warm start from a similar problem): any start gives a valid result, a good one fewer bids.
#include <torch/extension.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace {
// one Gauss-Seidel auction phase at fixed eps
void auction_phase(const double* C, int64_t n, double* p, int64_t* row_of, int64_t* col_of, double eps) {
  std::vector<int64_t> free_rows(n);
  for (int64_t i = 0; i < n; ++i) { free_rows[i] = n - 1 - i; col_of[i] = -1; row_of[i] = -1; }
  while (!free_rows.empty()) {
    const int64_t i = free_rows.back();
    free_rows.pop_back();
    const double* c = C + i * n;
    double m1 = std::numeric_limits<double>::infinity(), m2 = m1;
    int64_t j1 = 0;
    for (int64_t j = 0; j < n; ++j) {
      const double v = c[j] + p[j];
      if (v < m2) {
        if (v < m1) { m2 = m1; m1 = v; j1 = j; }
        else m2 = v;
      }
    }
    if (!std::isfinite(m2)) m2 = m1;  // n = 1
    p[j1] += (m2 - m1) + eps;
    const int64_t prev = row_of[j1];
    row_of[j1] = i;
    col_of[i] = j1;
    if (prev >= 0) { col_of[prev] = -1; free_rows.push_back(prev); }
  }
}
}  // namespace

// cost [n, n] float64, prices [n] float64 (updated in place) -> assignment [n] (row -> column)
torch::Tensor auction_assign(torch::Tensor cost, torch::Tensor prices, double eps_start, double eps_end,
                                          double factor) {
  TORCH_CHECK(cost.dim() == 2 && cost.size(0) == cost.size(1) && cost.scalar_type() == torch::kFloat64 &&
              cost.is_contiguous(), "cost must be a contiguous square float64 matrix");
  TORCH_CHECK(prices.numel() == cost.size(0) && prices.scalar_type() == torch::kFloat64 && prices.is_contiguous(),
              "prices must be a contiguous float64 vector of the cost's size");
  TORCH_CHECK(eps_end > 0 && eps_start >= eps_end && factor > 1, "need eps_start >= eps_end > 0 and factor > 1");
  const int64_t n = cost.size(0);
  auto assignment = torch::empty({n}, torch::kInt64);
  std::vector<int64_t> row_of(n);
  const double* C = cost.data_ptr<double>();
  double* p = prices.data_ptr<double>();
  int64_t* col_of = assignment.data_ptr<int64_t>();
  for (double eps = eps_start;; eps = std::max(eps / factor, eps_end)) {
    auction_phase(C, n, p, row_of.data(), col_of, eps);
    if (eps <= eps_end) break;
  }
  return assignment;
}

// sum_i C[i, a(i)] - (sum_i min_j (C[i, j] + p[j]) - sum_j p[j]) >= the assignment's excess over the optimum
double assignment_gap(torch::Tensor cost, torch::Tensor prices, torch::Tensor assignment) {
  const int64_t n = cost.size(0);
  const double* C = cost.data_ptr<double>();
  const double* p = prices.data_ptr<double>();
  const int64_t* a = assignment.data_ptr<int64_t>();
  double primal = 0.0, dual = 0.0;
  for (int64_t i = 0; i < n; ++i) {
    const double* c = C + i * n;
    double m = std::numeric_limits<double>::infinity();
    for (int64_t j = 0; j < n; ++j) m = std::min(m, c[j] + p[j]);
    primal += c[a[i]];
    dual += m;
  }
  for (int64_t j = 0; j < n; ++j) dual -= p[j];
  return primal - dual;
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("auction_assign", &auction_assign);
  m.def("assignment_gap", &assignment_gap);
}
