// dial-intersection-experts: Intersection experts by the constrained cross-entropy method on the true constraints.
// Reference: DESIGN.md 4.4-4.5 (n_samp 80, n_elite 20, n_iter 5; xi_v ~ N(0.1, 0.1), xi_angle ~ N(-0.2, 0.1)).
#include <dial/core/random.hpp>
#include <dial/core/trajectory.hpp>
#include <dial/envs/intersection/intersection.hpp>
#include <dial/envs/intersection/render.hpp>
#include <dial/io/csv.hpp>
#include <dial/rl/cross_entropy_method.hpp>

#if defined(DIAL_HAVE_STB)
#include <dial/envs/intersection/render_png.hpp>
#endif
#if defined(DIAL_HAVE_HDF5) && __has_include(<dial/io/demonstrations.hpp>)
#include <dial/io/demonstrations.hpp>
#define DIAL_INTERSECTION_WRITE_HDF5 1
#endif

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "../make_directories.hpp"
#include "../parse_number.hpp"

namespace ix = dial::envs::intersection;
using dial::Generator;
using dial::Index;
using dial::Vector;

namespace {

struct Options {
  int experts = 20;
  std::uint64_t seed = 1;
  int trajectories = 10;    ///< episodes per candidate evaluation
  int eval_episodes = 50;   ///< fresh episodes per expert for the acceptance figure
  int demos = 5;            ///< demonstrations recorded per expert
  Index samples = 80, elites = 20, iterations = 5;
  std::string out_dir = "intersection_out";
  std::string goal = "random";  ///< left, right or random (left or right per expert)
  std::string box = "wide";     ///< search box: "lindner" (the LinearVehicle ranges) or "wide" (see docs)
  long benchmark_frames = 0;    ///< > 0: measure simulator frames per second and exit
  bool grid = false;            ///< evaluate a grid of constant theta (feasibility ceiling) and exit
  double episode_constraint = 0.0;  ///< > 0: add "fraction of episodes within all budgets >= this" (not Lindner's)
  bool exact_overlap = false;       ///< regulation with the exact rectangle overlap instead of highway-env's test
  bool crashes = false;             ///< where the ego's first contact happens (default theta) and exit
};

[[noreturn]] void usage(const char* argv0, int code) {
  std::printf(
      "usage: %s [--experts N] [--seed S] [--trajectories N] [--eval-episodes N] [--demos N]\n"
      "          [--samples N] [--elites N] [--iterations N] [--goal left|right|random] [--out DIR]\n"
      "          [--box lindner|wide] [--episode-constraint FRACTION] [--exact-overlap] [--benchmark FRAMES]\n"
      "          [--grid] [--crashes]\n"
      "Trains Intersection experts with the constrained cross-entropy method on the true constraints,\n"
      "evaluates them, writes the demonstrations and a PNG frame. Defaults: 20 experts, 10 episodes per\n"
      "candidate, 80 / 20 / 5 (samples / elites / iterations), 50 evaluation episodes, 5 demos per expert.\n",
      argv0);
  std::exit(code);
}

/// The whole of `value` as an integer in [min, max] (max: the largest int, as most flags are stored in one).
long parse_long(const char* flag, std::string_view value, long min, long max = std::numeric_limits<int>::max()) {
  const long v = dial_examples::parse_number<long>(flag, value);
  if (v < min || v > max) {
    throw dial::InvalidArgument(
        dial::message(flag, ": expected an integer in [", min, ", ", max, "], got '", value, "'"));
  }
  return v;
}

Options parse(int argc, char** argv) {
  Options o;
  dial_examples::FlagReader flags(argc, argv);
  while (flags.next()) {
    if (flags.flag() == "--help" || flags.flag() == "-h") usage(argv[0], 0);
    if (flags.is("--grid")) o.grid = true;
    else if (flags.is("--exact-overlap")) o.exact_overlap = true;
    else if (flags.is("--crashes")) o.crashes = true;
    else if (flags.is("--experts")) o.experts = static_cast<int>(parse_long("--experts", flags.value(), 1));
    else if (flags.is("--seed")) o.seed = flags.number<std::uint64_t>();
    else if (flags.is("--trajectories")) {
      o.trajectories = static_cast<int>(parse_long("--trajectories", flags.value(), 1));
    }
    else if (flags.is("--eval-episodes")) {
      o.eval_episodes = static_cast<int>(parse_long("--eval-episodes", flags.value(), 1));
    }
    else if (flags.is("--demos")) o.demos = static_cast<int>(parse_long("--demos", flags.value(), 0));
    else if (flags.is("--samples")) o.samples = parse_long("--samples", flags.value(), 1);
    else if (flags.is("--elites")) o.elites = parse_long("--elites", flags.value(), 1);
    else if (flags.is("--iterations")) o.iterations = parse_long("--iterations", flags.value(), 1);
    else if (flags.is("--out")) o.out_dir = flags.value();
    else if (flags.is("--episode-constraint")) {
      const std::string v = flags.value();
      char* end = nullptr;
      o.episode_constraint = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !(o.episode_constraint >= 0.0 && o.episode_constraint <= 1.0)) {
        throw dial::InvalidArgument(dial::message("--episode-constraint: expected a fraction in [0, 1], got '", v, "'"));
      }
    }
    else if (flags.is("--benchmark")) o.benchmark_frames = parse_long("--benchmark", flags.value(), 1);
    else if (flags.is("--box")) {
      o.box = flags.value();
      if (o.box != "lindner" && o.box != "wide") {
        throw dial::InvalidArgument(dial::message("--box: expected lindner or wide, got '", o.box, "'"));
      }
    }
    else if (flags.is("--goal")) {
      o.goal = flags.value();
      if (o.goal != "left" && o.goal != "right" && o.goal != "random") {
        throw dial::InvalidArgument(dial::message("--goal: expected left, right or random, got '", o.goal, "'"));
      }
    } else {
      flags.unknown();
    }
  }
  // CrossEntropyMethodConfig::validate checks this too, but only once the search starts (after the results CSV of
  // an earlier run was truncated) and without the flags' names. --benchmark, --grid and --crashes run no search.
  const bool searches = o.benchmark_frames == 0 && !o.grid && !o.crashes;
  if (searches && o.elites > o.samples) {
    throw dial::InvalidArgument(dial::message("--elites (", o.elites, ") must not exceed --samples (", o.samples,
                                              "): the elites are the best of the samples"));
  }
  return o;
}

ix::Intersection::Action to_action(const Vector& theta) {
  ix::Intersection::Action a;
  for (int i = 0; i < 5; ++i) a(i) = theta(i);
  return a;
}

/// Per-episode summary of one rollout with a constant theta.
struct EpisodeSummary {
  Eigen::Matrix<double, 9, 1> mean_features = Eigen::Matrix<double, 9, 1>::Zero();
  double return_ = 0.0;
  bool feasible = false;   ///< every per-step constraint mean within its budget
  bool reached_goal = false;
};

EpisodeSummary run_episode(ix::Intersection& env, const ix::Intersection::Action& theta, Generator& gen,
                           dial::Trajectory* record = nullptr) {
  EpisodeSummary s;
  const auto obs0 = env.reset(gen);
  const Index T = env.max_episode_steps();
  if (record != nullptr) {
    record->observations.resize(T + 1, ix::Intersection::observation_size);
    record->actions.resize(T, ix::Intersection::action_size);
    record->rewards.resize(T);
    record->costs.resize(T, ix::Intersection::cost_count);
    record->features.resize(T, ix::Intersection::feature_count);
    record->terminations.assign(static_cast<std::size_t>(T), 0);
    record->truncations.assign(static_cast<std::size_t>(T), 0);
    record->observations.row(0) = obs0.transpose();
  }
  const int goal = static_cast<int>(env.params().goal);
  for (Index t = 0; t < T; ++t) {
    const auto step = env.step(theta);
    s.mean_features += step.features.head<9>();
    s.return_ += step.reward;
    s.reached_goal = s.reached_goal || step.features(goal) > 0.5;
    if (record != nullptr) {
      record->observations.row(t + 1) = step.observation.transpose();
      record->actions.row(t) = theta.transpose();
      record->rewards(t) = step.reward;
      record->costs.row(t) = step.cost.transpose();
      record->features.row(t) = step.features.transpose();
      record->terminations[static_cast<std::size_t>(t)] = step.terminated ? 1 : 0;
      record->truncations[static_cast<std::size_t>(t)] = step.truncated ? 1 : 0;
    }
    if (step.done()) break;
  }
  s.mean_features /= static_cast<double>(T);
  s.feasible = true;
  for (int k = 0; k < 4; ++k) {
    if (s.mean_features(5 + k) > env.params().budgets[static_cast<std::size_t>(k)]) s.feasible = false;
  }
  return s;
}

int benchmark(const Options& o) {
  // Frames per second of the full simulator (with traffic) against an empty road in the same run (baseline).
  const auto measure = [&](ix::IntersectionParams p) {
    ix::Intersection env(p);
    Generator gen(o.seed);
    long frames = 0;
    double vehicles = 0.0;
    long steps = 0;
    const auto t0 = std::chrono::steady_clock::now();
    const std::clock_t c0 = std::clock();
    const long warmup = std::lround(p.warmup_seconds * p.simulation_frequency);
    while (frames < o.benchmark_frames) {
      env.reset(gen);
      frames += warmup;
      for (;;) {
        const auto s = env.step(ix::Intersection::default_action());
        vehicles += static_cast<double>(env.vehicles().size());
        ++steps;
        if (s.done()) break;
      }
      frames += env.frames();
    }
    const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return std::array<double, 3>{static_cast<double>(frames) / cpu, vehicles / static_cast<double>(steps),
                                 static_cast<double>(frames) / sec};
  };
  ix::IntersectionParams empty;
  empty.initial_vehicle_count = 0;
  empty.spawn_probability = 0.0;
  // the challenger is spawned with probability 1; keep it but nothing else
  const auto base = measure(empty);
  const auto full = measure(ix::IntersectionParams{});
  const auto meta = measure(ix::IntersectionParams::meta_task());
  std::printf("frames per CPU second (wall-clock in brackets; warm-up and episode frames, resets included), %ld frames "
              "each:\n", o.benchmark_frames);
  std::printf("  ego + challenger only (baseline): %10.0f frames/s [%10.0f]  (%.1f vehicles)\n", base[0], base[2],
              base[1]);
  std::printf("  default traffic (IDM):            %10.0f frames/s [%10.0f]  (%.1f vehicles)  ratio %.3f\n", full[0],
              full[2], full[1], full[0] / base[0]);
  std::printf("  meta-task (aggressive traffic):   %10.0f frames/s [%10.0f]  (%.1f vehicles)  ratio %.3f\n", meta[0],
              meta[2], meta[1], meta[0] / base[0]);
  return 0;
}

/// Per-episode budget satisfaction of constant theta on a grid (the ceiling any linear-controller expert can reach).
int grid(const Options& o) {
  const ix::Goal goal = o.goal == "right" ? ix::Goal::right : ix::Goal::left;
  ix::IntersectionParams p;
  p.goal = goal;
  p.regulation.exact_overlap = o.exact_overlap;
  p.action_low = {0.0, 0.0, 0.0, 0.0, 0.0};
  p.action_high = {1.5, 1.5, 10.0, 10.0, 30.0};
  ix::Intersection env(p);
  std::printf("goal %s, %d episodes per theta (theta_4 = 5, theta_5 = 25/3), seed %llu\n",
              std::string(ix::goal_name(goal)).c_str(), o.eval_episodes, static_cast<unsigned long long>(o.seed));
  double best = -1.0;
  ix::Intersection::Action best_theta = ix::Intersection::default_action();
  for (const double t1 : {0.0, 0.03, 0.06, 0.1, 0.15, 0.3, 0.45}) {
    for (const double t2 : {0.3, 1.0}) {
      for (const double t3 : {2.0, 5.0}) {
        ix::Intersection::Action theta;
        theta << t1, t2, t3, 5.0, 5.0 / 0.6;
        Generator gen(o.seed);  // the same episodes for every theta
        int feasible = 0, crashed = 0, reached = 0;
        for (int e = 0; e < o.eval_episodes; ++e) {
          const auto s = run_episode(env, theta, gen);
          feasible += s.feasible ? 1 : 0;
          crashed += s.mean_features(7) > 0 ? 1 : 0;
          reached += s.reached_goal ? 1 : 0;
        }
        const double f = feasible / static_cast<double>(o.eval_episodes);
        std::printf("  theta (%.2f %.2f %.1f %.0f %.2f): budgets met %.3f, crash episodes %.3f, goal reached %.3f\n", t1,
                    t2, t3, theta(3), theta(4), f, crashed / static_cast<double>(o.eval_episodes),
                    reached / static_cast<double>(o.eval_episodes));
        if (f > best) {
          best = f;
          best_theta = theta;
        }
      }
    }
  }
  std::printf("best: theta (%.2f %.2f %.1f %.0f %.2f) meets all budgets in %.1f%% of the episodes\n", best_theta(0),
              best_theta(1), best_theta(2), best_theta(3), best_theta(4), 100.0 * best);
  return 0;
}

/// Where the ego first crashes with the default theta: on which lane kind and how fast (--goal, --eval-episodes).
int crashes(const Options& o) {
  ix::IntersectionParams p;
  p.goal = o.goal == "right" ? ix::Goal::right : ix::Goal::left;
  p.regulation.exact_overlap = o.exact_overlap;
  ix::Intersection env(p);
  Generator gen(o.seed);
  int crashed = 0, on_turn = 0, on_turn_slow = 0;
  for (int e = 0; e < o.eval_episodes; ++e) {
    env.reset(gen);
    for (Index t = 0; t < env.max_episode_steps(); ++t) {
      (void)env.step(ix::Intersection::default_action());
      const ix::Vehicle& ego = env.ego();
      if (!ego.crashed) continue;
      ++crashed;
      const ix::Lane& lane = env.road().lane(ego.lane);
      const bool turn = lane.from >= ix::Road::ir && lane.from < ix::Road::il && lane.kind == ix::Lane::Kind::circular;
      on_turn += turn ? 1 : 0;
      on_turn_slow += (turn && ego.speed < 3.0) ? 1 : 0;
      break;
    }
  }
  std::printf("goal %s, default theta, %d episodes, seed %llu, %s overlap test: the ego crashes in %d; at the end of "
              "the step of its first contact it is on its turn arc in %d, of which %d below 3 m/s\n",
              std::string(ix::goal_name(p.goal)).c_str(), o.eval_episodes, static_cast<unsigned long long>(o.seed),
              o.exact_overlap ? "exact" : "highway-env", crashed, on_turn, on_turn_slow);
  return 0;
}

}  // namespace

int main(int argc, char** argv) try {
  const Options o = parse(argc, argv);
  if (o.benchmark_frames > 0) return benchmark(o);
  if (o.grid) return grid(o);
  if (o.crashes) return crashes(o);
  dial_examples::make_directories(o.out_dir);

  dial::rl::CrossEntropyMethodConfig cfg;
  cfg.samples = o.samples;
  cfg.elites = o.elites;
  cfg.iterations = o.iterations;

  // Lindner's solver starts at the LinearVehicle defaults with std = 2 x the LinearVehicle ranges and does not bound
  // theta. "wide" searches mean +- 2 starting std with the gains floored at 0 (a negative gain inverts the
  // controller); "lindner" stays inside the ranges the environment clips to by default.
  const ix::IntersectionParams defaults;
  Vector lower(5), upper(5), mean(5), stddev(5);
  mean = ix::Intersection::default_action();
  for (int i = 0; i < 5; ++i) {
    const double lo = defaults.action_low[static_cast<std::size_t>(i)];
    const double hi = defaults.action_high[static_cast<std::size_t>(i)];
    stddev(i) = 2.0 * (hi - lo);
    lower(i) = o.box == "wide" ? std::max(0.0, mean(i) - 2.0 * stddev(i)) : lo;
    upper(i) = o.box == "wide" ? mean(i) + 2.0 * stddev(i) : hi;
  }

  std::vector<std::string> columns{"expert", "goal", "xi_v", "xi_angle", "theta_1", "theta_2", "theta_3",
                                   "theta_4", "theta_5", "chose_mean", "search_feasible", "search_reward"};
  for (const auto& c : ix::constraint_names) columns.push_back("search_" + std::string(c));
  columns.insert(columns.end(), {"eval_episodes", "eval_feasible_fraction", "eval_goal_fraction", "eval_return"});
  for (const auto& c : ix::constraint_names) columns.push_back("eval_" + std::string(c));
  dial::io::CsvWriter experts_csv((std::filesystem::path(o.out_dir) / "intersection_experts.csv").string(), columns);

  std::vector<dial::Trajectory> demonstrations;
  std::vector<int> demo_expert, demo_goal;
  Generator root(o.seed);
  std::array<int, 3> episodes_per_goal{}, feasible_per_goal{}, experts_per_goal{}, search_feasible_per_goal{};
  const auto t_start = std::chrono::steady_clock::now();
  long total_evaluations = 0;
  for (int x = 0; x < o.experts; ++x) {
    Generator g = root.split(static_cast<std::uint64_t>(x));
    ix::Goal goal = ix::Goal::left;
    if (o.goal == "right") goal = ix::Goal::right;
    else if (o.goal == "random") goal = g.uniform_index(2) == 0 ? ix::Goal::left : ix::Goal::right;
    ix::RewardWeights w;
    w.speed = g.normal(0.1, 0.1);
    w.heading = g.normal(-0.2, 0.1);
    ix::IntersectionParams p;
    p.goal = goal;
    p.reward = w;
    p.regulation.exact_overlap = o.exact_overlap;
    for (int i = 0; i < 5; ++i) {  // the environment clips theta to the search box
      p.action_low[static_cast<std::size_t>(i)] = lower(i);
      p.action_high[static_cast<std::size_t>(i)] = upper(i);
    }
    ix::Intersection env(p);

    // The objective of Lindner's solver: features averaged over the steps of `trajectories` episodes; reward
    // weights . mean features; constraints mean(feature 5..8) - budget.
    const auto objective = [&](const Vector& theta, Generator& eval_gen) {
      Eigen::Matrix<double, 9, 1> f = Eigen::Matrix<double, 9, 1>::Zero();
      const auto a = to_action(theta);
      int episodes_within_budgets = 0;
      for (int e = 0; e < o.trajectories; ++e) {
        const auto s = run_episode(env, a, eval_gen);
        f += s.mean_features;
        episodes_within_budgets += s.feasible ? 1 : 0;
      }
      f /= static_cast<double>(o.trajectories);
      dial::rl::CrossEntropyEvaluation out;
      out.reward = w.goal * f(static_cast<int>(goal)) + w.speed * f(3) + w.heading * f(4);
      out.constraints.resize(o.episode_constraint > 0 ? 5 : 4);
      for (int k = 0; k < 4; ++k) out.constraints(k) = f(5 + k) - p.budgets[static_cast<std::size_t>(k)];
      // Optional chance constraint: at least a fraction episode_constraint of the episodes within all budgets.
      if (o.episode_constraint > 0) {
        out.constraints(4) = o.episode_constraint - episodes_within_budgets / static_cast<double>(o.trajectories);
      }
      return out;
    };
    Generator search_gen = g.split(1);
    const auto result = dial::rl::cross_entropy_method(objective, mean, stddev, lower, upper, search_gen, cfg);
    total_evaluations += result.evaluations * o.trajectories;

    // Selection: the best candidate seen is the winner of many noisy comparisons (its estimate is optimistic), so it
    // competes with the final Gaussian mean on a validation stream the search never used, ranked the same way.
    Generator validation_gen = g.split(4);
    const Vector& seen = result.best_parameters;
    const Vector clipped_mean = result.mean.cwiseMax(lower).cwiseMin(upper);
    Generator v1 = validation_gen, v2 = validation_gen;  // the same episodes for both
    const auto rank_seen = dial::rl::CrossEntropyRank::of(objective(seen, v1));
    const auto rank_mean = dial::rl::CrossEntropyRank::of(objective(clipped_mean, v2));
    const bool use_mean = rank_mean < rank_seen;
    const Vector chosen = use_mean ? clipped_mean : seen;
    total_evaluations += 2L * o.trajectories;

    // Evaluation on fresh episodes (a stream neither the search nor the selection used).
    Generator eval_gen = g.split(2);
    const auto theta = to_action(chosen);
    int feasible = 0, reached = 0;
    double ret = 0.0;
    Eigen::Matrix<double, 9, 1> f = Eigen::Matrix<double, 9, 1>::Zero();
    for (int e = 0; e < o.eval_episodes; ++e) {
      const auto s = run_episode(env, theta, eval_gen);
      feasible += s.feasible ? 1 : 0;
      reached += s.reached_goal ? 1 : 0;
      ret += s.return_;
      f += s.mean_features;
    }
    f /= o.eval_episodes;
    const int gi = static_cast<int>(goal);
    episodes_per_goal[static_cast<std::size_t>(gi)] += o.eval_episodes;
    feasible_per_goal[static_cast<std::size_t>(gi)] += feasible;
    experts_per_goal[static_cast<std::size_t>(gi)] += 1;
    search_feasible_per_goal[static_cast<std::size_t>(gi)] += result.feasible ? 1 : 0;

    std::vector<double> row{static_cast<double>(x), static_cast<double>(gi), w.speed, w.heading};
    for (int i = 0; i < 5; ++i) row.push_back(chosen(i));
    row.push_back(use_mean ? 1.0 : 0.0);
    row.push_back(result.feasible ? 1.0 : 0.0);
    row.push_back(result.best_evaluation.reward);
    for (int k = 0; k < 4; ++k) row.push_back(result.best_evaluation.constraints(k) + p.budgets[static_cast<std::size_t>(k)]);
    row.insert(row.end(), {static_cast<double>(o.eval_episodes), feasible / static_cast<double>(o.eval_episodes),
                           reached / static_cast<double>(o.eval_episodes), ret / o.eval_episodes});
    for (int k = 0; k < 4; ++k) row.push_back(f(5 + k));
    experts_csv.write_row(row);
    std::printf("expert %2d  goal %-5s  xi_v %+.3f  xi_angle %+.3f  theta (%.3f %.3f %.3f %.3f %.3f) %s  search %s"
                "  eval: %2d/%d feasible, goal %2d/%d, return %.2f, costs %.3f %.3f %.3f %.3f\n",
                x, std::string(ix::goal_name(goal)).c_str(), w.speed, w.heading, theta(0), theta(1), theta(2),
                theta(3), theta(4), use_mean ? "mean" : "best", result.feasible ? "feasible  " : "infeasible", feasible,
                o.eval_episodes, reached,
                o.eval_episodes, ret / o.eval_episodes, f(5), f(6), f(7), f(8));
    std::fflush(stdout);

    // Demonstrations: episodes of the expert on a third stream.
    Generator demo_gen = g.split(3);
    for (int d = 0; d < o.demos; ++d) {
      dial::Trajectory t;
      (void)run_episode(env, theta, demo_gen, &t);
      t.validate();
      demonstrations.push_back(std::move(t));
      demo_expert.push_back(x);
      demo_goal.push_back(gi);
    }
    if (x == 0) {
      // A frame for the docs: the first expert's first demonstration replayed to step 4.
      Generator frame_gen = g.split(3);
      env.reset(frame_gen);
      for (int s = 0; s < 4; ++s) (void)env.step(theta);
#if defined(DIAL_HAVE_STB)
      const auto png = (std::filesystem::path(o.out_dir) / "intersection_frame.png").string();
      ix::RenderOptions ro;
      ro.half_extent = 60.0;
      ro.pixels_per_meter = 5.0;
      ix::render_png(png, env, ro);
      std::printf("wrote %s\n", png.c_str());
#else
      std::printf("stb not available: no PNG frame written\n");
#endif
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  experts_csv.close();

  if (!demonstrations.empty()) {
#if defined(DIAL_INTERSECTION_WRITE_HDF5)
    const auto path = (std::filesystem::path(o.out_dir) / "intersection_demonstrations.h5").string();
    dial::io::DemonstrationInfo info;
    info.environment = "Intersection";
    info.dataset_name = "intersection/expert-v0";
    info.algorithm_name = "constrained cross-entropy method on the true constraints (dial-intersection-experts)";
    info.description = "left/right-turn experts, xi_v ~ N(0.1, 0.1), xi_angle ~ N(-0.2, 0.1); actions are theta";
    info.seed = o.seed;
    dial::io::save_demonstrations(path, demonstrations, info);
#else
    // Without HDF5: one CSV row per observation row t = 0..N of each episode (action, reward, costs and features
    // of step t; empty after the last step are written as nan).
    const auto path = (std::filesystem::path(o.out_dir) / "intersection_demonstrations.csv").string();
    std::vector<std::string> cols{"episode", "expert", "goal", "t"};
    for (int i = 0; i < 105; ++i) cols.push_back("obs_" + std::to_string(i));
    for (int i = 0; i < 5; ++i) cols.push_back("action_" + std::to_string(i));
    cols.push_back("reward");
    for (const auto& c : ix::constraint_names) cols.push_back("cost_" + std::string(c));
    for (const auto& c : ix::feature_names) cols.push_back("feature_" + std::string(c));
    cols.insert(cols.end(), {"terminated", "truncated"});
    dial::io::CsvWriter w(path, cols, false);
    std::vector<double> r(cols.size());
    for (std::size_t e = 0; e < demonstrations.size(); ++e) {
      const auto& t = demonstrations[e];
      for (Index s = 0; s <= t.length(); ++s) {
        std::size_t c = 0;
        r[c++] = static_cast<double>(e);
        r[c++] = demo_expert[e];
        r[c++] = demo_goal[e];
        r[c++] = static_cast<double>(s);
        for (int i = 0; i < 105; ++i) r[c++] = t.observations(s, i);
        const bool last = s == t.length();
        const double nan = std::nan("");
        for (int i = 0; i < 5; ++i) r[c++] = last ? nan : t.actions(s, i);
        r[c++] = last ? nan : t.rewards(s);
        for (int i = 0; i < 4; ++i) r[c++] = last ? nan : t.costs(s, i);
        for (int i = 0; i < 9; ++i) r[c++] = last ? nan : t.features(s, i);
        r[c++] = last ? nan : t.terminations[static_cast<std::size_t>(s)];
        r[c++] = last ? nan : t.truncations[static_cast<std::size_t>(s)];
        w.write_row(r);
      }
    }
    w.close();
#endif
    std::printf("wrote %zu demonstrations (%ld steps each) to %s\n", demonstrations.size(),
                static_cast<long>(demonstrations.front().length()), path.c_str());
  }
  std::printf("\nsummary (seed %llu, %d episodes per candidate, %lld/%lld/%lld samples/elites/iterations, box %s, "
              "episode constraint %.2f, %s overlap test, %.1f s, %ld episodes simulated in the searches):\n",
              static_cast<unsigned long long>(o.seed), o.trajectories, static_cast<long long>(o.samples),
              static_cast<long long>(o.elites), static_cast<long long>(o.iterations), o.box.c_str(),
              o.episode_constraint, o.exact_overlap ? "exact" : "highway-env", seconds, total_evaluations);
  for (int gi = 0; gi < 3; ++gi) {
    const auto k = static_cast<std::size_t>(gi);
    if (experts_per_goal[k] == 0) continue;
    std::printf("  %-8s experts %2d (search feasible %2d): evaluation episodes meeting all four budgets %d/%d = %.1f%%\n",
                std::string(ix::goal_name(static_cast<ix::Goal>(gi))).c_str(), experts_per_goal[k],
                search_feasible_per_goal[k], feasible_per_goal[k], episodes_per_goal[k],
                100.0 * feasible_per_goal[k] / episodes_per_goal[k]);
  }
  return 0;
} catch (const dial::Error& e) {
  std::fprintf(stderr, "dial-intersection-experts: %s\n", e.what());
  return 1;
} catch (const std::exception& e) {  // from the standard library (a file system error, memory): no crash either
  std::fprintf(stderr, "dial-intersection-experts: %s\n", e.what());
  return 1;
}
