// The archetypes satisfy their concepts; types that miss a member do not.
#include <catch2/catch.hpp>

#include "dial/concepts.hpp"

namespace {
struct NoReset {
  using Observation = Eigen::Matrix<double, 1, 1>;
  using Action = Eigen::Matrix<double, 1, 1>;
  dial::Index observation_dim() const { return 1; }
  dial::Index action_dim() const { return 1; }
  dial::Vector action_low() const { return dial::Vector::Constant(1, -1.0); }
  dial::Vector action_high() const { return dial::Vector::Constant(1, 1.0); }
  dial::Index max_episode_steps() const { return 1; }
  dial::Index constraint_count() const { return 1; }
  dial::Step<Observation> step(const Action&) { return {}; }
};
struct IntObservation : dial::archetypes::Environment {
  using Observation = Eigen::Matrix<int, 1, 1>;
};
struct StepWithoutCost {
  Eigen::Matrix<double, 1, 1> observation;
  double reward;
  bool terminated, truncated;
  dial::FeatureVector features;
};
struct EstimatorWithoutKl {
  void prepare(dial::MatrixCRef) {}
  dial::Index size() const { return 0; }
  double entropy() const { return 0.0; }
  double entropy(dial::VectorCRef) const { return 0.0; }
  void gradient(dial::VectorCRef, dial::VectorRef) const {}
};
}  // namespace

TEST_CASE("concept archetypes are accepted and incomplete types rejected", "[core]") {
  STATIC_REQUIRE(dial::Environment<dial::archetypes::Environment>);
  STATIC_REQUIRE_FALSE(dial::Environment<NoReset>);
  STATIC_REQUIRE_FALSE(dial::Environment<IntObservation>);
  STATIC_REQUIRE(dial::StepResult<dial::Step<Eigen::Vector2d>, Eigen::Vector2d>);
  STATIC_REQUIRE_FALSE(dial::StepResult<StepWithoutCost, Eigen::Matrix<double, 1, 1>>);
  STATIC_REQUIRE(dial::Policy<dial::archetypes::Policy>);
  STATIC_REQUIRE_FALSE(dial::Policy<dial::archetypes::Environment>);
  STATIC_REQUIRE(dial::ConstraintModel<dial::archetypes::ConstraintModel>);
  STATIC_REQUIRE(dial::EntropyEstimator<dial::archetypes::EntropyEstimator>);
  STATIC_REQUIRE_FALSE(dial::EntropyEstimator<EstimatorWithoutKl>);
}
