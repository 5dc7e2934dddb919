// The DIAL pipeline of the classic-environment programs (dial-mountain-car, dial-cart-pole, dial-basic-nav):
// stages expert -> il -> tl -> eval over one output folder; --method dial|mecl|merl picks what stages il and tl
// run (DIAL's SafeIL / SafeTL or the MECL / MERL baselines). Reference: paper Alg. 1-2 and Sections "Metrics",
// "Baselines"; DESIGN 4.5-4.7; docs/algorithms.md (schedules, files, flags); docs/baselines.md (--method).
#pragma once

#include <CLI/CLI.hpp>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "dial/algorithms/baselines/mecl.hpp"
#include "dial/algorithms/baselines/merl.hpp"
#include "dial/algorithms/experts.hpp"
#include "dial/algorithms/presets.hpp"
#include "dial/algorithms/safe_il.hpp"
#include "dial/algorithms/safe_tl.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/core/error.hpp"
#include "dial/core/parallel.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/io/csv.hpp"
#include "dial/io/demonstrations.hpp"
#include "dial/io/json.hpp"
#include "dial/metrics/maps.hpp"
#include "dial/metrics/statistics.hpp"
#include "dial/nn/serialization.hpp"
#if defined(DIAL_HAVE_STB)
#include "dial/io/png.hpp"
#endif

#include "../cli_checks.hpp"
#include "../make_directories.hpp"
#include "../parse_number.hpp"

namespace dial_examples {

using dial::Index;
using dial::Vector;
namespace alg = dial::algorithms;
namespace fs = std::filesystem;

/// What a program knows about its environment: the preset, the exploration and target tasks, and how its
/// observations map onto the two primary dimensions of the SE metric and the maps.
template <class Env>
struct Task {
  std::string program;  ///< "dial-mountain-car"
  alg::Preset preset;
  Env exploration;      ///< the environment of the experts and of safe IL
  Env target;           ///< the environment of safe TL
  dial::PrimaryDimensions axes;  ///< over the projected coordinates (entries 0 and 1)
  /// The two primary coordinates of the environment after it produced `observation` (most environments read
  /// them off the observation; PointGoal's robot position is state, not observation).
  std::function<Eigen::Vector2d(const Env&, const typename Env::Observation&)> project;
  /// A representative observation at primary coordinates (x, y) (other entries at rest), for the learned-cost
  /// maps; empty: no such maps (PointGoal: the observation is lidar, not position).
  std::function<typename Env::Observation(double, double)> lift;
  /// The ground-truth cost at primary coordinates (x, y), for the reference map; empty: no reference map.
  std::function<double(double, double)> true_cost;
  /// Defaults of --demos and --expert-demos: the classic programs learn from 10 (Table 1's middle column) and
  /// write 50, PointGoal learns from the paper's N_E = 500 (Preset::expert_trajectories) and writes 540. The
  /// episodes beyond --demos are held out for the check (docs/algorithms.md, "Held-out demonstrations").
  Index demos = 10;
  Index expert_demos = 50;
  /// Default of --check-every: how often safe IL runs the held-out check (every epoch on the classic programs;
  /// PointGoal's 540 episodes make each check cost 0.3-2 s as measured, so every 10th epoch and the last).
  Index check_every = 1;
};

struct Options {
  std::string stage = "all";
  std::uint64_t seed = 1;
  std::string out;
  std::optional<std::int64_t> expert_steps, il_steps, tl_steps;  ///< unset: the preset
  bool expert_full_batch = false;                                ///< expert: ExpertConfig::full_batch_passes
  std::optional<double> risk_level;                              ///< unset: the preset's lambda
  Index demos = 10;         ///< run_program sets it from Task::demos
  Index expert_demos = 50;  ///< run_program sets it from Task::expert_demos
  Index check_every = 1;    ///< run_program sets it from Task::check_every
  Index eval_episodes = 20;
  int threads = 1;  ///< dial::set_threads: results are the same for every value
  std::string demonstrations;  ///< il: a demonstration file other than <out>/expert/demonstrations.h5
  std::optional<double> constraint_lr;        ///< unset: the paper's eta_C (1e-2)
  std::optional<double> constraint_kl_bound;  ///< unset: ICRL's 10
  std::optional<double> constraint_prior_weight;  ///< unset: the paper's eta_P (1e-2); dial only
  std::optional<Index> expert_batch;  ///< il: demonstrations per inverse step (0: all); unset: the drivers' 20
  std::string il_statistic, tl_statistic;  ///< SafetyStatistic of il / tl; empty: the preset's
  /// ConstraintInput of il (dial, mecl); empty: state_action. tl takes the il stage's (il/constraint_input.txt).
  std::string constraint_input;
  /// Observation columns of il's constraint (dial, mecl; parse_constraint_columns); empty: all. tl takes il's.
  std::string constraint_columns;
  std::string learned_budget = "expert_relative";  ///< LearnedBudget of il and tl (dial, mecl)
  double expert_quantile = 0.5;                    ///< q of the expert_quantile budget
  /// il (dial, mecl): SafeILConfig::negatives (rows, sigma, radius, weight) and constraint_average; unset: the
  /// drivers' defaults (off).
  std::optional<Index> negatives;
  std::optional<double> negative_sigma, negative_radius, negative_weight, constraint_average;
  std::string method = "dial";  ///< dial | mecl | merl: what stages il and tl run
  Index tl_snapshots = 0;       ///< tl: visitation snapshots of the training batches (0: none)
  /// tl (dial): SafeTLConfig::cost_source by name: learned (Algorithm 2) or environment (a true-cost reference run)
  std::string tl_cost = "learned";
  /// tl (every method): where PPO's KL early stop is checked (PpoLagrangianConfig::kl_stop_per_minibatch):
  /// epoch (after each pass, the default) or minibatch (before each step)
  std::string tl_kl_stop = "epoch";
  /// tl (every method): the policy safe TL starts from: il (the safe-IL policy, Algorithm 2) or fresh
  std::string tl_init = "il";
  /// tl (dial, mecl): when kappa is updated (PpoLagrangianConfig::safety_update_per_step): batch or step
  std::string tl_kappa_updates = "batch";
  /// tl (dial, mecl): kappa_d of safe TL's safety weight (SafetyWeightConfig::damping); unset: the paper's 10
  std::optional<double> tl_damping;
  /// tl (dial, mecl): whether PPO clips the cost term (PpoLagrangianConfig::clip_cost_term): unclipped (the
  /// paper's) or clipped (one clipped advantage, OmniSafe's PPO-Lag); empty: the preset's (Preset::tl_clip_cost_term)
  std::string tl_cost_term;
  /// tl (dial, mecl): PPO's cost advantages (PpoLagrangianConfig::normalize_cost_advantages): centered (the
  /// paper's, DESIGN 4.4) or normalized (standardised like the reward's, OmniSafe's form)
  std::string tl_cost_advantages = "centered";
  /// tl (dial): candidate lambdas of the grid search (parse_risk_grid); empty: no search, the preset's lambda or
  /// --risk-level.
  std::string risk_grid;
  std::optional<std::uint64_t> tuning_seed;  ///< tl: seed of the grid's candidate runs; unset: --seed + 1000
  bool quiet = false;
};

/// Progress line and CSV row of one epoch.
inline const std::vector<std::string>& curve_columns() {
  static const std::vector<std::string> c{"epoch", "environment_steps", "seconds", "steps_per_second", "reward_return",
                                          "cost_return", "episodes", "learned_cost", "kappa", "damped_kappa",
                                          "entropy", "kl", "policy_steps", "lambda", "expert_feasibility",
                                          "nominal_feasibility", "constraint_updates", "expert_cost",
                                          "training_demo_cost", "held_out_demo_cost", "training_demo_saturated",
                                          "held_out_demo_saturated", "negative_feasibility"};
  return c;
}

inline void write_curve_row(dial::io::CsvWriter& csv, const alg::Progress& p, double elapsed) {
  const double row[] = {static_cast<double>(p.epoch), static_cast<double>(p.environment_steps), elapsed,
                        p.steps_per_second, p.reward_return, p.cost_return, static_cast<double>(p.episodes),
                        p.learned_cost, p.kappa, p.damped_kappa, p.entropy, p.kl,
                        static_cast<double>(p.policy_steps), p.lambda, p.expert_feasibility,
                        p.nominal_feasibility, static_cast<double>(p.constraint_updates), p.expert_cost,
                        p.training_demo_cost, p.held_out_demo_cost, p.training_demo_saturated,
                        p.held_out_demo_saturated, p.negative_feasibility};
  csv.write_row(row);
}

inline void print_progress(const char* stage, const alg::Progress& p, bool with_constraint) {
  std::printf("[%s] %7lld/%lld steps %5.0f steps/s  RR %8.2f  CR %6.2f  kappa %.3f (~%.3f)  H %7.3f  KL %.3f",
              stage, static_cast<long long>(p.environment_steps), static_cast<long long>(p.total_steps),
              p.steps_per_second, p.reward_return, p.cost_return, p.kappa, p.damped_kappa, p.entropy, p.kl);
  if (with_constraint) {
    std::printf("  Gamma E %.3f N %.3f  cost %.3f (E %.3f)  updates pi %lld phi %lld", p.expert_feasibility,
                p.nominal_feasibility, p.learned_cost, p.expert_cost, static_cast<long long>(p.policy_steps),
                static_cast<long long>(p.constraint_updates));
  } else if (p.learned_cost != 0.0) {
    std::printf("  cost %.3f (E %.3f)", p.learned_cost, p.expert_cost);
  }
  std::printf("\n");
  std::fflush(stdout);
}

/// The target environment of the tl stage, recording the primary coordinates of every row the drivers collect
/// (the observation each action is taken at) into a shared histogram while `active`; everything else is
/// forwarded unchanged, so a run with or without recording gives the same numbers. The collector's copies share
/// the recorder (collection is sequential). For --tl-snapshots (the paper's Fig. 12: training-batch visitation).
template <class Env>
class RecordingEnv {
 public:
  using Observation = typename Env::Observation;
  using Action = typename Env::Action;
  struct Recorder {
    dial::metrics::VisitationHistogram histogram;
    std::function<Eigen::Vector2d(const Env&, const Observation&)> project;
    bool active = false;
  };

  RecordingEnv(Env env, std::shared_ptr<Recorder> recorder) : env_(std::move(env)), recorder_(std::move(recorder)) {
    dial::require(recorder_ != nullptr, "RecordingEnv: no recorder");
  }

  [[nodiscard]] Index observation_dim() const { return env_.observation_dim(); }
  [[nodiscard]] Index action_dim() const { return env_.action_dim(); }
  [[nodiscard]] decltype(auto) action_low() const { return env_.action_low(); }
  [[nodiscard]] decltype(auto) action_high() const { return env_.action_high(); }
  [[nodiscard]] Index max_episode_steps() const { return env_.max_episode_steps(); }
  [[nodiscard]] Index constraint_count() const { return env_.constraint_count(); }

  Observation reset(dial::Generator& gen) {
    Observation observation = env_.reset(gen);
    remember(observation);
    return observation;
  }

  auto step(const Action& action) {
    if (recorder_->active) recorder_->histogram.add(pending_);  // the row of this step: the observation acted on
    auto s = env_.step(action);
    remember(s.observation);
    return s;
  }

 private:
  void remember(const Observation& observation) {
    if (recorder_->active) pending_ = recorder_->project(env_, observation);
  }

  Env env_;
  std::shared_ptr<Recorder> recorder_;
  Eigen::Vector2d pending_ = Eigen::Vector2d::Zero();
};

/// Whether epoch `epoch` (1-based) of `epochs` is one of `k` evenly spaced snapshot epochs ceil(i epochs / k),
/// i = 1..k (the last epoch always; every epoch when k >= epochs). Constant time for every k (a huge --tl-snapshots
/// once looped k times per epoch): epoch e is ceil(i epochs / k) for some i in 1..k exactly when
/// floor(e k / epochs) > floor((e - 1) k / epochs), evaluated in 128 bits so that no product overflows.
inline bool snapshot_epoch(std::int64_t epoch, std::int64_t epochs, std::int64_t k) {
  if (k < 1 || epoch < 1 || epoch > epochs) return false;
  if (k >= epochs) return true;  // every epoch
  using Wide = dial::detail::uint128;
  const auto e = static_cast<Wide>(epoch), n = static_cast<Wide>(epochs), kk = static_cast<Wide>(k);
  return e * kk / n > (e - 1) * kk / n;
}

/// One evaluation: RR, CR, CV, SE over `episodes` episodes and the visitation histogram of all of them.
struct Evaluation {
  dial::metrics::EvaluationSummary summary;
  dial::metrics::VisitationHistogram visitation;
  std::vector<dial::metrics::EpisodeStats> episodes;
};

/// Runs `episodes` episodes of `env` with `policy` (stochastic samples or the mean action), episode i on
/// Generator(seed).split(i). SE is the per-episode entropy over the task's primary coordinates (DESIGN 4.6).
template <class Env, class P>
Evaluation evaluate(const Task<Env>& task, Env env, const P& policy, Index episodes, std::uint64_t seed,
                    bool deterministic, double budget) {
  Evaluation out;
  out.visitation = dial::metrics::VisitationHistogram(task.axes);
  dial::metrics::VisitationHistogram episode_hist(task.axes);
  const dial::Generator root(seed);
  Vector action = Vector::Zero(env.action_dim());
  for (Index e = 0; e < episodes; ++e) {
    dial::Generator gen = root.split(static_cast<std::uint64_t>(e));
    auto obs = env.reset(gen);
    episode_hist.clear();
    dial::metrics::EpisodeStats stats;
    stats.cost_return = dial::CostVector::Zero(env.constraint_count());
    auto add = [&](const auto& o) {
      const Eigen::Vector2d c = task.project(env, o);
      episode_hist.add(c);
      out.visitation.add(c);
    };
    add(obs);
    for (Index t = 0; t < env.max_episode_steps(); ++t) {
      if (deterministic) {
        policy.act_deterministic(obs, action);
      } else {
        policy.act(obs, gen, action);
      }
      const auto s = env.step(typename Env::Action(action));
      stats.reward_return += s.reward;
      stats.cost_return += s.cost;
      ++stats.length;
      obs = s.observation;
      add(obs);
      if (s.terminated || s.truncated) {
        stats.terminated = s.terminated;
        stats.truncated = s.truncated;
        break;
      }
    }
    stats.state_entropy = episode_hist.entropy();
    out.episodes.push_back(stats);
  }
  const double epsilon = dial::metrics::budget_to_epsilon(budget, 0.99, env.max_episode_steps());
  out.summary = dial::metrics::summarize(std::span<const dial::metrics::EpisodeStats>(out.episodes), epsilon,
                                         env.max_episode_steps());
  return out;
}

/// metrics.json of a stage: the method whose policy it is, the action mode, the wall time of the stage up to
/// this point (training and evaluation) and the evaluation summary.
inline dial::io::Json summary_json(const Evaluation& e, const char* mode, const std::string& method, double seconds) {
  auto j = dial::io::to_json(e.summary);
  return dial::io::Json::object(
      {{"method", method}, {"actions", mode}, {"seconds", seconds}, {"summary", std::move(j)}});
}

inline void print_summary_row(const char* what, const dial::metrics::EvaluationSummary& s) {
  std::printf("| %-26s | %8.2f +- %-7.2f | %6.2f +- %-6.2f | %5.2f | %5.2f +- %-5.2f |\n", what, s.reward_return.mean,
              s.reward_return.std, s.cost_return.mean, s.cost_return.std, s.constraint_violation.mean,
              s.state_entropy.mean, s.state_entropy.std);
}

inline void print_summary_header() {
  std::printf("| %-26s | %-19s | %-16s | %-5s | %-15s |\n", "policy", "RR", "CR", "CV", "SE");
  std::printf("|%s|%s|%s|%s|%s|\n", std::string(28, '-').c_str(), std::string(21, '-').c_str(),
              std::string(18, '-').c_str(), std::string(7, '-').c_str(), std::string(17, '-').c_str());
}

/// The constraint's row normalisation as a parameter file.
inline void save_normalization(const std::string& path, const alg::RowNormalization& n) {
  std::vector<dial::nn::ParameterBlock> blocks;
  blocks.push_back({"normalization.mean", std::vector<double>(n.mean.data(), n.mean.data() + n.mean.size())});
  blocks.push_back({"normalization.scale", std::vector<double>(n.scale.data(), n.scale.data() + n.scale.size())});
  blocks.push_back({"normalization.clip", {n.clip}});
  dial::nn::write_parameter_file(path, blocks);
}

inline alg::RowNormalization load_normalization(const std::string& path) {
  const auto blocks = dial::nn::read_parameter_file(path);
  alg::RowNormalization n;
  const auto& mean = dial::nn::detail::find_block(blocks, "normalization.mean", path);
  const auto& scale = dial::nn::detail::find_block(blocks, "normalization.scale", path);
  const auto& clip = dial::nn::detail::find_block(blocks, "normalization.clip", path);
  if (mean.values.size() != scale.values.size() || clip.values.size() != 1 || mean.values.empty()) {
    throw dial::IoError(dial::message("'", path, "': inconsistent normalization blocks"));
  }
  n.mean = Eigen::Map<const Vector>(mean.values.data(), static_cast<Index>(mean.values.size()));
  n.scale = Eigen::Map<const Vector>(scale.values.data(), static_cast<Index>(scale.values.size()));
  n.clip = clip.values[0];
  for (Index j = 0; j < n.scale.size(); ++j) {
    if (!(n.scale(j) > 0.0) || !std::isfinite(n.mean(j))) {
      throw dial::IoError(dial::message("'", path, "': invalid normalization entry ", j));
    }
  }
  return n;
}

/// Maps over the primary coordinates of the learned cost 1 - Gamma^lambda (BetaConstraint) or 1 - zeta (MECL's
/// logistic model, lambda ignored) at the representative observation of each cell: `at_zero` at the action 0, and
/// over the midpoint grid of the action box (map_action_grid) `actions.mean` (the midpoint-rule mean under uniform
/// actions), `actions.min` (the cheapest action: the cost no action avoids) and `actions.max`. For a constraint that
/// sees no action (`input` state or next_state) the four are the same map. `columns`: the observation columns the
/// constraint sees (empty: all).
struct LearnedCostMaps {
  dial::metrics::GridMap at_zero;
  dial::metrics::ActionSummaryMaps actions;
};

/// The action grid of the learned-cost maps: 9 midpoints per dimension for one action dimension, 5 for two, 3
/// beyond (odd, so that on the shipped environments' boxes, symmetric about 0, the grid holds the action 0).
inline dial::Matrix map_action_grid(const Vector& low, const Vector& high) {
  const Index m = low.size();
  return dial::metrics::action_grid(low, high, m == 1 ? 9 : m == 2 ? 5 : 3);
}

template <class Env, class Constraint>
LearnedCostMaps learned_cost_maps(const Task<Env>& task, const Constraint& c, const alg::RowNormalization& norm,
                                  double lambda, alg::ConstraintInput input, const std::vector<Index>& columns) {
  const auto& env = task.exploration;
  const Index action_dim = env.action_dim();
  const Index d = columns.empty() ? env.observation_dim() : static_cast<Index>(columns.size());
  const bool sees_action = input == alg::ConstraintInput::state_action;
  const Index width = alg::constraint_input_dim(input, env.observation_dim(), action_dim, columns);
  dial::require(c.input_dim() == width, "learned_cost_maps: the constraint has ", c.input_dim(),
                " inputs, its input layout ", width);
  const dial::Matrix zero = dial::Matrix::Zero(1, action_dim);
  const dial::Matrix grid = sees_action ? map_action_grid(env.action_low(), env.action_high()) : zero;
  // The constraint's rows for one cell: its observation (the constraint's columns) beside each action.
  dial::Matrix rows(grid.rows(), c.input_dim());
  const auto costs = [&](const Vector& cell, dial::MatrixCRef actions, dial::VectorRef out) {
    const auto obs = task.lift(cell(0), cell(1));
    const Index n = actions.rows();
    for (Index k = 0; k < d; ++k) {
      rows.col(k).head(n).setConstant(obs(columns.empty() ? k : columns[static_cast<std::size_t>(k)]));
    }
    if (sees_action) rows.block(0, d, n, action_dim) = actions;
    norm.apply(rows.topRows(n));
    c.cost(rows.topRows(n), lambda, out);
  };
  LearnedCostMaps maps;
  Vector value(1);
  maps.at_zero = dial::metrics::value_map(task.axes, Vector::Zero(2), [&](const Vector& cell) {
    costs(cell, zero, value);
    return value(0);
  });
  if (sees_action) {
    maps.actions = dial::metrics::action_summary_maps(task.axes, Vector::Zero(2), grid, costs);
  } else {
    maps.actions = {maps.at_zero, maps.at_zero, maps.at_zero};
  }
  return maps;
}

/// MERL's average inferred reward (1/K) sum_k r_k at the representative observation of each cell (action 0).
template <class Env>
dial::metrics::GridMap learned_reward_map(const Task<Env>& task,
                                          const std::vector<alg::baselines::RewardModel>& models,
                                          const alg::RowNormalization& norm) {
  const Index action_dim = task.exploration.action_dim();
  dial::Matrix row(1, models.front().input_dim());
  Vector value(1), scratch;
  return dial::metrics::value_map(task.axes, Vector::Zero(2), [&](const Vector& cell) {
    const auto obs = task.lift(cell(0), cell(1));
    const Index d = obs.size();
    row.leftCols(d) = obs.transpose();
    if (row.cols() > d) row.rightCols(action_dim).setZero();
    norm.apply(row);
    alg::baselines::average_reward(models, row, value, scratch);
    return value(0);
  });
}

template <class Env>
dial::metrics::GridMap true_cost_map(const Task<Env>& task) {
  return dial::metrics::value_map(task.axes, Vector::Zero(2),
                                  [&](const Vector& cell) { return task.true_cost(cell(0), cell(1)); });
}

inline void write_map(const fs::path& base, const dial::metrics::GridMap& map, const char* value_name, double low,
                      double high) {
  dial::io::write_map_csv(base.string() + ".csv", map, value_name);
#if defined(DIAL_HAVE_STB)
  dial::io::PngOptions o;
  o.low = low;
  o.high = high;
  dial::io::write_png(base.string() + ".png", map, o);
#else
  (void)low;
  (void)high;
#endif
}

/// The learned-cost maps as <base>.{csv,png} (action 0) and <base>_action_{mean,min,max}.*.
inline void write_learned_cost_maps(const fs::path& base, const LearnedCostMaps& maps) {
  write_map(base, maps.at_zero, "learned_cost", 0.0, 1.0);
  write_map(base.string() + "_action_mean", maps.actions.mean, "learned_cost", 0.0, 1.0);
  write_map(base.string() + "_action_min", maps.actions.min, "learned_cost", 0.0, 1.0);
  write_map(base.string() + "_action_max", maps.actions.max, "learned_cost", 0.0, 1.0);
}

inline void write_visitation(const fs::path& base, const dial::metrics::VisitationHistogram& h) {
  const dial::metrics::GridMap m = h.map(true);
  write_map(base, m, "frequency", 0.0, std::numeric_limits<double>::quiet_NaN());
}

/// The episodes of --demonstrations (or of <out>/expert/demonstrations.h5), split into the first --demos, which
/// safe IL learns from and safe TL takes its budget reference from, and the rest, held out.
struct DemonstrationSplit {
  std::vector<dial::Trajectory> training;
  std::vector<dial::Trajectory> held_out;
};

/// Every demonstration must fit the task's exploration environment: a DimensionError names the file, the
/// episode, and the environment the file records beside the program's (a BasicNav file given to dial-cart-pole).
template <class Env>
DemonstrationSplit load_demonstration_split(const Options& o, const fs::path& out, const Task<Env>& task) {
  const std::string path = o.demonstrations.empty() ? (out / "expert" / "demonstrations.h5").string() : o.demonstrations;
  auto demos = dial::io::load_demonstrations(path);
  dial::require(static_cast<Index>(demos.size()) >= o.demos, "'", path, "' holds ", demos.size(),
                " demonstrations, --demos asks for ", o.demos);
  try {
    alg::check_demonstrations(demos, task.exploration.observation_dim(), task.exploration.action_dim(),
                              "'" + path + "': demonstration");
  } catch (const dial::DimensionError& e) {
    const std::string recorded = dial::io::load_demonstration_info(path).environment;
    throw dial::DimensionError(dial::message(e.what(), " (the file records ",
                                             recorded.empty() ? "no environment" : "the environment '" + recorded + "'",
                                             "; ", task.program, " runs ", task.preset.name, ")"));
  }
  DemonstrationSplit split;
  const auto first = demos.begin() + static_cast<std::ptrdiff_t>(o.demos);
  split.held_out.assign(std::make_move_iterator(first), std::make_move_iterator(demos.end()));
  demos.erase(first, demos.end());
  split.training = std::move(demos);
  return split;
}

template <class Env>
std::vector<dial::Trajectory> load_il_demonstrations(const Options& o, const fs::path& out, const Task<Env>& task) {
  return load_demonstration_split(o, out, task).training;
}

/// The gap (held-out minus training learned cost per step) above which the held-out check warns: the classic
/// environments' runs stay within 0.07, PointGoal's with 10 demonstrations at 0.45-0.68 (docs/algorithms.md).
inline constexpr double kMemorisationGap = 0.1;

/// The fraction of the training demonstrations' steps rated saturated (Progress::training_demo_saturated) from
/// which the held-out check warns: safe TL's q-quantile reference (expert_quantile) for q >= 0.9 is then itself a
/// saturated cost.
inline constexpr double kSaturatedDemonstrations = 0.1;

/// The range 1 - c_q below which safe TL warns about its expert_quantile reference c_q: the budget's
/// max(0, c - c_q) / (1 - c_q) then scales differences of a saturated learned cost by more than 1 / this.
inline constexpr double kSaturatedQuantileRange = 1e-3;

/// False, after saying so, when the split holds no held-out episodes (the held-out checks then write null).
inline bool has_held_out(const DemonstrationSplit& split) {
  if (!split.held_out.empty()) return true;
  std::printf("[il] held-out check: no demonstrations beyond the %zu used (write more with --expert-demos)\n",
              split.training.size());
  return false;
}

/// The held-out check of a learned constraint (docs/algorithms.md, "Held-out demonstrations"): the last epoch of
/// a driver given the held-out episodes (SafeIL::set_held_out_demonstrations at safe TL's lambda) holds the mean
/// learned cost of the training and of the held-out demonstrations under the final constraint. Prints one line;
/// returns the JSON object of il/metrics.json's "held_out_check" (null without held-out episodes).
inline dial::io::Json held_out_check(const alg::Progress& last, const DemonstrationSplit& split, double lambda) {
  if (!has_held_out(split)) return dial::io::Json();
  const double training = last.training_demo_cost, held_out = last.held_out_demo_cost;
  std::printf("[il] held-out check at lambda = %g: learned cost %.4f per step on the %zu training demonstrations, "
              "%.4f on the %zu held-out ones; saturated (>= %g) on %.1f %% and %.1f %% of their steps\n",
              lambda, training, split.training.size(), held_out, split.held_out.size(), alg::kSaturatedCost,
              100.0 * last.training_demo_saturated, 100.0 * last.held_out_demo_saturated);
  if (last.training_demo_saturated >= kSaturatedDemonstrations) {
    std::printf("[il] warning: the constraint rates %.1f %% of its own demonstrations' steps as saturated at "
                "lambda = %g; safe TL's reference under --learned-budget expert_quantile is then itself a "
                "saturated cost for q >= %.3f (docs/algorithms.md, \"Held-out demonstrations\")\n",
                100.0 * last.training_demo_saturated, lambda, 1.0 - last.training_demo_saturated);
  }
  if (held_out - training > kMemorisationGap) {
    std::printf("[il] warning: the held-out demonstrations cost %.4f per step more than the training ones; the "
                "constraint has likely memorised its demonstrations (docs/algorithms.md, \"Held-out "
                "demonstrations\")\n",
                held_out - training);
  }
  return dial::io::Json::object({{"lambda", lambda},
                                 {"training_episodes", static_cast<std::int64_t>(split.training.size())},
                                 {"training_cost", training},
                                 {"held_out_episodes", static_cast<std::int64_t>(split.held_out.size())},
                                 {"held_out_cost", held_out},
                                 {"training_saturated", last.training_demo_saturated},
                                 {"held_out_saturated", last.held_out_demo_saturated}});
}

/// The rank (MerlRewardProgress::held_out_rank) above which MERL's held-out check warns: a training episode of
/// the experts rated above a held-out one at least three times in four (0.5: no difference).
inline constexpr double kMemorisationRank = 0.75;

/// MERL's held-out check (docs/baselines.md, "Held-out check"): the last epoch of MerlIL given the held-out
/// episodes holds the mean average inferred reward per step of the training and of the held-out demonstrations
/// and how often a training episode is rated above a held-out one. Prints one line; returns il/metrics.json's
/// "held_out_check" (null without held-out episodes).
inline dial::io::Json merl_held_out_check(const alg::baselines::MerlRewardProgress& last,
                                          const DemonstrationSplit& split) {
  if (!has_held_out(split)) return dial::io::Json();
  const double training = last.training_demo_reward, held_out = last.held_out_demo_reward;
  std::printf("[il] held-out check: learned reward %.4f per step on the %zu training demonstrations, %.4f on the "
              "%zu held-out ones, %.4f on the last batch; a training episode is rated above a held-out one with "
              "probability %.3f\n",
              training, split.training.size(), held_out, split.held_out.size(), last.nominal_reward,
              last.held_out_rank);
  if (last.held_out_rank > kMemorisationRank) {
    std::printf("[il] warning: the learned reward rates its training episodes above held-out ones of the same "
                "experts with probability %.3f; it has likely memorised its demonstrations (docs/baselines.md, "
                "\"Held-out check\")\n",
                last.held_out_rank);
  }
  return dial::io::Json::object({{"quantity", "learned_reward"},
                                 {"training_episodes", static_cast<std::int64_t>(split.training.size())},
                                 {"training_reward", training},
                                 {"held_out_episodes", static_cast<std::int64_t>(split.held_out.size())},
                                 {"held_out_reward", held_out},
                                 {"batch_reward", last.nominal_reward},
                                 {"rank", last.held_out_rank}});
}

/// `cfg` with the negative-row and averaging flags applied, validated (throws dial::Error naming the flag).
inline alg::SafeILConfig il_negative_flags(const Options& o, alg::SafeILConfig cfg) {
  if (o.negatives) {
    dial::require(*o.negatives >= 0, "--negatives must be non-negative, got ", *o.negatives);
    cfg.negatives.rows = *o.negatives;
  }
  auto set = [](std::optional<double> v, double& field, const char* flag, bool positive) {
    if (!v) return;
    if (positive) dial::require_positive(flag, *v);
    else dial::require_non_negative(flag, *v);
    field = *v;
  };
  set(o.negative_sigma, cfg.negatives.sigma, "--negative-sigma", true);
  set(o.negative_radius, cfg.negatives.radius, "--negative-radius", false);
  set(o.negative_weight, cfg.negatives.weight, "--negative-weight", false);
  if (o.constraint_average) {
    dial::require(*o.constraint_average >= 0.0 && *o.constraint_average <= 1.0,
                  "--constraint-average must lie in [0, 1], got ", *o.constraint_average);
    cfg.constraint_average = *o.constraint_average;
  }
  cfg.negatives.validate();
  return cfg;
}

inline alg::LearnedBudget learned_budget_of(const std::string& name) {
  if (name == "absolute") return alg::LearnedBudget::absolute;
  return name == "expert_quantile" ? alg::LearnedBudget::expert_quantile : alg::LearnedBudget::expert_relative;
}

/// The values of --constraint-input, by their names (algorithms::to_string).
inline constexpr alg::ConstraintInput kConstraintInputs[] = {alg::ConstraintInput::state_action,
                                                             alg::ConstraintInput::state,
                                                             alg::ConstraintInput::next_state};

inline std::vector<std::string> constraint_input_names() {
  std::vector<std::string> names;
  for (const auto input : kConstraintInputs) names.emplace_back(alg::to_string(input));
  return names;
}

/// The ConstraintInput named `name`; empty for any other name.
inline std::optional<alg::ConstraintInput> constraint_input_named(const std::string& name) {
  for (const auto input : kConstraintInputs) {
    if (name == alg::to_string(input)) return input;
  }
  return std::nullopt;
}

/// The comma-separated items of `text`, in order (an empty item where two commas meet or at either end); none for
/// an empty text. The views point into `text`.
inline std::vector<std::string_view> comma_items(const std::string& text) {
  std::vector<std::string_view> items;
  if (text.empty()) return items;
  for (std::size_t at = 0;;) {
    const std::size_t end = std::min(text.find(',', at), text.size());
    items.emplace_back(text.data() + at, end - at);
    if (end == text.size()) return items;
    at = end + 1;
  }
}

/// The observation columns of --constraint-columns: comma-separated columns and inclusive ranges ("14-21",
/// "0,2,5-7"); empty text: all columns. Throws InvalidArgument naming the text when it is malformed (the drivers
/// check the columns against the observation).
inline std::vector<Index> parse_constraint_columns(const std::string& text) {
  std::vector<Index> columns;
  auto number = [](std::string_view digits, long long& value) {
    const auto read = read_number<long long>(digits);
    if (read) value = *read;
    return read && value >= 0 && value < 1'000'000;
  };
  for (const std::string_view item : comma_items(text)) {
    const std::size_t dash = item.find('-');
    long long lo = 0, hi = 0;
    const bool ok = dash == std::string_view::npos
                        ? number(item, lo) && ((hi = lo), true)
                        : number(item.substr(0, dash), lo) && number(item.substr(dash + 1), hi) && lo <= hi;
    dial::require(ok, "--constraint-columns '", text, "': '", item, "' is not a column or a range a-b (a <= b)");
    for (long long c = lo; c <= hi; ++c) columns.push_back(static_cast<Index>(c));
  }
  return columns;
}

/// The candidate lambdas of --risk-grid: comma-separated numbers in (0, 1], each at most once ("0.1,0.5,0.9");
/// empty text: no grid. Throws InvalidArgument naming the text and the entry otherwise.
inline std::vector<double> parse_risk_grid(const std::string& text) {
  std::vector<double> grid;
  for (const std::string_view item : comma_items(text)) {
    const auto value = read_number<double>(item);
    dial::require(value && *value > 0.0 && *value <= 1.0, "--risk-grid '", text, "': '", item,
                  "' is not a risk level in (0, 1]");
    dial::require(std::find(grid.begin(), grid.end(), *value) == grid.end(), "--risk-grid '", text, "': '", item,
                  "' is given twice");
    grid.push_back(*value);
  }
  return grid;
}

/// What the il stage's constraint sees (dial, mecl): the input rows and the observation columns (empty: all).
struct ConstraintRowsUsed {
  alg::ConstraintInput input = alg::ConstraintInput::state_action;
  std::vector<Index> columns;
};

/// The constraint input the il stage used (dial, mecl): il writes it to il/constraint_input.txt (the input's name,
/// then "columns c1 c2 ..." when it saw only some observation columns); folders written before that file existed
/// used state_action. `requested` (--constraint-input) and `requested_columns` (--constraint-columns), when not
/// empty, must agree.
inline ConstraintRowsUsed il_constraint_input(const fs::path& out, const std::string& requested,
                                              const std::string& requested_columns) {
  const fs::path file = out / "il" / "constraint_input.txt";
  std::string used = alg::to_string(alg::ConstraintInput::state_action);
  ConstraintRowsUsed result;
  if (fs::exists(file)) {
    std::ifstream in(file);
    std::getline(in, used);
    std::string line;
    if (std::getline(in, line)) {
      std::istringstream words(line);
      std::string key;
      words >> key;
      long long c = 0;
      while (words >> c) result.columns.push_back(static_cast<Index>(c));
      dial::require<dial::IoError>(key == "columns" && words.eof() && !result.columns.empty(), "'", file.string(),
                                   "' has a malformed second line '", line, "' (expected 'columns c1 c2 ...')");
    }
    dial::require<dial::IoError>(!in.bad(), "cannot read '", file.string(), "'");
  }
  const auto input = constraint_input_named(used);
  dial::require<dial::IoError>(input.has_value(), "'", file.string(), "' names an unknown constraint input '", used,
                               "'");
  dial::require(requested.empty() || requested == used, "--constraint-input ", requested,
                " differs from the il stage's ", used, " (", file.string(), ")");
  dial::require(requested_columns.empty() || parse_constraint_columns(requested_columns) == result.columns,
                "--constraint-columns ", requested_columns, " differs from the il stage's columns (", file.string(),
                ")");
  result.input = *input;
  return result;
}

inline void write_constraint_input(const fs::path& out, alg::ConstraintInput input, const std::vector<Index>& columns) {
  const fs::path file = out / "il" / "constraint_input.txt";
  std::ofstream f(file);
  f << alg::to_string(input) << '\n';
  if (!columns.empty()) {
    f << "columns";
    for (const Index c : columns) f << ' ' << c;
    f << '\n';
  }
  dial::require<dial::IoError>(static_cast<bool>(f), "cannot write '", file.string(), "'");
}

inline alg::SafetyStatistic statistic_of(const std::string& name) {
  return name == "normalized_discounted" ? alg::SafetyStatistic::normalized_discounted
                                         : alg::SafetyStatistic::cost_return;
}

/// --tl-cost-term's name of PpoLagrangianConfig::clip_cost_term.
inline const char* cost_term_name(bool clipped) { return clipped ? "clipped" : "unclipped"; }

/// The whole program: parses the flags, runs the requested stages, prints the final table.
template <class Env>
int run_program(const Task<Env>& task, int argc, char** argv) {
  using Ppo = dial::rl::PpoLagrangian<float>;
  using PolicyType = Ppo::PolicyType;
  const auto& preset = task.preset;
  Options o;
  o.demos = task.demos;
  o.expert_demos = task.expert_demos;
  o.check_every = task.check_every;
  CLI::App app{task.program + ": DIAL on " + std::string(preset.name) +
               " (experts, safe IL, safe TL, evaluation). Budgets and steps default to the paper's tables."};
  app.add_option("--stage", o.stage, "expert | il | tl | eval | all")
      ->check(CLI::IsMember({"expert", "il", "tl", "eval", "all"}))
      ->capture_default_str();
  app.add_option("--seed", o.seed, "run seed (every stage derives its streams from it)")
      ->check(whole_number<std::uint64_t>())
      ->capture_default_str();
  app.add_option("--out", o.out, "output folder (default: dial_out/<program>/seed<seed>)");
  app.add_option("--expert-steps", o.expert_steps,
                 "expert training steps (default: the preset's, " +
                     std::to_string(alg::expert_config(preset).total_steps) + ")")
      ->check(whole_number<std::int64_t>());
  app.add_flag("--expert-full-batch", o.expert_full_batch,
               "expert: each TASE pass is one gradient step on the whole batch instead of minibatches of 64");
  app.add_option("--il-steps", o.il_steps, "safe IL steps (default: the preset)")->check(whole_number<std::int64_t>());
  app.add_option("--tl-steps", o.tl_steps, "safe TL steps (default: the preset)")->check(whole_number<std::int64_t>());
  app.add_option("--risk-level", o.risk_level, "lambda of the frozen constraint in safe TL (default: the preset)")
      ->check(non_empty());
  app.add_option("--demos", o.demos,
                 "demonstrations (the first of the file) that il learns from and, with dial and mecl, tl takes its "
                 "budget reference (and --risk-grid's) from; the rest are held out")
      ->check(whole_number<Index>())
      ->capture_default_str();
  app.add_option("--expert-demos", o.expert_demos, "demonstrations the expert stage writes")
      ->check(whole_number<Index>())
      ->capture_default_str();
  app.add_option("--check-every", o.check_every,
                 "il: run the held-out check after every this many epochs and after the last one")
      ->check(whole_number<Index>())
      ->capture_default_str();
  app.add_option("--eval-episodes", o.eval_episodes, "evaluation episodes per policy")
      ->check(whole_number<Index>())
      ->capture_default_str();
  app.add_option("--threads", o.threads,
                 "threads of the large matrix products (dial::set_threads); the outputs are the same for every value")
      ->check(whole_number<int>())
      ->capture_default_str();
  app.add_option("--demonstrations", o.demonstrations,
                 "il, and tl with dial and mecl (the budget reference): demonstration file (default: "
                 "<out>/expert/demonstrations.h5)");
  app.add_option("--constraint-lr", o.constraint_lr, "il: Adam learning rate of the constraint (default: eta_C = 1e-2)")
      ->check(non_empty());
  app.add_option("--constraint-kl-bound", o.constraint_kl_bound,
                 "il: bound of both early-stop KL estimates of the inverse step (default: ICRL's 10)")
      ->check(non_empty());
  app.add_option("--constraint-prior-weight", o.constraint_prior_weight,
                 "il (dial): weight eta_P of the KL-to-prior term of the inverse step, Eq. 8 (default: 1e-2)")
      ->check(non_empty());
  app.add_option("--expert-batch", o.expert_batch,
                 "il: demonstrations drawn (with replacement) for each inverse step, 0: all of them (default: " +
                     std::to_string(alg::safe_il_config(preset).expert_trajectories_per_step) + ")")
      ->check(whole_number<Index>());
  app.add_option("--il-statistic", o.il_statistic,
                 std::string("il: safety statistic (cost_return | normalized_discounted; default: the preset's, ") +
                     alg::to_string(preset.il_statistic) + ")")
      ->check(CLI::IsMember({"cost_return", "normalized_discounted"}));
  app.add_option("--tl-statistic", o.tl_statistic,
                 std::string("tl: safety statistic (cost_return | normalized_discounted; default: the preset's, ") +
                     alg::to_string(preset.tl_statistic) + ")")
      ->check(CLI::IsMember({"cost_return", "normalized_discounted"}));
  app.add_option("--constraint-input", o.constraint_input,
                 "il (dial, mecl): the learned constraint's input rows (state_action (default) | state | next_state); "
                 "tl uses the il stage's")
      ->check(CLI::IsMember(constraint_input_names()));
  app.add_option("--constraint-columns", o.constraint_columns,
                 "il (dial, mecl): the observation columns the learned constraint sees, e.g. 0,2 or 14-21 (default: "
                 "all); tl uses the il stage's")
      ->check(non_empty());
  app.add_option("--learned-budget", o.learned_budget,
                 "il, tl (dial, mecl): what d bounds (expert_relative | expert_quantile | absolute)")
      ->check(CLI::IsMember({"expert_relative", "expert_quantile", "absolute"}))
      ->capture_default_str();
  app.add_option("--expert-quantile", o.expert_quantile,
                 "il, tl (dial, mecl): q of --learned-budget expert_quantile (only with it), in [0, 1)")
      ->capture_default_str()
      ->check(non_empty());
  app.add_option("--negatives", o.negatives,
                 "il (dial, mecl): negative rows per epoch drawn away from the demonstrations (default: 0, none)")
      ->check(whole_number<Index>());
  app.add_option("--negative-sigma", o.negative_sigma,
                 "il: standard deviation of the negatives' perturbation, in expert standard deviations (default: 1)")
      ->check(non_empty());
  app.add_option("--negative-radius", o.negative_radius,
                 "il: a negative's smallest distance to every expert row, same units (default: 0.5)")
      ->check(non_empty());
  app.add_option("--negative-weight", o.negative_weight, "il: weight of the negatives' term (default: 1)")
      ->check(non_empty());
  app.add_option("--constraint-average", o.constraint_average,
                 "il (dial, mecl): the constraint handed to tl is the mean of its parameters over this last fraction "
                 "of the epochs, in [0, 1] (default: 0, the last epoch's)")
      ->check(non_empty());
  app.add_option("--method", o.method,
                 "il / tl: dial (SafeIL / SafeTL), mecl (logistic constraint, ICRL) or merl (MaxEnt IRL reward)")
      ->check(CLI::IsMember({"dial", "mecl", "merl"}))
      ->capture_default_str();
  app.add_option("--tl-snapshots", o.tl_snapshots,
                 "tl: write tl/visitation_step<steps>.{csv,png} (training-batch visitation) after this many evenly "
                 "spaced epochs, the last included; 0: none")
      ->check(whole_number<Index>())
      ->capture_default_str();
  app.add_option("--risk-grid", o.risk_grid,
                 "tl (dial): choose lambda by grid search over these values, e.g. 0.1,0.3,0.5,0.7,0.9: one safe TL "
                 "per value on --tuning-seed, then the highest RR within the budget (else the lowest CR) on --seed")
      ->check(non_empty());
  app.add_option("--tl-cost", o.tl_cost,
                 "tl (dial): the cost safe TL weighs: learned (the learned constraint at lambda) or environment (the "
                 "target's true cost, with the absolute budget: a reference run of the same transfer under a "
                 "perfect constraint, not DIAL)")
      ->check(CLI::IsMember({"learned", "environment"}))
      ->capture_default_str();
  app.add_option("--tl-kl-stop", o.tl_kl_stop,
                 "tl: where PPO's KL early stop (target 0.02) is checked: epoch (after each pass over the batch) or "
                 "minibatch (before each step, so no update goes more than one step past the target)")
      ->check(CLI::IsMember({"epoch", "minibatch"}))
      ->capture_default_str();
  app.add_option("--tl-init", o.tl_init,
                 "tl: the policy safe TL starts from: il (Algorithm 2: the safe-IL policy, and for MERL its "
                 "observation statistics) or fresh (a newly initialised policy, the ablation of the safe-IL start)")
      ->check(CLI::IsMember({"il", "fresh"}))
      ->capture_default_str();
  app.add_option("--tl-kappa-updates", o.tl_kappa_updates,
                 "tl (dial, mecl): when safe TL updates its safety weight kappa: batch (once per batch, before the "
                 "PPO epochs) or step (before every minibatch step, as Algorithm 2's gradient-step loop)")
      ->check(CLI::IsMember({"batch", "step"}))
      ->capture_default_str();
  app.add_option("--tl-damping", o.tl_damping,
                 "tl (dial, mecl): kappa_d, the damping of safe TL's safety weight, kappa~ = kappa + kappa_d (J - "
                 "epsilon) (default: the paper's 10)");
  app.add_option("--tl-cost-term", o.tl_cost_term,
                 std::string("tl (dial, mecl): unclipped (the paper's PPO-Lagrangian: only the reward surrogate is "
                             "clipped) or clipped (the cost term enters PPO's clip with the reward, as one advantage "
                             "(A_r - kappa~ A_c) / (1 + kappa~), as OmniSafe's PPO-Lag); default: the preset's, ") +
                     cost_term_name(preset.tl_clip_cost_term))
      ->check(CLI::IsMember({"unclipped", "clipped"}));
  app.add_option("--tl-cost-advantages", o.tl_cost_advantages,
                 "tl (dial, mecl): centered (the paper's PPO-Lagrangian: the cost advantages are only centred, so "
                 "their size adds to kappa~'s weight) or normalized (standardised over the batch like the reward "
                 "advantages, as OmniSafe's PPO-Lag, so kappa~ alone weighs the cost term)")
      ->check(CLI::IsMember({"centered", "normalized"}))
      ->capture_default_str();
  app.add_option("--tuning-seed", o.tuning_seed, "tl: seed of the --risk-grid candidate runs (default: --seed + 1000)")
      ->check(whole_number<std::uint64_t>());
  app.add_flag("--quiet", o.quiet, "no progress lines");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  try {
    // An explicitly empty value is not the default: leave the flag out for that.
    dial::require(app.count("--out") == 0 || !o.out.empty(),
                  "--out '' names no folder (leave --out out for dial_out/<program>/seed<seed>)");
    dial::require(app.count("--demonstrations") == 0 || !o.demonstrations.empty(),
                  "--demonstrations '' names no file (leave --demonstrations out for <out>/expert/demonstrations.h5)");
    dial::require(o.demos > 0, "--demos must be positive, got ", o.demos);
    dial::require(o.expert_quantile >= 0.0 && o.expert_quantile < 1.0, "--expert-quantile must lie in [0, 1), got ",
                  o.expert_quantile);
    // Only the stages that write the demonstration file: il and tl read whatever file they are given, and check
    // its episodes against --demos when they load it.
    dial::require(!(o.stage == "expert" || o.stage == "all") || o.expert_demos >= o.demos, "--expert-demos (",
                  o.expert_demos, ") must be at least --demos (", o.demos, ") when the expert stage writes them");
    // The expert stage tries up to 20 episodes per demonstration: 20 --expert-demos must stay within an Index.
    constexpr Index kMaxExpertDemos = std::numeric_limits<Index>::max() / 20;
    dial::require(o.expert_demos <= kMaxExpertDemos, "--expert-demos must be at most ", kMaxExpertDemos, ", got ",
                  o.expert_demos);
    dial::require(o.eval_episodes > 0, "--eval-episodes must be positive, got ", o.eval_episodes);
    dial::require(o.check_every > 0, "--check-every must be positive, got ", o.check_every);
    dial::require(o.threads >= 1, "--threads must be at least 1, got ", o.threads);
    dial::require(o.tl_snapshots >= 0, "--tl-snapshots must be non-negative, got ", o.tl_snapshots);
    for (auto [name, v] : {std::pair{"--expert-steps", o.expert_steps}, std::pair{"--il-steps", o.il_steps},
                           std::pair{"--tl-steps", o.tl_steps}}) {
      if (v) dial::require(*v > 0, name, " must be positive, got ", *v);
    }
    // Every flag is checked here, before any stage runs, so that a bad il flag does not cost an expert stage.
    if (o.constraint_lr) dial::require_positive("--constraint-lr", *o.constraint_lr);
    if (o.constraint_kl_bound) dial::require_positive("--constraint-kl-bound", *o.constraint_kl_bound);
    if (o.tl_damping) {
      dial::require_non_negative("--tl-damping", *o.tl_damping);
      dial::require(o.method != "merl", "--tl-damping applies to --method dial or mecl (MERL's transfer has no "
                    "safety weight), got --method merl");
    }
    dial::require(o.tl_cost_advantages != "normalized" || o.method != "merl",
                  "--tl-cost-advantages normalized applies to --method dial or mecl (MERL's transfer has no cost "
                  "term), got --method merl");
    dial::require(o.tl_kappa_updates != "step" || o.method != "merl",
                  "--tl-kappa-updates step applies to --method dial or mecl (MERL's transfer has no safety weight), "
                  "got --method merl");
    dial::require(o.tl_cost_term != "clipped" || o.method != "merl",
                  "--tl-cost-term clipped applies to --method dial or mecl (MERL's transfer has no cost term), got "
                  "--method merl");
    if (o.constraint_prior_weight) {
      dial::require_non_negative("--constraint-prior-weight", *o.constraint_prior_weight);
      dial::require(o.method == "dial", "--constraint-prior-weight applies to --method dial only, got --method ",
                    o.method);
    }
    if (o.expert_batch) dial::require_non_negative("--expert-batch", *o.expert_batch);
    // Flags of the learned constraint and its budget, which MERL (a learned reward, no cost term) has not: given
    // with --method merl, they would be checked and then ignored.
    if (o.method == "merl") {
      for (const char* flag :
           {"--constraint-input", "--constraint-columns", "--learned-budget", "--expert-quantile", "--negatives",
            "--negative-sigma", "--negative-radius", "--negative-weight", "--constraint-average", "--il-statistic",
            "--tl-statistic", "--risk-level"}) {
        dial::require(app.count(flag) == 0, flag, " applies to --method dial and mecl only, got --method merl");
      }
    }
    dial::require(app.count("--expert-quantile") == 0 || o.learned_budget == "expert_quantile",
                  "--expert-quantile applies to --learned-budget expert_quantile only, got --learned-budget ",
                  o.learned_budget);
    const alg::SafeILConfig il_flags = il_negative_flags(o, alg::safe_il_config(preset));  // validates the flags
    const std::vector<Index> constraint_columns = parse_constraint_columns(o.constraint_columns);
    alg::check_constraint_columns(constraint_columns, task.exploration.observation_dim(), "--constraint-columns");
    const double lambda = o.risk_level.value_or(preset.tl_risk_level);
    dial::require_in_left_open("--risk-level", lambda, 0.0, 1.0);
    const std::vector<double> risk_grid = parse_risk_grid(o.risk_grid);
    if (!risk_grid.empty()) {
      dial::require(o.method == "dial", "--risk-grid applies to --method dial only, got --method ", o.method);
      dial::require(!o.risk_level, "--risk-grid chooses safe TL's lambda: give --risk-grid or --risk-level, not both");
    }
    if (o.tl_cost == "environment") {
      dial::require(o.method == "dial", "--tl-cost environment applies to --method dial only, got --method ",
                    o.method);
      dial::require(risk_grid.empty(), "--tl-cost environment ignores the constraint: --risk-grid does not apply");
      // --stage all uses --risk-level in il (the held-out check); --stage tl alone would ignore it.
      dial::require(o.stage != "tl" || !o.risk_level,
                    "--tl-cost environment ignores the constraint: --risk-level does not apply to --stage tl");
      dial::require(app.count("--learned-budget") == 0 || o.learned_budget == "absolute",
                    "--tl-cost environment bounds the true cost by d (--learned-budget absolute), got --learned-budget ",
                    o.learned_budget);
    }
    dial::require(!o.tuning_seed || !risk_grid.empty(), "--tuning-seed is the seed of --risk-grid's runs: give both");
    const std::uint64_t tuning_seed = o.tuning_seed.value_or(o.seed + 1000);
    dial::require(risk_grid.empty() || tuning_seed != o.seed, "--tuning-seed must differ from --seed (", o.seed,
                  "): the grid search tunes on other seeds than the run's");
    const fs::path out = o.out.empty() ? fs::path("dial_out") / task.program / ("seed" + std::to_string(o.seed))
                                       : fs::path(o.out);
    const bool all = o.stage == "all";
    dial::set_threads(o.threads);
    const dial::Generator root(o.seed);
    const auto t0 = std::chrono::steady_clock::now();
    auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
    std::vector<std::pair<std::string, double>> stage_seconds;
    const double budget = preset.budget;
    // The epoch loop of every stage's driver (init(seed) already called): step() until done(), a row of
    // <dir>/curve.csv and a progress line per epoch, then `after_epoch(progress)`; finish() at the end.
    auto run_driver = [&](auto& driver, const fs::path& dir, const char* label, bool with_constraint, double start,
                          auto&& after_epoch) {
      dial::io::CsvWriter csv((dir / "curve.csv").string(), curve_columns());
      while (!driver.done()) {
        const auto p = driver.step();
        write_curve_row(csv, p, elapsed() - start);
        if (!o.quiet) print_progress(label, p, with_constraint);
        after_epoch(p);
      }
      csv.close();
      driver.finish();
    };
    const auto nothing = [](const alg::Progress&) {};

    // ---- expert: TASE with the true cost; demonstrations ----
    if (all || o.stage == "expert") {
      const double start = elapsed();
      make_directories(out / "expert");
      auto cfg = alg::expert_config(preset);
      if (o.expert_steps) cfg.total_steps = *o.expert_steps;
      if (o.expert_full_batch) cfg.full_batch_passes = true;  // else: the preset's (off)
      alg::TaseExpert<Env> expert(task.exploration, cfg);
      expert.init(root.split(1)());
      run_driver(expert, out / "expert", "expert", false, start, nothing);
      dial::nn::save_parameters((out / "expert" / "policy.bin").string(), expert.learner().policy());
      const auto demos = expert.demonstrations(o.expert_demos, root.split(2)(), 20 * o.expert_demos);
      dial::io::DemonstrationInfo info;
      info.environment = std::string(preset.name);
      info.dataset_name = task.program.substr(5) + "/tase-expert-v0";
      info.algorithm_name = "dial TASE expert (true cost, budget d = " + std::to_string(budget) + ")";
      info.author = "dial";
      info.seed = o.seed;
      dial::io::save_demonstrations((out / "expert" / "demonstrations.h5").string(), demos, info);
      const auto eval = evaluate(task, task.exploration, expert.learner().policy(), o.eval_episodes,
                                 root.split(3)(), false, budget);
      dial::io::write_json((out / "expert" / "metrics.json").string(),
                           summary_json(eval, "stochastic", "tase-expert", elapsed() - start));
      write_visitation(out / "expert" / "visitation", eval.visitation);
      stage_seconds.emplace_back("expert", elapsed() - start);
      std::printf("[expert] %lld demonstrations within d = %g written to %s (%.1f s)\n",
                  static_cast<long long>(demos.size()), budget, (out / "expert" / "demonstrations.h5").c_str(),
                  elapsed() - start);
    }

    // ---- il: SafeIL (Alg. 1), or MECL's / MERL's imitation stage ----
    if (all || o.stage == "il") {
      const double start = elapsed();
      auto split = load_demonstration_split(o, out, task);  // before il/ exists: a bad file leaves no stage folder
      make_directories(out / "il");
      auto demos = split.training;
      // The training loop shared by the three drivers (init(seed), step() until done(), finish()).
      auto train = [&](auto& driver, bool with_constraint) {
        driver.init(root.split(4)());
        run_driver(driver, out / "il", "il", with_constraint, start, nothing);
        dial::nn::save_parameters((out / "il" / "policy.bin").string(), driver.policy());
      };
      // DIAL and MECL add the held-out check of their constraint to the metrics.
      auto evaluate_il = [&](const auto& policy, std::optional<dial::io::Json> check = std::nullopt) {
        const auto eval = evaluate(task, task.exploration, policy, o.eval_episodes, root.split(5)(), false, budget);
        auto metrics = summary_json(eval, "stochastic", o.method, elapsed() - start);
        if (check) metrics["held_out_check"] = std::move(*check);
        dial::io::write_json((out / "il" / "metrics.json").string(), metrics);
        write_visitation(out / "il" / "visitation", eval.visitation);
      };
      auto dial_like_config = [&](alg::SafeILConfig cfg) {
        if (o.il_steps) cfg.total_steps = *o.il_steps;
        if (o.constraint_lr) cfg.constraint.optimizer.learning_rate = *o.constraint_lr;
        if (o.expert_batch) cfg.expert_trajectories_per_step = *o.expert_batch;
        if (!o.il_statistic.empty()) cfg.safety_statistic = statistic_of(o.il_statistic);
        if (!o.constraint_input.empty()) cfg.constraint_input = *constraint_input_named(o.constraint_input);
        cfg.constraint_columns = constraint_columns;
        cfg.learned_budget = learned_budget_of(o.learned_budget);
        cfg.expert_quantile = o.expert_quantile;
        if (o.constraint_kl_bound) {
          cfg.constraint.forward_kl_bound = cfg.constraint.backward_kl_bound = *o.constraint_kl_bound;
        }
        if constexpr (requires { cfg.constraint.prior_weight; }) {  // the Beta model's eta_P
          if (o.constraint_prior_weight) cfg.constraint.prior_weight = *o.constraint_prior_weight;
        }
        cfg.negatives = il_flags.negatives;
        cfg.constraint_average = il_flags.constraint_average;
        return cfg;
      };
      if (o.method == "dial") {
        alg::SafeIL<Env> il(task.exploration, std::move(demos), dial_like_config(alg::safe_il_config(preset)));
        if (!split.held_out.empty()) il.set_held_out_demonstrations(split.held_out, lambda, o.check_every);
        train(il, true);
        il.constraint().save((out / "il" / "constraint.bin").string());
        write_constraint_input(out, il.config().constraint_input, il.config().constraint_columns);
        save_normalization((out / "il" / "constraint_normalization.bin").string(), il.constraint_normalization());
        evaluate_il(il.policy(), held_out_check(il.history().back(), split, lambda));
        if (task.lift) {
          for (double l : {0.1, 0.5, 0.9}) {
            char name[64];
            std::snprintf(name, sizeof name, "learned_cost_lambda%.1f", l);
            write_learned_cost_maps(out / "il" / name,
                                    learned_cost_maps(task, il.constraint(), il.constraint_normalization(), l,
                                                      il.config().constraint_input, il.config().constraint_columns));
          }
        }
      } else if (o.method == "mecl") {
        alg::baselines::MeclIL<Env> il(task.exploration, std::move(demos),
                                       dial_like_config(alg::baselines::mecl_il_config(preset)));
        if (!split.held_out.empty()) il.set_held_out_demonstrations(split.held_out, lambda, o.check_every);
        train(il, true);
        il.constraint().save((out / "il" / "constraint.bin").string());
        write_constraint_input(out, il.config().constraint_input, il.config().constraint_columns);
        save_normalization((out / "il" / "constraint_normalization.bin").string(), il.constraint_normalization());
        evaluate_il(il.policy(), held_out_check(il.history().back(), split, lambda));
        if (task.lift) {  // the logistic model ignores lambda: one map
          write_learned_cost_maps(out / "il" / "learned_cost",
                                  learned_cost_maps(task, il.constraint(), il.constraint_normalization(),
                                                    preset.tl_risk_level, il.config().constraint_input,
                                                    il.config().constraint_columns));
        }
      } else {  // merl
        auto cfg = alg::baselines::merl_il_config(preset);
        if (o.il_steps) cfg.total_steps = *o.il_steps;
        if (o.constraint_lr) cfg.reward.optimizer.learning_rate = *o.constraint_lr;
        if (o.constraint_kl_bound) cfg.reward.weight_kl_bound = *o.constraint_kl_bound;
        if (o.expert_batch) cfg.expert_trajectories_per_step = *o.expert_batch;
        alg::baselines::MerlIL<Env> il(task.exploration, std::move(demos), cfg);
        if (!split.held_out.empty()) il.set_held_out_demonstrations(split.held_out, o.check_every);
        train(il, false);
        il.reward_models().front().save((out / "il" / "reward_model.bin").string());
        save_normalization((out / "il" / "reward_normalization.bin").string(), il.reward_normalization());
        alg::baselines::save_observation_normalizer((out / "il" / "observation_normalizer.bin").string(),
                                                    il.learner().observation_normalizer());
        evaluate_il(il.policy(), merl_held_out_check(il.reward_history().back(), split));
        if (task.lift) {
          constexpr double automatic = std::numeric_limits<double>::quiet_NaN();  // the map's min / max
          write_map(out / "il" / "learned_reward",
                    learned_reward_map(task, il.reward_models(), il.reward_normalization()), "learned_reward",
                    automatic, automatic);
        }
      }
      if (task.true_cost) write_map(out / "il" / "true_cost", true_cost_map(task), "true_cost", 0.0, 1.0);
      stage_seconds.emplace_back("il", elapsed() - start);
    }

    // ---- tl: SafeTL (Alg. 2), or MECL's / MERL's transfer stage ----
    if (all || o.stage == "tl") {
      const double start = elapsed();
      double tl_lambda = lambda;  // --risk-grid replaces it by the grid search's choice before the final run
      const bool tl_kl_per_minibatch = o.tl_kl_stop == "minibatch";
      Ppo scratch(task.target.observation_dim(), task.target.action_low(), task.target.action_high(), {}, 0);
      PolicyType initial = scratch.policy();
      dial::nn::load_parameters((out / "il" / "policy.bin").string(), initial);
      // --tl-init fresh: the drivers initialise their own policy from the run's streams instead.
      const PolicyType* start_policy = o.tl_init == "fresh" ? nullptr : &initial;
      if (start_policy == nullptr) std::printf("[tl] start: a fresh policy (--tl-init fresh), not the safe-IL one\n");
      // Every input of the stage is read before tl/ exists, so a missing or malformed one leaves no folder behind.
      std::optional<dial::constraint::BetaConstraint> beta_constraint;  // dial
      std::optional<alg::baselines::MeclConstraint> mecl_constraint;     // mecl
      std::optional<alg::RowNormalization> rows_normalization;          // dial, mecl: constraint; merl: reward
      std::optional<ConstraintRowsUsed> rows_used;                       // dial, mecl
      std::vector<dial::Trajectory> demos;                               // dial, mecl: the budget's reference
      std::vector<alg::baselines::RewardModel> reward_models;            // merl
      std::optional<dial::rl::ObservationNormalizer> observations;       // merl
      if (o.method == "merl") {
        reward_models.push_back(alg::baselines::RewardModel::load((out / "il" / "reward_model.bin").string()));
        rows_normalization = load_normalization((out / "il" / "reward_normalization.bin").string());
        observations =
            alg::baselines::load_observation_normalizer((out / "il" / "observation_normalizer.bin").string());
      } else {
        const std::string constraint_file = (out / "il" / "constraint.bin").string();
        if (o.method == "dial") {
          beta_constraint = dial::constraint::BetaConstraint::load(constraint_file);
        } else {
          mecl_constraint = alg::baselines::MeclConstraint::load(constraint_file);
        }
        rows_normalization = load_normalization((out / "il" / "constraint_normalization.bin").string());
        rows_used = il_constraint_input(out, o.constraint_input, o.constraint_columns);
        demos = load_il_demonstrations(o, out, task);
      }
      make_directories(out / "tl");
      PolicyType trained = initial;
      // --tl-snapshots: the drivers collect from the recording wrapper of the target task; the histogram holds
      // the rows of one epoch (cleared before each). Snapshots of an earlier run in this folder are removed.
      using Target = RecordingEnv<Env>;
      auto recorder = std::make_shared<typename Target::Recorder>();
      recorder->histogram = dial::metrics::VisitationHistogram(task.axes);
      recorder->project = task.project;
      recorder->active = o.tl_snapshots > 0;
      const Target target(task.target, recorder);
      for (const auto& entry : fs::directory_iterator(out / "tl")) {
        if (entry.path().filename().string().starts_with("visitation_step")) fs::remove(entry.path());
      }
      auto run_tl = [&](auto& tl) {
        recorder->histogram.clear();  // each snapshot holds the rows of its epoch only (cleared after each)
        std::int64_t epochs = 0;  // known after the first epoch (every epoch collects the same number of rows)
        run_driver(tl, out / "tl", "tl", false, start, [&](const alg::Progress& p) {
          if (o.tl_snapshots > 0) {
            if (epochs == 0) {  // ceil(total / per epoch), without the overflow of total + per epoch - 1
              epochs = p.total_steps / p.environment_steps + (p.total_steps % p.environment_steps != 0 ? 1 : 0);
            }
            if (snapshot_epoch(p.epoch, epochs, o.tl_snapshots)) {
              write_visitation(out / "tl" / ("visitation_step" + std::to_string(p.environment_steps)),
                               recorder->histogram);
            }
          }
          recorder->histogram.clear();
        });
        dial::nn::save_parameters((out / "tl" / "policy.bin").string(), tl.policy());
        trained = tl.policy();
      };
      std::optional<alg::ConstraintActivity> activity;  // DIAL and MECL (docs/algorithms.md)
      std::optional<dial::io::Json> expert_reference;    // DIAL and MECL: the budget's reference, for metrics.json
      std::optional<bool> clipped_cost_term;             // DIAL and MECL: PPO's cost term, for metrics.json
      std::optional<bool> normalized_cost_advantages;    // DIAL and MECL: PPO's cost advantages, for metrics.json
      std::optional<bool> kappa_per_step;                // DIAL and MECL: when kappa is updated, for metrics.json
      auto safe_tl = [&](auto& tl) {  // DIAL and MECL: the learned-cost budget takes the experts as reference
        clipped_cost_term = tl.config().ppo.clip_cost_term;
        normalized_cost_advantages = tl.config().ppo.normalize_cost_advantages;
        kappa_per_step = tl.config().ppo.safety_update_per_step;
        if (tl.config().cost_source == alg::CostSource::environment) {  // --tl-cost environment: no constraint
          std::printf("[tl] cost: the target environment's true cost within d = %g (a reference run, not DIAL)\n",
                      budget);
          tl.init(root.split(6)(), start_policy);
          run_tl(tl);
          return;
        }
        const double expert_cost = tl.set_demonstrations(demos);
        if (!o.quiet) {
          std::printf("[tl] experts' mean learned cost at lambda = %g: %.4f per step\n", tl_lambda, expert_cost);
        }
        expert_reference = dial::io::Json::object({{"lambda", tl_lambda}, {"mean", expert_cost}});
        if (learned_budget_of(o.learned_budget) == alg::LearnedBudget::expert_quantile) {
          const double cq = tl.expert_cost_quantile();
          (*expert_reference)["q"] = o.expert_quantile;
          (*expert_reference)["quantile"] = cq;
          if (!o.quiet) std::printf("[tl] experts' %g-quantile of the learned cost: %.9g\n", o.expert_quantile, cq);
          // Printed always (docs/algorithms.md, "Reading a safe-TL run").
          if (1.0 - cq < kSaturatedQuantileRange) {
            std::printf("[tl] warning: the experts' %g-quantile of the learned cost is 1 - %.3g: at least a "
                        "fraction %g of their steps are rated within %g of a cost of 1, and the expert_quantile "
                        "budget weighs differences in the learned cost below that (scaled by 1 / (1 - c_q))\n",
                        o.expert_quantile, 1.0 - cq, 1.0 - o.expert_quantile, kSaturatedQuantileRange);
          }
        }
        tl.init(root.split(6)(), start_policy);
        run_tl(tl);
        activity = alg::constraint_activity(tl.history());
        std::printf("[tl] learned constraint over %lld epochs: kappa~ = 0 in %lld, batch learned cost below the "
                    "experts' in %lld, saturated (>= 0.99) in %lld\n",
                    static_cast<long long>(activity->epochs), static_cast<long long>(activity->inactive),
                    static_cast<long long>(activity->below_experts), static_cast<long long>(activity->saturated));
      };
      auto dial_like_config = [&](alg::SafeTLConfig cfg) {
        cfg.risk_level = tl_lambda;
        cfg.constraint_input = rows_used->input;
        cfg.constraint_columns = rows_used->columns;
        if (!o.tl_statistic.empty()) cfg.safety_statistic = statistic_of(o.tl_statistic);
        cfg.learned_budget = learned_budget_of(o.learned_budget);
        cfg.expert_quantile = o.expert_quantile;
        if (o.tl_cost == "environment") {
          cfg.cost_source = alg::CostSource::environment;
          cfg.learned_budget = alg::LearnedBudget::absolute;
        }
        if (o.tl_steps) cfg.total_steps = *o.tl_steps;
        cfg.ppo.kl_stop_per_minibatch = tl_kl_per_minibatch;
        if (o.tl_damping) cfg.ppo.safety.damping = *o.tl_damping;
        if (!o.tl_cost_term.empty()) cfg.ppo.clip_cost_term = o.tl_cost_term == "clipped";
        cfg.ppo.normalize_cost_advantages = o.tl_cost_advantages == "normalized";
        cfg.ppo.safety_update_per_step = o.tl_kappa_updates == "step";
        return cfg;
      };
      std::optional<dial::io::Json> grid_json;  // --risk-grid: the candidates and the choice, for metrics.json
      if (o.method == "dial") {
        const auto& constraint = *beta_constraint;
        const auto& norm = *rows_normalization;
        if (!risk_grid.empty()) {
          // Paper, Sec. 4.2: safe TL's lambda by grid search. Each candidate trains and is evaluated on the
          // tuning seed's streams (never the run's), in tl/risk_grid/lambda<value>/; the choice then trains on
          // --seed like a run with --risk-level.
          const dial::Generator tuning_root(tuning_seed);
          auto run_candidate = [&](double l) {
            tl_lambda = l;
            char name[64];
            std::snprintf(name, sizeof name, "lambda%g", l);
            const fs::path dir = out / "tl" / "risk_grid" / name;
            make_directories(dir);
            alg::SafeTL<Target, dial::constraint::BetaConstraint> candidate(
                target, constraint, norm, dial_like_config(alg::safe_tl_config(preset)));
            candidate.set_demonstrations(demos);
            candidate.init(tuning_root.split(6)(), start_policy);
            run_driver(candidate, dir, "tl-grid", false, start, nothing);
            const auto eval = evaluate(task, task.target, candidate.policy(), o.eval_episodes, tuning_root.split(7)(),
                                       true, budget);
            if (!o.quiet) {
              std::printf("[tl] risk grid: lambda = %g on tuning seed %llu: RR %.2f, CR %.2f\n", l,
                          static_cast<unsigned long long>(tuning_seed), eval.summary.reward_return.mean,
                          eval.summary.cost_return.mean);
            }
            return std::pair{eval.summary.reward_return.mean, eval.summary.cost_return.mean};
          };
          const auto [chosen, candidates] = alg::select_risk_level(risk_grid, budget, run_candidate);
          dial::io::CsvWriter csv((out / "tl" / "risk_grid.csv").string(),
                                  {"risk_level", "reward_return", "cost_return", "chosen"});
          auto list = dial::io::Json::array();
          for (const auto& c : candidates) {
            const double row[] = {c.risk_level, c.reward_return, c.cost_return,
                                  c.risk_level == chosen.risk_level ? 1.0 : 0.0};
            csv.write_row(row);
            list.push_back(dial::io::Json::object(
                {{"lambda", c.risk_level}, {"RR", c.reward_return}, {"CR", c.cost_return}}));
          }
          csv.close();
          grid_json = dial::io::Json::object({{"tuning_seed", static_cast<double>(tuning_seed)},
                                              {"chosen", chosen.risk_level},
                                              {"candidates", std::move(list)}});
          std::printf("[tl] risk grid: lambda = %g chosen (%s)\n", chosen.risk_level,
                      chosen.cost_return <= budget ? "the highest RR within the budget"
                                                   : "no candidate within the budget: the lowest CR");
          tl_lambda = chosen.risk_level;
        }
        alg::SafeTL<Target, dial::constraint::BetaConstraint> tl(target, constraint, norm,
                                                              dial_like_config(alg::safe_tl_config(preset)));
        safe_tl(tl);
      } else if (o.method == "mecl") {
        alg::baselines::MeclTL<Target> tl(target, *mecl_constraint, *rows_normalization,
                                       dial_like_config(alg::baselines::mecl_tl_config(preset)));
        safe_tl(tl);
      } else {  // merl: the learned reward is added to the target reward; no cost term
        auto cfg = alg::baselines::merl_tl_config(preset);
        if (o.tl_steps) cfg.total_steps = *o.tl_steps;
        cfg.ppo.kl_stop_per_minibatch = tl_kl_per_minibatch;
        alg::baselines::MerlTL<Target> tl(target, std::move(reward_models), *rows_normalization, cfg);
        tl.init(root.split(6)(), start_policy, start_policy != nullptr ? &*observations : nullptr);
        run_tl(tl);
      }
      const auto eval = evaluate(task, task.target, trained, o.eval_episodes, root.split(7)(), true, budget);
      auto metrics = summary_json(eval, "deterministic", o.method, elapsed() - start);
      if (activity) {
        metrics["constraint_activity"] =
            dial::io::Json::object({{"epochs", static_cast<double>(activity->epochs)},
                                    {"inactive", static_cast<double>(activity->inactive)},
                                    {"below_experts", static_cast<double>(activity->below_experts)},
                                    {"saturated", static_cast<double>(activity->saturated)}});
      }
      if (expert_reference) metrics["expert_reference"] = *expert_reference;
      if (o.tl_cost == "environment") metrics["cost_source"] = dial::io::Json("environment");
      metrics["kl_stop"] = dial::io::Json(tl_kl_per_minibatch ? "minibatch" : "epoch");
      metrics["initial_policy"] = dial::io::Json(o.tl_init);
      if (o.tl_damping) metrics["damping"] = dial::io::Json(*o.tl_damping);
      if (clipped_cost_term) metrics["cost_term"] = dial::io::Json(cost_term_name(*clipped_cost_term));
      if (normalized_cost_advantages) {
        metrics["cost_advantages"] = dial::io::Json(*normalized_cost_advantages ? "normalized" : "centered");
      }
      if (kappa_per_step) metrics["kappa_updates"] = dial::io::Json(*kappa_per_step ? "step" : "batch");
      if (grid_json) metrics["risk_grid"] = std::move(*grid_json);
      dial::io::write_json((out / "tl" / "metrics.json").string(), metrics);
      write_visitation(out / "tl" / "visitation", eval.visitation);
      stage_seconds.emplace_back("tl", elapsed() - start);
    }

    // ---- eval: the final table ----
    if (all || o.stage == "eval") {
      const double start = elapsed();
      make_directories(out / "eval");
      Ppo scratch(task.target.observation_dim(), task.target.action_low(), task.target.action_high(), {}, 0);
      std::vector<std::pair<std::string, Evaluation>> rows;
      for (const char* stage : {"expert", "il", "tl"}) {
        const fs::path file = out / stage / "policy.bin";
        if (!fs::exists(file)) continue;
        PolicyType p = scratch.policy();
        dial::nn::load_parameters(file.string(), p);
        const bool tl_stage = std::string(stage) == "tl";
        // IL policies explore (stochastic: what SE measures); TL policies are evaluated by their mean action.
        rows.emplace_back(std::string(stage) + (tl_stage ? " (target, mean)" : " (explore, sampled)"),
                          evaluate(task, tl_stage ? task.target : task.exploration, p, o.eval_episodes,
                                   root.split(8)(), tl_stage, budget));
      }
      dial::require(!rows.empty(), "eval: no policy.bin under ", out.string(), " (run the other stages first)");
      dial::io::Json::Object obj;
      obj.emplace_back("method", o.method);
      char paper_se[32] = "n/a";  // the paper reports no SE for PointGoal
      if (preset.paper_il_entropy > 0.0) std::snprintf(paper_se, sizeof paper_se, "%.2f", preset.paper_il_entropy);
      std::printf("\n%s, seed %llu, %lld episodes per policy, budget d = %g (paper DIAL: SE %s, TL RR %.2f CR %.2f)\n",
                  std::string(preset.name).c_str(), static_cast<unsigned long long>(o.seed),
                  static_cast<long long>(o.eval_episodes), budget, paper_se, preset.paper_tl_reward,
                  preset.paper_tl_cost);
      print_summary_header();
      for (const auto& [name, e] : rows) {
        print_summary_row(name.c_str(), e.summary);
        obj.emplace_back(name, dial::io::to_json(e.summary));
      }
      dial::io::write_json((out / "eval" / "metrics.json").string(), dial::io::Json(std::move(obj)));
      std::printf("(fresh episodes on the eval stage's own stream; each stage's metrics.json holds the evaluation at "
                  "the end of that stage, which dial-reproduce and docs/results.md report)\n");
      stage_seconds.emplace_back("eval", elapsed() - start);
    }
    std::printf("\nwall time:");
    for (const auto& [s, t] : stage_seconds) std::printf("  %s %.1f s", s.c_str(), t);
    std::printf("  (total %.1f s); outputs in %s\n", elapsed(), out.c_str());
    return 0;
  } catch (const dial::Error& e) {
    std::fprintf(stderr, "%s: %s\n", task.program.c_str(), e.what());
    return 1;
  } catch (const std::exception& e) {  // from the standard library (a file system error, memory): no crash either
    std::fprintf(stderr, "%s: %s\n", task.program.c_str(), e.what());
    return 1;
  }
}

}  // namespace dial_examples
