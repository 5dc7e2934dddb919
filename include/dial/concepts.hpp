// The four plug-in points of dial: Environment, Policy, ConstraintModel, EntropyEstimator, each with an archetype.
// Reference: DESIGN.md section 3 (names and shapes follow Gymnasium / Safety-Gymnasium).
#pragma once

#include <concepts>
#include <type_traits>

#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"

namespace dial {

/// An Eigen column vector of doubles, fixed or dynamic size (the shape of observations and actions).
template <class V>
concept ColumnVector = std::is_base_of_v<Eigen::MatrixBase<V>, V> && V::ColsAtCompileTime == 1 &&
                       std::same_as<typename V::Scalar, double>;

/// What `Environment::step` returns: a dial::Step or anything with the same members.
template <class S, class Observation>
concept StepResult = requires(const S s) {
  { s.observation } -> std::convertible_to<Observation>;
  { s.reward } -> std::convertible_to<double>;
  { s.cost } -> std::convertible_to<CostVector>;
  { s.terminated } -> std::convertible_to<bool>;
  { s.truncated } -> std::convertible_to<bool>;
  { s.features } -> std::convertible_to<FeatureVector>;
};

/// A simulator with Gymnasium semantics.
/// - `reset(gen)` starts an episode, drawing every random choice from `gen`, and returns the first observation.
/// - `step(action)` clips the action to [action_low, action_high] (as Gymnasium's wrappers do), advances one
///   step and returns a Step; NaN or wrong-size actions throw dial::Error.
/// - `constraint_count()` is K, the length of `Step::cost`; `max_episode_steps()` is T (truncation).
template <class E>
concept Environment = requires(E env, const E cenv, Generator& gen, const typename E::Action& action) {
  typename E::Observation;
  typename E::Action;
  requires ColumnVector<typename E::Observation>;
  requires ColumnVector<typename E::Action>;
  { cenv.observation_dim() } -> std::convertible_to<Index>;
  { cenv.action_dim() } -> std::convertible_to<Index>;
  { cenv.action_low() } -> std::convertible_to<Vector>;
  { cenv.action_high() } -> std::convertible_to<Vector>;
  { cenv.max_episode_steps() } -> std::convertible_to<Index>;
  { cenv.constraint_count() } -> std::convertible_to<Index>;
  { env.reset(gen) } -> std::convertible_to<typename E::Observation>;
  { env.step(action) } -> StepResult<typename E::Observation>;
};

/// A stochastic policy over continuous actions. Single-sample calls write into caller-owned vectors, so a
/// rollout allocates nothing; batched calls take one observation per row.
template <class P>
concept Policy = requires(P policy, const P cpolicy, Generator& gen, VectorCRef obs, VectorRef action_out,
                          VectorCRef action, MatrixCRef observations, MatrixCRef actions, VectorRef log_probs_out) {
  { cpolicy.observation_dim() } -> std::convertible_to<Index>;
  { cpolicy.action_dim() } -> std::convertible_to<Index>;
  { cpolicy.act(obs, gen, action_out) } -> std::same_as<void>;          // a ~ pi(.|s)
  { cpolicy.act_deterministic(obs, action_out) } -> std::same_as<void>; // the mode of pi(.|s)
  { cpolicy.log_prob(obs, action) } -> std::convertible_to<double>;     // log pi(a|s)
  { cpolicy.log_prob(observations, actions, log_probs_out) } -> std::same_as<void>;  // batched, one row each
};

/// A learned constraint: per-row feasibility Gamma^lambda(s, a) in (0, 1] for rows of concatenated
/// (state, action) features, and the gradient of the weighted log-feasibility loss sum_i w_i log Gamma_i,
/// accumulated into the model's own gradient buffers (its optimiser applies them).
template <class C>
concept ConstraintModel = requires(C model, const C cmodel, MatrixCRef rows, VectorCRef weights, double lambda,
                                   VectorRef feasibility_out) {
  { cmodel.input_dim() } -> std::convertible_to<Index>;
  { cmodel.feasibility(rows, lambda, feasibility_out) } -> std::same_as<void>;
  { model.accumulate_gradient(rows, weights, lambda) } -> std::convertible_to<double>;  // returns the loss
};

/// A particle entropy estimator. `prepare(points)` does the expensive part once per batch (for k-NN: the
/// neighbour search); afterwards `entropy()` is the unweighted estimate (Eq. 9), `entropy(w)` the
/// importance-weighted one (Eq. 10), `kl(w)` the divergence of the weights from uniform, and
/// `gradient(w, out)` writes dH/dlog w_j for every particle. Weights are non-negative and sum to one.
template <class H>
concept EntropyEstimator = requires(H estimator, const H cestimator, MatrixCRef points, VectorCRef weights,
                                    VectorRef gradient_out) {
  { estimator.prepare(points) } -> std::same_as<void>;
  { cestimator.size() } -> std::convertible_to<Index>;
  { cestimator.entropy() } -> std::convertible_to<double>;
  { cestimator.entropy(weights) } -> std::convertible_to<double>;
  { cestimator.kl(weights) } -> std::convertible_to<double>;
  { cestimator.gradient(weights, gradient_out) } -> std::same_as<void>;
};

/// Minimal types that satisfy each concept: they document the required members and are checked below, so a
/// user whose own type fails a concept can compare it with these. They are not meant to be run.
namespace archetypes {

struct Environment {
  using Observation = Eigen::Matrix<double, 1, 1>;
  using Action = Eigen::Matrix<double, 1, 1>;
  Index observation_dim() const { return 1; }
  Index action_dim() const { return 1; }
  Vector action_low() const { return Vector::Constant(1, -1.0); }
  Vector action_high() const { return Vector::Constant(1, 1.0); }
  Index max_episode_steps() const { return 1; }
  Index constraint_count() const { return 1; }
  Observation reset(Generator&) { return Observation::Zero(); }
  Step<Observation> step(const Action&) { return {}; }
};

struct Policy {
  Index observation_dim() const { return 1; }
  Index action_dim() const { return 1; }
  void act(VectorCRef, Generator&, VectorRef out) const { out.setZero(); }
  void act_deterministic(VectorCRef, VectorRef out) const { out.setZero(); }
  double log_prob(VectorCRef, VectorCRef) const { return 0.0; }
  void log_prob(MatrixCRef, MatrixCRef, VectorRef out) const { out.setZero(); }
};

struct ConstraintModel {
  Index input_dim() const { return 1; }
  void feasibility(MatrixCRef, double, VectorRef out) const { out.setOnes(); }
  double accumulate_gradient(MatrixCRef, VectorCRef, double) { return 0.0; }
};

struct EntropyEstimator {
  void prepare(MatrixCRef) {}
  Index size() const { return 0; }
  double entropy() const { return 0.0; }
  double entropy(VectorCRef) const { return 0.0; }
  double kl(VectorCRef) const { return 0.0; }
  void gradient(VectorCRef, VectorRef out) const { out.setZero(); }
};

}  // namespace archetypes

static_assert(Environment<archetypes::Environment>);
static_assert(Policy<archetypes::Policy>);
static_assert(ConstraintModel<archetypes::ConstraintModel>);
static_assert(EntropyEstimator<archetypes::EntropyEstimator>);

}  // namespace dial
