// Writes the seed corpora of the fuzz harnesses: fuzz-seeds <folder> (re)creates <folder>/text,
// <folder>/parameters and <folder>/demonstrations, each holding small valid inputs of its harness (the last one
// stays empty without HDF5).
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>
#include <vector>

#include "dial/algorithms/baselines/merl.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/logistic_constraint.hpp"
#include "dial/nn/serialization.hpp"
#include "fuzz_file.hpp"
#include "fuzz_models.hpp"
#ifdef DIAL_HAVE_HDF5
#include "dial/io/demonstrations.hpp"
#endif

namespace fs = std::filesystem;

namespace {

void write(const fs::path& path, const std::string& bytes) { dial_fuzz::write_file(path.string(), bytes); }

std::string read(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// A parameter-file seed: the loader's selector byte, then the saved file without its 8-byte checksum.
void parameter_seed(const fs::path& folder, const char* name, dial_fuzz::Loader loader, const fs::path& saved) {
  std::string bytes = read(saved);
  bytes.resize(bytes.size() - 8);
  write(folder / name, std::string(1, static_cast<char>(loader)) + bytes);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz-seeds <folder>\n";
    return 2;
  }
  try {
    const fs::path root = argv[1];
    // Fresh folders: libFuzzer adds the inputs it finds to its corpus, and the tests start from the seeds alone.
    for (const char* sub : {"text", "parameters", "demonstrations"}) {
      fs::remove_all(root / sub);
      fs::create_directories(root / sub);
    }

    const fs::path text = root / "text";
    write(text / "json", std::string(1, '\0') + R"({"a": [1, -2.5e3, "x\u00e9\n", true, null], "b": {"c": 1e-300}})");
    write(text / "csv", std::string(1, '\1') + "step,RR,\"C,R\"\r\n1,2.5,nan\r\n2,-inf,+3\r\n");
    write(text / "map", std::string(1, '\2') + "i,j,x,y,frequency\n0,0,0.5,0.5,1\n1,0,1.5,0.5,2\n0,1,0.5,1.5,3\n"
                                               "1,1,1.5,1.5,4\n");
    write(text / "number", std::string(1, '\3') + "-1.25e-300");

    const fs::path parameters = root / "parameters";
    const fs::path scratch = parameters / "scratch.dialparm";
    dial::Generator gen(3);
    {
      dial::constraint::BetaConstraintConfig config;
      config.hidden = {3};
      dial::constraint::BetaConstraint(2, config, gen).save(scratch.string());
      parameter_seed(parameters, "beta", dial_fuzz::Loader::beta_constraint, scratch);
    }
    {
      dial::constraint::LogisticConstraintConfig config;
      config.hidden = {3};
      dial::constraint::LogisticConstraint(2, config, gen).save(scratch.string());
      parameter_seed(parameters, "logistic", dial_fuzz::Loader::logistic_constraint, scratch);
      parameter_seed(parameters, "mecl", dial_fuzz::Loader::mecl_constraint, scratch);
    }
    dial::nn::save_parameters(scratch.string(), dial_fuzz::make_policy<double>());
    parameter_seed(parameters, "policy", dial_fuzz::Loader::policy, scratch);
    dial::nn::save_parameters(scratch.string(), dial_fuzz::make_value_function());
    parameter_seed(parameters, "value", dial_fuzz::Loader::value_function, scratch);
    {
      dial::algorithms::baselines::RewardModelConfig config;
      config.hidden = {3};
      dial::algorithms::baselines::RewardModel(2, config, gen).save(scratch.string());
      parameter_seed(parameters, "reward", dial_fuzz::Loader::reward_model, scratch);
    }
    dial::algorithms::baselines::save_observation_normalizer(scratch.string(), dial::rl::ObservationNormalizer(3));
    parameter_seed(parameters, "normalizer", dial_fuzz::Loader::observation_normalizer, scratch);
    fs::remove(scratch);

#ifdef DIAL_HAVE_HDF5
    std::vector<dial::Trajectory> demos;
    for (int e = 0; e < 2; ++e) {
      dial::Trajectory t;
      const dial::Index n = 3 + e;
      t.observations = dial::Matrix::Constant(n + 1, 2, 0.5 + e);
      t.actions = dial::Matrix::Constant(n, 1, -0.25);
      t.rewards = dial::Vector::Constant(n, 1.0);
      t.costs = dial::Matrix::Zero(n, 1);
      t.terminations.assign(static_cast<std::size_t>(n), 0);
      t.truncations.assign(static_cast<std::size_t>(n), 0);
      t.truncations.back() = 1;
      demos.push_back(t);
    }
    dial::io::save_demonstrations((root / "demonstrations" / "two_episodes.hdf5").string(), demos);
#endif
  } catch (const std::exception& e) {
    std::cerr << "fuzz-seeds: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
