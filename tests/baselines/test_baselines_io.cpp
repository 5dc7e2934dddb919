// Parameter files of the MERL baseline: RewardModel save/load (bit-exact round trip; corrupted, truncated,
// missing and foreign files raise dial::IoError naming the file) and the observation statistics MerlTL takes
// from MerlIL (mean, standard deviation and count restored; later updates match the original's).
#include <catch2/catch.hpp>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

#include "dial/algorithms/baselines/merl.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/nn/serialization.hpp"
#include "temp_path.hpp"

namespace {

using Catch::Matchers::Contains;
using dial::Index;
using dial::Matrix;
using dial::Vector;
namespace base = dial::algorithms::baselines;

// A file in this process's own temporary folder, removed with the folder when the test process exits.
std::string temp_path(const std::string& name) {
  static const dial_test::TempDir dir("baselines-io");
  return dir.file(name);
}

Matrix uniform_rows(dial::Generator& gen, Index n, Index d) {
  Matrix m(n, d);
  for (Index i = 0; i < n; ++i) {
    for (Index j = 0; j < d; ++j) m(i, j) = gen.uniform(-1.0, 1.0);
  }
  return m;
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace

TEST_CASE("MERL RewardModel: save/load round trip is bit-exact, corrupt files raise IoError", "[baselines]") {
  dial::Generator gen(5);
  base::RewardModelConfig config;
  config.hidden = {8, 6};
  config.optimizer.learning_rate = 3e-3;
  config.l2_weight = 0.02;
  config.weight_kl_bound = 7.0;
  config.max_batch = 16;
  base::RewardModel model(3, config, gen);
  // A few updates so the parameters are not the initial ones.
  const Matrix expert = uniform_rows(gen, 20, 3), nominal = uniform_rows(gen, 30, 3);
  const std::vector<dial::RolloutBuffer::View> views{{0, 10}, {10, 20}};
  model.begin_epoch(nominal);
  for (int i = 0; i < 3; ++i) (void)model.update(expert, nominal, views);

  const std::string path = temp_path("reward.dialparm");
  model.save(path);
  const base::RewardModel loaded = base::RewardModel::load(path);
  CHECK(loaded.network().parameters() == model.network().parameters());
  CHECK(loaded.input_dim() == 3);
  CHECK(loaded.config().hidden == config.hidden);
  CHECK(loaded.config().optimizer.learning_rate == 3e-3);
  CHECK(loaded.config().l2_weight == 0.02);
  CHECK(loaded.config().weight_kl_bound == 7.0);
  CHECK(loaded.config().max_batch == 16);
  const Matrix rows = uniform_rows(gen, 40, 3);  // more rows than max_batch: chunked evaluation
  Vector expected(40), got(40);
  model.reward(rows, expected);
  loaded.reward(rows, got);
  CHECK(got == expected);

  const std::string bytes = read_bytes(path);
  std::string flipped = bytes;
  flipped[bytes.size() / 2] = static_cast<char>(flipped[bytes.size() / 2] ^ 0x20);
  write_bytes(temp_path("reward-flipped.dialparm"), flipped);
  CHECK_THROWS_AS(base::RewardModel::load(temp_path("reward-flipped.dialparm")), dial::IoError);
  CHECK_THROWS_WITH(base::RewardModel::load(temp_path("reward-flipped.dialparm")),
                    Contains("corrupt") && Contains("reward-flipped.dialparm"));
  write_bytes(temp_path("reward-truncated.dialparm"), bytes.substr(0, bytes.size() - 50));
  CHECK_THROWS_AS(base::RewardModel::load(temp_path("reward-truncated.dialparm")), dial::IoError);
  CHECK_THROWS_AS(base::RewardModel::load(temp_path("reward-missing.dialparm")), dial::IoError);
  // A valid parameter file of something else (a row normalisation) has no reward blocks.
  dial::nn::write_parameter_file(temp_path("reward-foreign.dialparm"), {{"normalization.mean", {0.0, 1.0}}});
  CHECK_THROWS_WITH(base::RewardModel::load(temp_path("reward-foreign.dialparm")), Contains("reward_model.layout"));
  // A reward file with two outputs or a non-finite parameter is refused.
  auto blocks = dial::nn::read_parameter_file(path);
  for (auto& b : blocks) {
    if (b.name == "reward_model.parameters") b.values[3] = std::numeric_limits<double>::quiet_NaN();
  }
  dial::nn::write_parameter_file(temp_path("reward-nan.dialparm"), blocks);
  CHECK_THROWS_AS(base::RewardModel::load(temp_path("reward-nan.dialparm")), dial::IoError);
  blocks = dial::nn::read_parameter_file(path);
  for (auto& b : blocks) {
    if (b.name == "reward_model.layout") b.values[3] = 2.0;  // widths 3, 8, 6, 1 -> output width 2
  }
  dial::nn::write_parameter_file(temp_path("reward-two-outputs.dialparm"), blocks);
  CHECK_THROWS_WITH(base::RewardModel::load(temp_path("reward-two-outputs.dialparm")), Contains("outputs"));
  // A layout far larger than its parameter block is refused before the model (and its workspace of max_batch
  // rows) is built: found by fuzzing (tests/fuzz), where a 332-byte file made load() allocate 2.95 GB first.
  blocks = dial::nn::read_parameter_file(path);
  for (auto& b : blocks) {
    if (b.name == "reward_model.layout") b.values[0] = 90112.0;  // widths 90112, 8, 6, 1: 720,965 parameters
  }
  dial::nn::write_parameter_file(temp_path("reward-huge-layout.dialparm"), blocks);
  CHECK_THROWS_WITH(base::RewardModel::load(temp_path("reward-huge-layout.dialparm")),
                    Contains("reward_model.parameters") && Contains("its layout needs 720965"));
}

TEST_CASE("MERL observation statistics: save/load restores mean, m2 and count exactly", "[baselines]") {
  dial::Generator gen(9);
  dial::rl::ObservationNormalizer original(3);
  for (int b = 0; b < 4; ++b) {
    Matrix rows = uniform_rows(gen, 250 + b, 3);
    rows.col(1) = rows.col(1) * 5.0 + Vector::Constant(rows.rows(), 2.0);
    original.update(rows);
  }
  const std::string path = temp_path("normalizer.dialparm");
  base::save_observation_normalizer(path, original);
  const auto saved = original;
  auto loaded = base::load_observation_normalizer(path);
  CHECK(loaded.count() == original.count());
  CHECK(loaded.mean() == original.mean());
  CHECK(loaded.m2() == original.m2());
  CHECK(loaded.stddev() == original.stddev());
  // The next update weighs the new rows as the original does, to the last bit.
  const Matrix more = uniform_rows(gen, 100, 3);
  original.update(more);
  loaded.update(more);
  CHECK(loaded.mean() == original.mean());
  CHECK(loaded.m2() == original.m2());
  CHECK(loaded.count() == original.count());

  // A file written before the m2 block existed is restored from its stddev block, up to rounding.
  auto blocks = dial::nn::read_parameter_file(path);
  blocks.erase(std::remove_if(blocks.begin(), blocks.end(),
                              [](const dial::nn::ParameterBlock& b) { return b.name == "observation_normalizer.m2"; }),
               blocks.end());
  REQUIRE(blocks.size() == 3);
  dial::nn::write_parameter_file(temp_path("normalizer-old.dialparm"), blocks);
  const auto old_format = base::load_observation_normalizer(temp_path("normalizer-old.dialparm"));
  CHECK(old_format.count() == saved.count());
  CHECK(old_format.mean() == saved.mean());
  for (Index j = 0; j < 3; ++j) {
    CHECK(old_format.m2()(j) == Approx(saved.m2()(j)).epsilon(1e-10));
    CHECK(old_format.stddev()(j) == Approx(saved.stddev()(j)).epsilon(1e-12));
  }
  // An m2 block of the wrong size, or a negative m2, is rejected with the path.
  blocks = dial::nn::read_parameter_file(path);
  for (auto& b : blocks) {
    if (b.name == "observation_normalizer.m2") b.values.pop_back();
  }
  dial::nn::write_parameter_file(temp_path("normalizer-short-m2.dialparm"), blocks);
  CHECK_THROWS_WITH(base::load_observation_normalizer(temp_path("normalizer-short-m2.dialparm")),
                    Contains("inconsistent") && Contains("normalizer-short-m2.dialparm"));
  blocks = dial::nn::read_parameter_file(path);
  for (auto& b : blocks) {
    if (b.name == "observation_normalizer.m2") b.values[1] = -1.0;
  }
  dial::nn::write_parameter_file(temp_path("normalizer-negative-m2.dialparm"), blocks);
  CHECK_THROWS_WITH(base::load_observation_normalizer(temp_path("normalizer-negative-m2.dialparm")),
                    Contains("m2(1)") && Contains("-1") && Contains("normalizer-negative-m2.dialparm"));

  // Never updated: count 0, unit stddev.
  base::save_observation_normalizer(path, dial::rl::ObservationNormalizer(2));
  const auto fresh = base::load_observation_normalizer(path);
  CHECK(fresh.count() == 0.0);
  CHECK(fresh.stddev() == Vector::Ones(2));

  dial::nn::write_parameter_file(temp_path("normalizer-bad.dialparm"),
                                 {{"observation_normalizer.mean", {0.0}},
                                  {"observation_normalizer.stddev", {1.0}},
                                  {"observation_normalizer.count", {2.5}}});
  CHECK_THROWS_WITH(base::load_observation_normalizer(temp_path("normalizer-bad.dialparm")),
                    Contains("count") && Contains("normalizer-bad.dialparm"));
  std::string bytes = read_bytes(path);
  bytes[bytes.size() / 3] = static_cast<char>(bytes[bytes.size() / 3] ^ 0x01);
  write_bytes(temp_path("normalizer-flipped.dialparm"), bytes);
  CHECK_THROWS_AS(base::load_observation_normalizer(temp_path("normalizer-flipped.dialparm")), dial::IoError);
}

TEST_CASE("ObservationNormalizer::restore takes back a state exactly and rejects a bad one naming the value",
          "[baselines]") {
  using dial::rl::ObservationNormalizer;
  dial::Generator gen(4);
  ObservationNormalizer a(2);
  a.update(uniform_rows(gen, 37, 2));
  auto b = ObservationNormalizer::restore(a.mean(), a.m2(), a.count());
  const Matrix rows = uniform_rows(gen, 11, 2);
  a.update(rows);
  b.update(rows);
  CHECK(b.mean() == a.mean());
  CHECK(b.m2() == a.m2());
  CHECK(b.count() == a.count());
  const auto fresh = ObservationNormalizer::restore(Vector::Zero(3), Vector::Zero(3), 0.0);
  CHECK(fresh.stddev() == Vector::Ones(3));

  const Vector mean = Vector::Constant(2, 0.5), m2 = Vector::Constant(2, 2.0);
  CHECK_THROWS_WITH(ObservationNormalizer::restore(Vector(), Vector(), 1.0), Contains("at least one"));
  CHECK_THROWS_AS(ObservationNormalizer::restore(mean, Vector::Ones(3), 4.0), dial::DimensionError);
  CHECK_THROWS_WITH(ObservationNormalizer::restore(mean, m2, 2.5), Contains("count") && Contains("2.5"));
  CHECK_THROWS_WITH(ObservationNormalizer::restore(mean, m2, -1.0), Contains("count") && Contains("-1"));
  Vector bad_mean = mean;
  bad_mean(1) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(ObservationNormalizer::restore(bad_mean, m2, 4.0), Contains("mean(1)") && Contains("nan"));
  Vector bad_m2 = m2;
  bad_m2(0) = -0.25;
  CHECK_THROWS_WITH(ObservationNormalizer::restore(mean, bad_m2, 4.0), Contains("m2(0)") && Contains("-0.25"));
  CHECK_THROWS_WITH(ObservationNormalizer::restore(mean, m2, 0.0), Contains("count 0"));
}
