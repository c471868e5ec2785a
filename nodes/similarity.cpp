#include "nodes/similarity.hpp"

#include <algorithm>
#include <cmath>

#include "engine/errors.hpp"

namespace gaitflow {

const char* covariance_name(Covariance c) { return name_of(kCovarianceNames, c); }
Covariance parse_covariance(const std::string& s) { return parse_enum(kCovarianceNames, s, "--covariance"); }

double direction_log_term(double cos) { return std::log(std::max((cos + 1.0) / 2.0, kMinDirectionTerm)); }

double direction_cosine(const double* u, const double* v, int dims) {
  double uv = 0, uu = 0, vv = 0;
  for (int k = 0; k < dims; ++k) {
    uv += u[k] * v[k];
    uu += u[k] * u[k];
    vv += v[k] * v[k];
  }
  if (uu == 0 || vv == 0) return 0.0;
  return std::clamp(uv / std::sqrt(uu * vv), -1.0, 1.0);
}

double mahalanobis_sum(const double* a, const double* b, const double* inv_c, int rows, int dims, int inv_c_stride) {
  double total = 0;
  for (int j = 0; j < rows; ++j) {
    const double* x = a + j * dims;
    const double* y = b + j * dims;
    const double* w = inv_c + j * inv_c_stride;
    double s = 0;
    for (int k = 0; k < dims; ++k) {
      const double e = x[k] - y[k];
      s += e * e * w[k];
    }
    total += std::sqrt(s);
  }
  return total;
}

double window_log_similarity(const double* a, const double* b_seq, int F, int b_start, int d, int dims,
                             const double* inv_c, int inv_c_stride, double alpha) {
  double dm = 0;
  for (int j = 0; j < d; ++j) {
    const int t = (b_start + j) % F;
    dm += mahalanobis_sum(a + j * dims, b_seq + t * dims, inv_c + t * inv_c_stride, 1, dims, 0);
  }
  if (alpha == 0) return -dm;
  const int last = (b_start + d - 1) % F;
  double cos = 0;
  {
    double uv = 0, uu = 0, vv = 0;
    for (int k = 0; k < dims; ++k) {
      const double u = a[(d - 1) * dims + k] - a[k];
      const double v = b_seq[last * dims + k] - b_seq[b_start * dims + k];
      uv += u * v;
      uu += u * u;
      vv += v * v;
    }
    cos = (uu == 0 || vv == 0) ? 0.0 : std::clamp(uv / std::sqrt(uu * vv), -1.0, 1.0);
  }
  return -dm + alpha * direction_log_term(cos);
}

double sequence_log_similarity(const RowMatrix& a, const RowMatrix& b, const RowMatrix& va, const RowMatrix& vb,
                               const RowMatrix& inv_c, double alpha) {
  const int F = static_cast<int>(a.rows()), dims = static_cast<int>(a.cols());
  const int stride = inv_c.rows() == 1 ? 0 : dims;
  const double dm = mahalanobis_sum(a.data(), b.data(), inv_c.data(), F, dims, stride);
  if (alpha == 0) return -dm;
  double dir = 0;
  for (int t = 0; t < F; ++t) dir += direction_log_term(direction_cosine(va.row(t).data(), vb.row(t).data(), dims));
  return -dm + alpha * dir / F;
}

}  // namespace gaitflow
