// libFuzzer harness of the parameter-file loaders (nn/serialization.hpp format). The first byte picks the loader;
// the rest is the file body, to which the harness appends its valid FNV-1a checksum, so that the parser behind the
// checksum is what gets fuzzed. Every loader must return or raise dial::Error.
#include <cstddef>
#include <cstdint>
#include <string>

#include "dial/algorithms/baselines/mecl.hpp"
#include "dial/algorithms/baselines/merl.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/logistic_constraint.hpp"
#include "dial/core/error.hpp"
#include "dial/nn/serialization.hpp"
#include "fuzz_file.hpp"
#include "fuzz_models.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::string body(dial_fuzz::as_text(data + 1, size - 1));
  std::string bytes = body;
  dial::nn::detail::put<std::uint64_t>(bytes, dial::nn::detail::fnv1a(body));
  static const dial_fuzz::InputFile file("parameters");
  const std::string& path = file.write(bytes);
  namespace base = dial::algorithms::baselines;
  try {
    switch (static_cast<dial_fuzz::Loader>(data[0] % dial_fuzz::kLoaders)) {
      case dial_fuzz::Loader::beta_constraint:
        (void)dial::constraint::BetaConstraint::load(path);
        break;
      case dial_fuzz::Loader::logistic_constraint:
        (void)dial::constraint::LogisticConstraint::load(path);
        break;
      case dial_fuzz::Loader::policy: {
        auto policy = dial_fuzz::make_policy<double>();
        dial::nn::load_parameters(path, policy);
        auto single = dial_fuzz::make_policy<float>();
        dial::nn::load_parameters(path, single);
        break;
      }
      case dial_fuzz::Loader::value_function: {
        auto value = dial_fuzz::make_value_function();
        dial::nn::load_parameters(path, value);
        break;
      }
      case dial_fuzz::Loader::reward_model:
        (void)base::RewardModel::load(path);
        break;
      case dial_fuzz::Loader::mecl_constraint:
        (void)base::MeclConstraint::load(path);
        break;
      case dial_fuzz::Loader::observation_normalizer:
        (void)base::load_observation_normalizer(path);
        break;
    }
  } catch (const dial::Error&) {
  }
  return 0;
}
