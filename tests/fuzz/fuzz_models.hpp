// The small models of the parameter-file harness and of its seed corpus (fuzz_seeds.cpp).
#pragma once

#include "dial/core/random.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/value_function.hpp"

namespace dial_fuzz {

enum class Loader : unsigned char {
  beta_constraint,
  logistic_constraint,
  policy,
  value_function,
  reward_model,
  mecl_constraint,
  observation_normalizer
};
inline constexpr unsigned kLoaders = static_cast<unsigned>(Loader::observation_normalizer) + 1;

/// A policy of 3 observations and a 2-D action box with hidden layers 6 and 5 (files are loaded into it).
template <class Scalar>
dial::nn::GaussianPolicy<Scalar> make_policy() {
  dial::nn::GaussianPolicyConfig config;
  config.hidden = {6, 5};
  dial::Vector low(2), high(2);
  low << -1.0, -2.0;
  high << 1.0, 2.0;
  dial::Generator gen(1);
  return dial::nn::GaussianPolicy<Scalar>(3, low, high, gen, config);
}

/// A value function of 3 observations with one hidden layer of 4.
inline dial::nn::ValueFunction<double> make_value_function() {
  dial::nn::ValueFunctionConfig config;
  config.hidden = {4};
  dial::Generator gen(1);
  return dial::nn::ValueFunction<double>(3, gen, config);
}

}  // namespace dial_fuzz
