// MECL baseline: maximum-entropy constraint learning (ICRL, Malik et al. 2021) as dial's SafeIL / SafeTL drivers
// instantiated with the sigmoid feasibility network (constraint::LogisticConstraint): the same importance-
// weighted inverse step, a PPO-Lagrangian forward step on the learned cost 1 - zeta with the ordinary PPO action
// entropy bonus and no state-entropy term; for transfer, the learned constraint is the constraint term.
// Reference: the paper's section "Baselines" (MECL); docs/baselines.md.
#pragma once

#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "dial/algorithms/presets.hpp"
#include "dial/algorithms/safe_il.hpp"
#include "dial/algorithms/safe_tl.hpp"
#include "dial/concepts.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/logistic_constraint.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"

namespace dial::algorithms::baselines {

static_assert(LearnableConstraint<constraint::LogisticConstraint>,
              "LogisticConstraint must be trainable by SafeIL (cost, snapshot, inverse_step)");

/// The settings of the logistic model taken from the Beta model's configuration where they mean the same
/// (hidden layers, eta_C, gradient clip, feasibility floor, early-stop bounds and estimates, chunk size,
/// initialisation); ICRL's regulariser weight is 0 (its default). The Beta-only fields (alpha floor, the prior
/// and its weight, initialize_at_prior) have no logistic counterpart and are ignored.
[[nodiscard]] inline constraint::LogisticConstraintConfig logistic_config_from(const constraint::BetaConstraintConfig& b) {
  constraint::LogisticConstraintConfig c;
  c.hidden = b.hidden;
  c.optimizer = b.optimizer;
  c.max_grad_norm = b.max_grad_norm;
  c.feasibility_floor = b.feasibility_floor;
  c.forward_kl_bound = b.forward_kl_bound;
  c.backward_kl_bound = b.backward_kl_bound;
  c.shift_invariant_kl = b.shift_invariant_kl;
  c.max_batch = b.max_batch;
  c.init = b.init;
  c.regularizer_weight = 0.0;
  return c;
}

/// LogisticConstraint as SafeIL builds its constraint: SafeIL constructs the model from
/// (input width, SafeILConfig::constraint, generator), and SafeILConfig::constraint is a BetaConstraintConfig;
/// this type maps it with logistic_config_from(). Everything else is LogisticConstraint's (zeta = sigmoid(MLP),
/// lambda checked and ignored, the inverse step, save / load).
class MeclConstraint : public constraint::LogisticConstraint {
 public:
  MeclConstraint(Index input_dim, const constraint::BetaConstraintConfig& config, Generator& init_gen)
      : constraint::LogisticConstraint(input_dim, logistic_config_from(config), init_gen) {}
  MeclConstraint(Index input_dim, const constraint::LogisticConstraintConfig& config, Generator& init_gen)
      : constraint::LogisticConstraint(input_dim, config, init_gen) {}
  explicit MeclConstraint(constraint::LogisticConstraint model) : constraint::LogisticConstraint(std::move(model)) {}

  /// Loads a LogisticConstraint parameter file.
  [[nodiscard]] static MeclConstraint load(const std::string& path) {
    return MeclConstraint(constraint::LogisticConstraint::load(path));
  }
};

static_assert(LearnableConstraint<MeclConstraint>, "MeclConstraint must be trainable by SafeIL");
static_assert(ConstraintModel<MeclConstraint>, "MeclConstraint must be usable by SafeTL");

/// MECL's imitation stage: SafeIL with the logistic constraint.
template <Environment Env>
using MeclIL = SafeIL<Env, MeclConstraint>;

/// MECL's transfer stage: SafeTL with the learned logistic constraint frozen (the risk level is ignored).
template <Environment Env>
using MeclTL = SafeTL<Env, MeclConstraint>;

/// SafeIL's configuration for a preset turned into ICRL's:
///  - no state-entropy term (tase.entropy_coef = 0) and no k-NN trust region (tase.trust_region = the largest
///    double, no backtracking): the policy step is PPO-Lagrangian alone, with its own KL early stop
///    (ppo.target_kl, per pass);
///  - the ordinary PPO action-entropy bonus, at the paper's safe-TL value (ppo.entropy_coef = beta_TL = 0.01);
///  - the same budgets, steps, N, G, eta_C, expert sampling, safety statistic and learned-cost budget
///    (expert_relative) as DIAL's safe_il_config(), so the comparison isolates the constraint model and the
///    entropy term. The risk level lambda that SafeIL draws per step is ignored by the logistic model.
[[nodiscard]] inline SafeILConfig mecl_il_config(const Preset& p) {
  SafeILConfig c = safe_il_config(p);
  c.tase.entropy_coef = 0.0;
  c.tase.trust_region = std::numeric_limits<double>::max();
  c.tase.backtracking_steps = 0;
  c.ppo.entropy_coef = p.tl_entropy_coef;
  return c;
}

/// SafeTL's configuration for MECL: DIAL's safe_tl_config() unchanged (PPO-Lagrangian on the target reward,
/// the learned cost 1 - zeta, the same budget and steps); risk_level stays valid but the logistic model
/// ignores it.
[[nodiscard]] inline SafeTLConfig mecl_tl_config(const Preset& p) { return safe_tl_config(p); }

/// Whether a SafeIL configuration is MECL's (no state-entropy term): a check for programs that take a config.
[[nodiscard]] inline bool is_mecl_config(const SafeILConfig& c) noexcept { return c.tase.entropy_coef == 0.0; }

/// The average feasibility (1/K) sum_k zeta_k of several constraint models (one per task): the paper's
/// "average of the inferred individual constraints". A dial::ConstraintModel, so SafeTL can use it;
/// accumulate_gradient passes the same rows and weights to every model (each scaled by 1/K) and returns the
/// mean of their losses.
template <ConstraintModel C>
class AverageConstraint {
 public:
  explicit AverageConstraint(std::vector<C> models) : models_(std::move(models)) {
    require(!models_.empty(), "AverageConstraint needs at least one model");
    for (std::size_t k = 1; k < models_.size(); ++k) {
      require_dimension("AverageConstraint model input", models_[k].input_dim(), models_.front().input_dim());
    }
  }
  [[nodiscard]] Index input_dim() const { return models_.front().input_dim(); }
  [[nodiscard]] const std::vector<C>& models() const noexcept { return models_; }

  void feasibility(MatrixCRef rows, double lambda, VectorRef out) const {
    require_dimension("AverageConstraint output", out.size(), rows.rows());
    if (scratch_.size() != rows.rows()) scratch_.resize(rows.rows());
    out.setZero();
    for (const auto& m : models_) {
      m.feasibility(rows, lambda, scratch_);
      out += scratch_;
    }
    out /= static_cast<double>(models_.size());
  }

  double accumulate_gradient(MatrixCRef rows, VectorCRef weights, double lambda) {
    const Vector scaled = weights / static_cast<double>(models_.size());
    double total = 0.0;
    for (auto& m : models_) total += m.accumulate_gradient(rows, scaled, lambda);
    return total;
  }

 private:
  std::vector<C> models_;
  mutable Vector scratch_;
};

static_assert(ConstraintModel<AverageConstraint<constraint::LogisticConstraint>>);

}  // namespace dial::algorithms::baselines
