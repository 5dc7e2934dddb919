// Shared helpers of the constraint tests: seeded rows, trajectory views, and the inverse-step objective
// recomputed from the models' public values (feasibility, Beta parameters) and the math kernels.
// Reference: paper Eq. 7-8, DESIGN 4.2; ICRL's compute_is_weights (Malik et al. 2021), evaluated as plain products.
#pragma once

#include <cmath>
#include <vector>

#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/logistic_constraint.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "dial/math/beta.hpp"

namespace constraint_test {

using dial::Index;
using dial::Matrix;
using dial::Vector;

/// rows x cols entries uniform on [lo, hi].
inline Matrix uniform_rows(dial::Generator& gen, Index rows, Index cols, double lo = -1.0, double hi = 1.0) {
  Matrix m(rows, cols);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j) m(i, j) = gen.uniform(lo, hi);
  return m;
}

/// Consecutive trajectories of the given lengths (RolloutBuffer's view type).
inline std::vector<dial::RolloutBuffer::View> views_of(const std::vector<Index>& lengths) {
  std::vector<dial::RolloutBuffer::View> views;
  Index begin = 0;
  for (Index l : lengths) {
    views.push_back({begin, l, true});
    begin += l;
  }
  return views;
}

/// ICRL's per-trajectory weights as plain products (fine for short trajectories): w_j = J p_j / sum p,
/// p_j = prod_t clip(Gamma_new) / clip(Gamma_old).
struct PlainWeights {
  std::vector<double> weight;
  double forward_kl = 0.0, backward_kl = 0.0;
};

inline PlainWeights plain_weights(const Vector& g_new, const Vector& g_old,
                                  const std::vector<dial::RolloutBuffer::View>& views, double floor) {
  PlainWeights out;
  std::vector<double> p;
  for (const auto& v : views) {
    double prod = 1.0;
    for (Index t = v.begin; t < v.begin + v.length; ++t) {
      prod *= std::clamp(g_new(t), floor, 1.0) / std::clamp(g_old(t), floor, 1.0);
    }
    p.push_back(prod);
  }
  double sum = 0.0;
  for (double x : p) sum += x;
  const double n = static_cast<double>(p.size()), mean = sum / n;
  for (double x : p) {
    out.weight.push_back(n * x / sum);
    out.forward_kl += -std::log(x) / n;
    out.backward_kl += (x - mean) * std::log(x) / mean / n;
  }
  return out;
}

/// Per-row weights copied from their trajectory.
inline Vector row_weights(const PlainWeights& w, const std::vector<dial::RolloutBuffer::View>& views, Index rows) {
  Vector r(rows);
  for (std::size_t j = 0; j < views.size(); ++j) r.segment(views[j].begin, views[j].length).setConstant(w.weight[j]);
  return r;
}

/// The objective the inverse step ascends, with the row weights held fixed (as ICRL: no gradient through w):
///   J = mean_E log cG - (1/N) sum_N w log cG - regulariser.
inline double beta_objective(const dial::constraint::BetaConstraint& model, const Matrix& expert, const Matrix& nominal,
                             const Vector& w_rows, double lambda) {
  const auto& c = model.config();
  Vector ge(expert.rows()), gn(nominal.rows());
  model.feasibility(expert, lambda, ge);
  model.feasibility(nominal, lambda, gn);
  double j = 0.0;
  for (Index i = 0; i < ge.size(); ++i) j += std::log(std::clamp(ge(i), c.feasibility_floor, 1.0)) / double(ge.size());
  for (Index i = 0; i < gn.size(); ++i)
    j -= w_rows(i) * std::log(std::clamp(gn(i), c.feasibility_floor, 1.0)) / double(gn.size());
  Matrix ae(expert.rows(), 2), an(nominal.rows(), 2);
  model.beta_parameters(expert, ae);
  model.beta_parameters(nominal, an);
  double kl = 0.0;
  for (Index i = 0; i < ae.rows(); ++i) kl += dial::math::beta_kl(ae(i, 0), ae(i, 1), c.prior_alpha, c.prior_beta);
  for (Index i = 0; i < an.rows(); ++i) kl += dial::math::beta_kl(an(i, 0), an(i, 1), c.prior_alpha, c.prior_beta);
  return j - c.prior_weight * kl / double(ae.rows() + an.rows());
}

inline double logistic_objective(const dial::constraint::LogisticConstraint& model, const Matrix& expert,
                                 const Matrix& nominal, const Vector& w_rows) {
  const auto& c = model.config();
  Vector ge(expert.rows()), gn(nominal.rows());
  model.feasibility(expert, 0.5, ge);
  model.feasibility(nominal, 0.5, gn);
  double j = 0.0, re = 0.0, rn = 0.0;
  for (Index i = 0; i < ge.size(); ++i) {
    j += std::log(std::clamp(ge(i), c.feasibility_floor, 1.0)) / double(ge.size());
    re += (1.0 - ge(i)) / double(ge.size());
  }
  for (Index i = 0; i < gn.size(); ++i) {
    j -= w_rows(i) * std::log(std::clamp(gn(i), c.feasibility_floor, 1.0)) / double(gn.size());
    rn += (1.0 - gn(i)) / double(gn.size());
  }
  return j - c.regularizer_weight * (re + rn);
}

}  // namespace constraint_test
