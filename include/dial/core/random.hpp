// Seeded random generator (xoshiro256++ seeded by SplitMix64) with independent streams split from one seed.
// Reference: Blackman & Vigna, "Scrambled linear pseudorandom number generators" (2021); DESIGN.md section 5.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

#include "dial/core/error.hpp"

namespace dial {

namespace detail {
/// SplitMix64 finaliser: a bijective 64-bit mixer, used to expand seeds and to derive stream seeds.
constexpr std::uint64_t splitmix64(std::uint64_t& state) noexcept {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}
__extension__ using uint128 = unsigned __int128;  // GCC/Clang; __extension__ keeps -Wpedantic quiet
constexpr std::uint64_t rotl(std::uint64_t x, int k) noexcept { return (x << k) | (x >> (64 - k)); }

/// The throws of Generator's checked draws, kept out of line so the draws stay a compare and a branch.
[[noreturn, gnu::cold, gnu::noinline]] inline void bad_uniform_range(double low, double high) {
  throw InvalidArgument(message("Generator::uniform(low, high): low and high must be finite with low <= high and ",
                                "high - low finite, got low=", low, ", high=", high));
}
[[noreturn, gnu::cold, gnu::noinline]] inline void bad_normal_parameters(double mean, double stddev) {
  throw InvalidArgument(message("Generator::normal(mean, stddev): mean must be finite and stddev finite and >= 0, ",
                                "got mean=", mean, ", stddev=", stddev));
}
}  // namespace detail

/// The one random engine of dial: xoshiro256++ (period 2^256 - 1), its 256-bit state filled from the
/// 64-bit seed by SplitMix64. It satisfies std::uniform_random_bit_generator, and its own uniform/normal
/// draws are implemented here (not by <random>'s distributions), so a seed gives the same stream with
/// every standard library. `split(i)` derives the generator of stream i from the seed alone.
class Generator {
 public:
  using result_type = std::uint64_t;

  explicit Generator(std::uint64_t seed = 0) noexcept { reseed(seed); }

  /// Restarts the stream of `seed`.
  void reseed(std::uint64_t seed) noexcept {
    seed_ = seed;
    std::uint64_t sm = seed;
    for (auto& word : state_) word = detail::splitmix64(sm);
    has_spare_normal_ = false;
  }

  /// The seed this stream was created from.
  [[nodiscard]] std::uint64_t seed() const noexcept { return seed_; }

  static constexpr result_type min() noexcept { return 0; }
  static constexpr result_type max() noexcept { return std::numeric_limits<result_type>::max(); }

  /// Next 64 random bits.
  result_type operator()() noexcept {
    const std::uint64_t result = detail::rotl(state_[0] + state_[3], 23) + state_[0];
    const std::uint64_t t = state_[1] << 17;
    state_[2] ^= state_[0];
    state_[3] ^= state_[1];
    state_[1] ^= state_[2];
    state_[0] ^= state_[3];
    state_[2] ^= t;
    state_[3] = detail::rotl(state_[3], 45);
    return result;
  }

  /// Uniform double in [0, 1) with 53 random bits.
  double uniform() noexcept { return static_cast<double>((*this)() >> 11) * 0x1.0p-53; }

  /// Uniform double in [low, high) (low itself when low == high). Throws InvalidArgument, naming both bounds and
  /// before drawing (the stream does not advance), unless low and high are finite, low <= high and high - low does
  /// not overflow; the check is one subtraction and two compares (docs/concepts.md).
  double uniform(double low, double high) {
    const double width = high - low;  // NaN for a NaN bound or inf - inf, +-inf for one infinite bound or overflow
    if (!(width >= 0.0 && width <= std::numeric_limits<double>::max())) [[unlikely]] {
      detail::bad_uniform_range(low, high);
    }
    return low + width * uniform();
  }

  /// Uniform integer in [0, n), unbiased (Lemire's multiply-and-reject). Requires n > 0.
  std::uint64_t uniform_index(std::uint64_t n) {
    require(n > 0, "uniform_index: n must be positive, got ", n);
    detail::uint128 m = static_cast<detail::uint128>((*this)()) * n;
    auto low = static_cast<std::uint64_t>(m);
    if (low < n) {
      const std::uint64_t threshold = (0 - n) % n;
      while (low < threshold) {
        m = static_cast<detail::uint128>((*this)()) * n;
        low = static_cast<std::uint64_t>(m);
      }
    }
    return static_cast<std::uint64_t>(m >> 64);
  }

  /// Standard normal draw (Marsaglia's polar method; the second variate of each pair is kept).
  double normal() noexcept {
    if (has_spare_normal_) {
      has_spare_normal_ = false;
      return spare_normal_;
    }
    double u = 0.0, v = 0.0, s = 0.0;
    do {
      u = 2.0 * uniform() - 1.0;
      v = 2.0 * uniform() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double factor = std::sqrt(-2.0 * std::log(s) / s);
    spare_normal_ = v * factor;
    has_spare_normal_ = true;
    return u * factor;
  }

  /// Normal draw with the given mean and standard deviation (mean itself when stddev == 0). Throws
  /// InvalidArgument, naming both, before drawing unless mean is finite and stddev finite and >= 0.
  double normal(double mean, double stddev) {
    if (!(std::abs(mean) <= std::numeric_limits<double>::max() && stddev >= 0.0 &&
          stddev <= std::numeric_limits<double>::max())) [[unlikely]] {
      detail::bad_normal_parameters(mean, stddev);
    }
    return mean + stddev * normal();
  }

  /// The generator of stream `stream` derived from this generator's seed (not from its current state):
  /// `Generator(s).split(i)` is the same for every call, and streams i != j are statistically independent.
  /// Use it to give each environment copy, worker or evaluation episode its own reproducible stream.
  [[nodiscard]] Generator split(std::uint64_t stream) const noexcept {
    std::uint64_t sm = seed_ ^ 0xD1B54A32D192ED03ULL;
    const std::uint64_t base = detail::splitmix64(sm);
    std::uint64_t mix = base + 0x9E3779B97F4A7C15ULL * (stream + 1);
    return Generator(detail::splitmix64(mix));
  }

  /// A child generator seeded from this stream's next output (advances this generator).
  [[nodiscard]] Generator spawn() noexcept { return Generator((*this)()); }

 private:
  std::uint64_t state_[4]{};
  std::uint64_t seed_ = 0;
  double spare_normal_ = 0.0;
  bool has_spare_normal_ = false;
};

}  // namespace dial
