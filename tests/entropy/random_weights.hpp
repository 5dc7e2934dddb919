// The random normalised weights of the k-NN entropy tests: w_j proportional to exp(spread * z_j), z_j ~ N(0, 1)
// from dial::Generator(seed), scaled to sum to 1. Shared by the module's test sources.
#pragma once

#include <cmath>
#include <cstdint>

#include "dial/core/random.hpp"
#include "dial/core/types.hpp"

namespace dial_test {

inline dial::Vector random_weights(dial::Index m, std::uint64_t seed, double spread = 1.0) {
  dial::Generator gen(seed);
  dial::Vector w(m);
  for (dial::Index j = 0; j < m; ++j) w(j) = std::exp(spread * gen.normal());
  return w / w.sum();
}

}  // namespace dial_test
