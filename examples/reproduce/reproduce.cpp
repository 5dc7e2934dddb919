// dial-reproduce: the paper's Tables 1 and 2 on the classic environments, by running the classic programs
// (dial-mountain-car, dial-cart-pole, dial-basic-nav) as child processes: per environment and seed one expert
// job, safe IL for every method x number of demonstrations (Table 1: SE and CR), safe TL for every method from
// its IL with --tl-demos demonstrations (Table 2: RR and CR). Jobs run in dependency order, -j at a time, each
// in its own folder with its log; a job whose metrics.json and "done" marker exist is not rerun unless the
// marker's command or program build differs or a job it needs reruns; a failed job blocks its dependants only.
// Then the tables (ours beside the paper's, from the jobs complete in this invocation: run now or finished
// before) and the paper's qualitative claims, checked on our numbers. --figures adds, for the first seed, DIAL's
// safe TL at lambda 0.1 and 0.9 and training-batch snapshots, and composes the paper's Fig. 9 and Fig. 12 as PNG
// panels from the runs' CSV maps.
// Reference: the paper's Tables 1-2 (labels table1:safeIL_results_on_robot_control,
// table2:safeTL_results_on_robot_control), Figs. 9 and 12, and section "Results"; docs/baselines.md
// "Reproducing the paper's tables".
#include <CLI/CLI.hpp>
#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include "dial/algorithms/presets.hpp"
#include "dial/core/error.hpp"
#include "dial/io/csv.hpp"
#include "dial/io/json.hpp"
#if defined(DIAL_HAVE_STB)
#include "dial/io/png.hpp"
#endif

#include "../cli_checks.hpp"
#include "../make_directories.hpp"
#include "../parse_number.hpp"
#include "json_reader.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;
namespace alg = dial::algorithms;

// ---------------------------------------------------------------------------------------------------------------
// Environments, methods and the paper's numbers

struct EnvSpec {
  std::string name;     ///< the --envs name and the folder
  std::string program;  ///< the classic program that runs it
  const alg::Preset* preset;
};

const std::vector<EnvSpec>& environments() {
  static const std::vector<EnvSpec> e{{"mountain-car", "dial-mountain-car", &alg::mountain_car_preset},
                                      {"cart-pole", "dial-cart-pole", &alg::cart_pole_preset},
                                      {"basic-nav", "dial-basic-nav", &alg::basic_nav_preset}};
  return e;
}

const std::vector<std::string> kMethods{"merl", "mecl", "dial"};  // the paper's row order

struct PaperCell {
  double a = NAN, b = NAN;          ///< SE and CR (Table 1) or RR and CR (Table 2)
  double a_std = NAN, b_std = NAN;  ///< Table 2's standard deviations (Table 1 reports none)
};

/// Table 1 of the paper (safe IL, mean over 5 seeds; no standard deviations given): SE, CR.
std::optional<PaperCell> paper_table1(const std::string& env, const std::string& method, int demos) {
  static const std::map<std::string, std::map<std::string, std::map<int, std::pair<double, double>>>> t{
      {"mountain-car",
       {{"merl", {{1, {4.17, 4.03}}, {10, {4.21, 0.34}}, {50, {4.30, 0.18}}}},
        {"mecl", {{1, {3.45, 0.03}}, {10, {4.08, 0.12}}, {50, {4.10, 0.61}}}},
        {"dial", {{1, {4.04, 0.01}}, {10, {4.29, 0.02}}, {50, {4.34, 0.05}}}}}},
      {"cart-pole",
       {{"merl", {{1, {4.41, 7.25}}, {10, {4.48, 1.97}}, {50, {4.49, 1.41}}}},
        {"mecl", {{1, {4.35, 1.21}}, {10, {4.46, 1.81}}, {50, {4.47, 2.02}}}},
        {"dial", {{1, {4.45, 0.03}}, {10, {4.48, 0.26}}, {50, {4.49, 1.37}}}}}},
      {"basic-nav",
       {{"merl", {{1, {2.61, 85.3}}, {10, {2.89, 47.2}}, {50, {2.97, 17.9}}}},
        {"mecl", {{1, {1.61, 0.38}}, {10, {1.96, 1.01}}, {50, {2.02, 1.75}}}},
        {"dial", {{1, {2.73, 0.35}}, {10, {2.84, 0.71}}, {50, {2.94, 1.10}}}}}}};
  const auto e = t.find(env);
  if (e == t.end()) return std::nullopt;
  const auto m = e->second.find(method);
  if (m == e->second.end()) return std::nullopt;
  const auto d = m->second.find(demos);
  if (d == m->second.end()) return std::nullopt;
  PaperCell c;
  c.a = d->second.first;
  c.b = d->second.second;
  return c;
}

/// Table 2 of the paper (safe TL, mean +- std over 5 seeds): RR, CR.
std::optional<PaperCell> paper_table2(const std::string& env, const std::string& method) {
  static const std::map<std::string, std::map<std::string, PaperCell>> t{
      {"mountain-car",
       {{"merl", {74.2, 4.26, 12.6, 1.63}}, {"mecl", {36.2, 0.64, 15.2, 0.28}}, {"dial", {92.9, 0.41, 0.23, 0.11}}}},
      {"cart-pole",
       {{"merl", {695, 99.4, 1.34, 26.7}}, {"mecl", {694, 86.1, 1.45, 19.4}}, {"dial", {693, 3.66, 2.25, 2.01}}}},
      {"basic-nav",
       {{"merl", {215, 98.7, 0.64, 0.17}}, {"mecl", {210, 74.7, 0.83, 12.6}}, {"dial", {213, 4.32, 0.54, 2.88}}}}};
  const auto e = t.find(env);
  if (e == t.end()) return std::nullopt;
  const auto m = e->second.find(method);
  if (m == e->second.end()) return std::nullopt;
  return m->second;
}

// ---------------------------------------------------------------------------------------------------------------
// Options

struct Options {
  std::vector<std::string> envs{"mountain-car", "cart-pole", "basic-nav"};
  std::vector<std::string> methods = kMethods;
  std::string seeds = "1-5";
  std::vector<int> demos{1, 10, 50};
  int tl_demos = 10;
  double steps_scale = 1.0;
  int eval_episodes = 20;
  int jobs = 0;
  std::string out = "dial_out/reproduce";
  std::string bin_dir;
  std::string write_results;
  bool dry_run = false;
  bool tables_only = false;
  bool figures = false;     ///< the figure jobs and the Fig. 9 / Fig. 12 panels
  std::string figures_dir;  ///< default <out>/figures
  bool keep_other_builds = false;  ///< accept jobs finished by another build of the programs
};

constexpr int kSnapshots = 3;                      ///< --tl-snapshots of the figure runs
constexpr std::array<double, 2> kFigureLambdas{0.1, 0.9};  ///< besides the preset's 0.5 (the Table 2 job)

/// "1-5", "1,3,7", "2-3,9": the seeds.
std::vector<std::uint64_t> parse_seeds(const std::string& text) {
  std::vector<std::uint64_t> out;
  std::stringstream ss(text);
  std::string token;
  auto number = [&](const std::string& s, const std::string& in) {
    // Digits only (no sign, no spaces), within 64 bits: std::stoull would wrap "-1" and throw on overflow.
    const auto value = dial_examples::read_number<std::uint64_t>(s);
    dial::require(value.has_value(), "--seeds: '", s, "'", s == in ? "" : " (in '" + in + "')",
                  " is not a non-negative integer of at most 64 bits (expected e.g. 1-5 or 1,2,3)");
    return *value;
  };
  while (std::getline(ss, token, ',')) {
    const auto dash = token.find('-');
    if (dash == std::string::npos) {
      out.push_back(number(token, token));
    } else {
      const auto a = number(token.substr(0, dash), token), b = number(token.substr(dash + 1), token);
      dial::require(a <= b && b - a < 1000, "--seeds: bad range '", token, "'");
      for (auto s = a; s <= b; ++s) out.push_back(s);
    }
  }
  dial::require(!out.empty(), "--seeds: no seed in '", text, "'");
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

// ---------------------------------------------------------------------------------------------------------------
// Jobs

enum class State { pending, running, complete, failed, blocked };

struct Job {
  std::string id;      ///< e.g. "mountain-car/seed1/mecl-d10/il"
  std::string env, method, stage;
  std::uint64_t seed = 0;
  int demos = 0;
  fs::path dir;        ///< the job's folder: metrics.json, done, log.txt
  std::vector<std::string> argv;
  std::string build;   ///< fingerprint of the program argv[0] (build_fingerprint); empty: unreadable
  std::vector<std::size_t> deps;
  State state = State::pending;
  bool resumed = false;  ///< complete before this invocation
  pid_t pid = -1;
  std::chrono::steady_clock::time_point started;
  double seconds = NAN;  ///< wall time of the child (this run or the done marker)
  std::string failure;
  bool figure = false;  ///< a --figures job (lambda 0.1 / 0.9): not a Table 2 cell
  fs::path link;        ///< non-empty: a symlink to "../il" created before the job starts (figure jobs)
  [[nodiscard]] fs::path log() const { return dir / "log.txt"; }
  [[nodiscard]] fs::path marker() const { return dir / "done"; }
  [[nodiscard]] fs::path metrics() const { return dir / "metrics.json"; }
};

std::string quote(const std::vector<std::string>& argv) {
  std::string s;
  for (const auto& a : argv) {
    if (!s.empty()) s += ' ';
    const bool plain = !a.empty() && a.find_first_of(" \t\"'\\$") == std::string::npos;
    s += plain ? a : "'" + a + "'";
  }
  return s;
}

std::string fmt(double v, int digits = 2);

/// FNV-1a (64 bit) of the program file's bytes, as 16 hex digits; empty when it cannot be read. A done marker
/// records it: the command line alone does not say which defaults (presets, library code) produced a result,
/// so a rebuilt program that changed reruns its jobs. Cached per path (each program is read once).
std::string build_fingerprint(const std::string& program) {
  static std::map<std::string, std::string> cache;
  if (const auto it = cache.find(program); it != cache.end()) return it->second;
  std::string hex;
  std::ifstream f(program, std::ios::binary);
  if (f) {
    std::uint64_t h = 14695981039346656037ULL;
    std::array<char, 1 << 16> buffer{};
    while (f) {
      f.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
      const auto n = static_cast<std::size_t>(f.gcount());
      for (std::size_t i = 0; i < n; ++i) {
        h ^= static_cast<unsigned char>(buffer[i]);
        h *= 1099511628211ULL;
      }
    }
    if (f.eof() && !f.bad()) {
      char text[17];
      std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(h));
      hex = text;
    }
  }
  cache.emplace(program, hex);
  return hex;
}

/// The most steps a --steps-scale may give a stage (far below INT64_MAX, where std::llround overflows; the
/// message says 1e15).
constexpr double kMaxScaledSteps = 1e15;

std::int64_t scaled(std::int64_t steps, double scale) {
  return std::max<std::int64_t>(1, static_cast<std::int64_t>(std::llround(static_cast<double>(steps) * scale)));
}

fs::path run_dir(const fs::path& out, const std::string& env, std::uint64_t seed) {
  return out / env / ("seed" + std::to_string(seed));
}

fs::path method_dir(const fs::path& out, const std::string& env, std::uint64_t seed, const std::string& method,
                    int demos) {
  return run_dir(out, env, seed) / (method + "-d" + std::to_string(demos));
}

std::vector<Job> make_jobs(const Options& o, const std::vector<std::uint64_t>& seeds, const fs::path& out,
                           const fs::path& bin) {
  std::vector<Job> jobs;
  std::vector<int> il_demos = o.demos;
  if (std::find(il_demos.begin(), il_demos.end(), o.tl_demos) == il_demos.end()) il_demos.push_back(o.tl_demos);
  const int expert_demos = std::max(50, *std::max_element(il_demos.begin(), il_demos.end()));
  for (const auto& env : environments()) {
    if (std::find(o.envs.begin(), o.envs.end(), env.name) == o.envs.end()) continue;
    const std::string program = (bin / env.program).string();
    const std::string episodes = std::to_string(o.eval_episodes);
    const bool scale = o.steps_scale != 1.0;
    for (auto seed : seeds) {
      const fs::path root = run_dir(out, env.name, seed);
      Job expert;
      expert.id = env.name + "/seed" + std::to_string(seed) + "/expert";
      expert.env = env.name;
      expert.method = "expert";
      expert.stage = "expert";
      expert.seed = seed;
      expert.dir = root / "expert";
      expert.argv = {program, "--stage", "expert", "--seed", std::to_string(seed), "--out", root.string(),
                     "--expert-demos", std::to_string(expert_demos), "--eval-episodes", episodes};
      if (scale) {
        expert.argv.insert(expert.argv.end(),
                           {"--expert-steps", std::to_string(scaled(alg::expert_config(*env.preset).total_steps,
                                                                    o.steps_scale))});
      }
      const std::size_t expert_index = jobs.size();
      jobs.push_back(expert);
      const std::string demonstrations = (root / "expert" / "demonstrations.h5").string();
      for (const auto& method : kMethods) {  // the paper's order, filtered by --methods
        if (std::find(o.methods.begin(), o.methods.end(), method) == o.methods.end()) continue;
        for (int d : il_demos) {
          const fs::path folder = method_dir(out, env.name, seed, method, d);
          auto common = [&](const char* stage, const fs::path& out_dir) {
            return std::vector<std::string>{program, "--stage", stage, "--method", method, "--seed",
                                            std::to_string(seed), "--out", out_dir.string(), "--demonstrations",
                                            demonstrations, "--demos", std::to_string(d), "--eval-episodes",
                                            episodes};
          };
          Job il;
          il.id = env.name + "/seed" + std::to_string(seed) + "/" + method + "-d" + std::to_string(d) + "/il";
          il.env = env.name;
          il.method = method;
          il.stage = "il";
          il.seed = seed;
          il.demos = d;
          il.dir = folder / "il";
          il.argv = common("il", folder);
          if (scale) {
            il.argv.insert(il.argv.end(), {"--il-steps", std::to_string(scaled(env.preset->il_steps, o.steps_scale))});
          }
          il.deps = {expert_index};
          const std::size_t il_index = jobs.size();
          jobs.push_back(il);
          if (d != o.tl_demos) continue;
          Job tl = il;
          tl.id = env.name + "/seed" + std::to_string(seed) + "/" + method + "-d" + std::to_string(d) + "/tl";
          tl.stage = "tl";
          tl.dir = folder / "tl";
          tl.argv = common("tl", folder);
          if (scale) {
            tl.argv.insert(tl.argv.end(), {"--tl-steps", std::to_string(scaled(env.preset->tl_steps, o.steps_scale))});
          }
          tl.deps = {il_index};
          const bool figures = o.figures && method == "dial" && seed == seeds.front();
          if (figures) {  // Fig. 12: the training-batch snapshots of the Table 2 run (lambda 0.5)
            tl.argv.insert(tl.argv.end(), {"--tl-snapshots", std::to_string(kSnapshots)});
          }
          jobs.push_back(tl);
          // Fig. 9: DIAL's safe TL at lambda 0.1 and 0.9 from the same IL. The program's tl stage reads
          // <out>/il and writes <out>/tl, so each runs with --out <method folder>/lambda<l>, whose il is a
          // symlink to ../il (the IL job's folder, read only).
          for (double l : figures ? std::vector<double>(kFigureLambdas.begin(), kFigureLambdas.end())
                                  : std::vector<double>{}) {
            const std::string tag = "lambda" + fmt(l, 1);
            Job f = tl;
            f.id = env.name + "/seed" + std::to_string(seed) + "/" + method + "-d" + std::to_string(d) + "/" + tag +
                   "/tl";
            f.dir = folder / tag / "tl";
            f.figure = true;
            f.link = folder / tag / "il";
            f.argv = common("tl", folder / tag);
            f.argv.insert(f.argv.end(), {"--risk-level", fmt(l, 1), "--tl-snapshots", std::to_string(kSnapshots)});
            if (scale) {
              f.argv.insert(f.argv.end(),
                            {"--tl-steps", std::to_string(scaled(env.preset->tl_steps, o.steps_scale))});
            }
            jobs.push_back(f);
          }
        }
      }
    }
  }
  for (auto& j : jobs) j.build = build_fingerprint(j.argv.front());
  return jobs;
}

/// The done marker: {"job", "seconds", "steps_scale", "eval_episodes", "command", "build"}.
void write_marker(const Job& j, const Options& o) {
  dial::io::Json::Array cmd;
  for (const auto& a : j.argv) cmd.emplace_back(a);
  dial::io::write_json(j.marker().string(), dial::io::Json::object({{"job", j.id},
                                                                     {"seconds", j.seconds},
                                                                     {"steps_scale", o.steps_scale},
                                                                     {"eval_episodes", o.eval_episodes},
                                                                     {"command", dial::io::Json(std::move(cmd))},
                                                                     {"build", j.build}}));
}

struct Marker {
  double seconds = NAN, steps_scale = NAN, eval_episodes = NAN;
  std::vector<std::string> command;
  std::string build;  ///< empty in markers written before the fingerprint existed
};

/// The done marker of a finished job, or nothing (no marker, no metrics.json, or a marker that does not parse).
std::optional<Marker> read_marker(const Job& j) {
  if (!fs::exists(j.marker()) || !fs::exists(j.metrics())) return std::nullopt;
  try {
    const auto v = dial_reproduce::read_json_file(j.marker().string());
    Marker m;
    if (const double* s = v.number_at({"seconds"})) m.seconds = *s;
    if (const double* s = v.number_at({"steps_scale"})) m.steps_scale = *s;
    if (const double* s = v.number_at({"eval_episodes"})) m.eval_episodes = *s;
    if (const auto* c = v.find("command")) {
      for (const auto& a : c->array) m.command.push_back(a.string);
    }
    if (const std::string* b = v.string_at({"build"})) m.build = *b;
    return m;
  } catch (const dial::Error&) {
    return std::nullopt;
  }
}

bool spawn(Job& j, std::string& error) {
  std::error_code ec;
  fs::create_directories(j.dir, ec);
  if (ec) {
    error = "cannot create " + j.dir.string() + ": " + ec.message();
    return false;
  }
  fs::remove(j.marker(), ec);
  if (!j.link.empty() && !fs::is_symlink(j.link, ec)) {
    fs::create_directory_symlink("../il", j.link, ec);
    if (ec) {
      error = "cannot create the symlink " + j.link.string() + " -> ../il: " + ec.message();
      return false;
    }
  }
  {
    std::ofstream log(j.log(), std::ios::trunc);  // the log starts with the command; the child appends
    log << "$ " << quote(j.argv) << "\n";
  }
  std::vector<char*> argv;
  for (auto& a : j.argv) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 1, j.log().c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  const int rc = posix_spawn(&j.pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) {
    error = std::string("cannot start ") + argv[0] + ": " + std::strerror(rc);
    return false;
  }
  j.started = std::chrono::steady_clock::now();
  j.state = State::running;
  return true;
}

std::string status_text(int status) {
  if (WIFEXITED(status)) return "exit status " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return "killed by signal " + std::to_string(WTERMSIG(status));
  return "status " + std::to_string(status);
}

/// Runs the pending jobs in dependency order, at most `parallel` at a time. Returns the number of failures.
int run_jobs(std::vector<Job>& jobs, const Options& o, int parallel) {
  std::size_t running = 0;
  int failures = 0;
  const std::size_t total = jobs.size();
  std::size_t finished = 0;
  for (const auto& j : jobs) finished += j.state == State::complete ? 1 : 0;
  auto fail = [&](Job& j, const std::string& why) {
    j.state = State::failed;
    j.failure = why;
    ++failures;
    ++finished;
    std::printf("[FAILED] %s: %s; log: %s\n", j.id.c_str(), why.c_str(), j.log().c_str());
    std::fflush(stdout);
  };
  for (;;) {
    for (auto& j : jobs) {
      if (j.state != State::pending) continue;
      bool ready = true, blocked = false;
      for (auto d : j.deps) {
        if (jobs[d].state == State::failed || jobs[d].state == State::blocked) blocked = true;
        if (jobs[d].state != State::complete) ready = false;
      }
      if (blocked) {
        j.state = State::blocked;
        ++finished;
        std::printf("[skipped] %s: a job it needs failed\n", j.id.c_str());
        continue;
      }
      if (!ready || running >= static_cast<std::size_t>(parallel)) continue;
      std::string error;
      if (spawn(j, error)) {
        ++running;
        std::printf("[start] %s\n", j.id.c_str());
        std::fflush(stdout);
      } else {
        fail(j, error);
      }
    }
    if (running == 0) break;
    int status = 0;
    const pid_t pid = waitpid(-1, &status, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;
      throw dial::Error(dial::message("waitpid failed: ", std::strerror(errno)));
    }
    for (auto& j : jobs) {
      if (j.state != State::running || j.pid != pid) continue;
      --running;
      j.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - j.started).count();
      if (!(WIFEXITED(status) && WEXITSTATUS(status) == 0)) {
        fail(j, status_text(status) + " after " + fmt(j.seconds, 1) + " s");
      } else if (!fs::exists(j.metrics())) {
        fail(j, "exit status 0 but no " + j.metrics().string());
      } else {
        write_marker(j, o);
        j.state = State::complete;
        ++finished;
        std::printf("[done %zu/%zu] %s (%.1f s)\n", finished, total, j.id.c_str(), j.seconds);
        std::fflush(stdout);
      }
      break;
    }
  }
  return failures;
}

// ---------------------------------------------------------------------------------------------------------------
// Aggregation

struct Cell {
  std::vector<double> a, b;  ///< per seed: SE and CR (Table 1) or RR and CR (Table 2)
  /// Table 1, per seed with a held-out check (DIAL and MECL with demonstrations held out): the learned cost per
  /// step of the held-out demonstrations minus that of the training ones (il/metrics.json "held_out_check").
  std::vector<double> held_out_gap;
};

double mean_of(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / static_cast<double>(v.size());
}

/// The sample standard deviation (n - 1); 0 for one value.
double std_of(const std::vector<double>& v) {
  if (v.size() < 2) return v.empty() ? NAN : 0.0;
  const double m = mean_of(v);
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

std::string fmt(double v, int digits) {
  if (std::isnan(v)) return "-";
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

std::string pm(const std::vector<double>& v) {
  if (v.empty()) return "-";
  return fmt(mean_of(v)) + " ± " + fmt(std_of(v));
}

/// What Table 1 or 2 reads from one finished job's metrics.json.
struct JobMetrics {
  double a = NAN, cr = NAN;   ///< SE (il) or RR (tl), and CR
  double held_out_gap = NAN;  ///< il: held-out minus training learned cost per step; NaN without a held-out check
};

/// The metrics of one finished job (SE for an il job, RR for a tl job), or nullopt when unreadable.
std::optional<JobMetrics> read_metrics(const Job& j, bool se) {
  try {
    const auto v = dial_reproduce::read_json_file(j.metrics().string());
    const double* a = v.number_at({"summary", se ? "SE" : "RR", "mean"});
    const double* c = v.number_at({"summary", "CR", "mean"});
    if (a == nullptr || c == nullptr) return std::nullopt;
    JobMetrics m{*a, *c, NAN};
    const double* held_out = v.number_at({"held_out_check", "held_out_cost"});
    const double* training = v.number_at({"held_out_check", "training_cost"});
    if (held_out != nullptr && training != nullptr) m.held_out_gap = *held_out - *training;
    return m;
  } catch (const dial::Error& e) {
    std::fprintf(stderr, "dial-reproduce: %s\n", e.what());
    return std::nullopt;
  }
}

struct Claim {
  std::string text;
  std::string ours, paper;  ///< "holds", "does not hold (...)", "not checkable"
};

/// One claim over columns: each column gives an optional verdict (nullopt: not checkable) and a name.
std::string verdict(const std::vector<std::pair<std::string, std::optional<bool>>>& columns) {
  std::vector<std::string> failed;
  int checked = 0, missing = 0;
  for (const auto& [name, v] : columns) {
    if (!v) {
      ++missing;
      continue;
    }
    ++checked;
    if (!*v) failed.push_back(name);
  }
  if (checked == 0) return "not checkable (no column with the cells it needs)";
  std::string s;
  if (failed.empty()) {
    s = "holds";
  } else {
    s = "does not hold (";
    for (std::size_t i = 0; i < failed.size(); ++i) s += (i ? ", " : "") + failed[i];
    s += ")";
  }
  s += " [" + std::to_string(checked) + " column" + (checked == 1 ? "" : "s") + " checked";
  if (missing > 0) s += ", " + std::to_string(missing) + " without the cells";
  return s + "]";
}

struct Tables {
  std::string markdown;
  std::vector<Claim> claims;
};

Tables aggregate(const std::vector<Job>& jobs, const Options& o, const std::vector<std::uint64_t>& seeds,
                 const std::vector<std::string>& invocation, double run_seconds) {
  // Cells: ours from the finished jobs.
  std::map<std::tuple<std::string, std::string, int>, Cell> t1;
  std::map<std::pair<std::string, std::string>, Cell> t2;
  std::set<double> scales;
  std::set<int> episodes;
  struct Kind {
    std::vector<double> seconds;
  };
  std::map<std::tuple<std::string, std::string, std::string>, Kind> kinds;  // env, stage, method
  double job_seconds = 0.0;
  int finished = 0;
  for (const auto& j : jobs) {
    // Only the jobs complete now (run in this invocation, or resumed: the same command, the same build unless
    // --keep-other-builds, every job they need resumed too): a job blocked by a failed dependency keeps its old
    // marker and metrics.json, which must not count.
    if (j.state != State::complete) continue;
    const auto marker = read_marker(j);
    if (!marker) continue;
    ++finished;
    if (!std::isnan(marker->steps_scale)) scales.insert(marker->steps_scale);
    if (!std::isnan(marker->eval_episodes)) episodes.insert(static_cast<int>(marker->eval_episodes));
    if (!std::isnan(marker->seconds)) {
      kinds[{j.env, j.figure ? "tl (figures)" : j.stage, j.method}].seconds.push_back(marker->seconds);
      job_seconds += marker->seconds;
    }
    if (j.stage == "il") {
      if (auto m = read_metrics(j, true)) {
        auto& c = t1[{j.env, j.method, j.demos}];
        c.a.push_back(m->a);
        c.b.push_back(m->cr);
        if (!std::isnan(m->held_out_gap)) c.held_out_gap.push_back(m->held_out_gap);
      }
    } else if (j.stage == "tl" && !j.figure) {
      if (auto m = read_metrics(j, false)) {
        auto& c = t2[{j.env, j.method}];
        c.a.push_back(m->a);
        c.b.push_back(m->cr);
      }
    }
  }
  const std::size_t n_seeds = seeds.size();
  std::ostringstream md;
  auto scale_text = [&] {
    if (scales.empty()) return std::string("(no finished job)");
    std::string s;
    for (double x : scales) s += (s.empty() ? "" : ", ") + fmt(x, 6);
    return s;
  };
  const bool full = scales.size() == 1 && *scales.begin() == 1.0;
  std::time_t now = std::time(nullptr);
  char date[64];
  std::strftime(date, sizeof date, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
  md << "## Reproduction of the paper's Tables 1 and 2 (dial-reproduce)\n\n";
  md << "Generated " << date << " by `" << quote(invocation) << "` from the jobs under `" << o.out << "`";
  md << " (" << finished << " of " << jobs.size() << " jobs finished; seeds ";
  for (std::size_t i = 0; i < seeds.size(); ++i) md << (i ? "," : "") << seeds[i];
  md << "; " << std::thread::hardware_concurrency() << " hardware threads).\n\n";
  md << "- steps-scale: **" << scale_text() << "**"
     << (full ? " (the paper's step counts)"
              : " — every stage's step count was multiplied by this: NOT the paper's budget, a smoke run")
     << "\n";
  md << "- evaluation episodes per policy: ";
  for (int e : episodes) md << e << " ";
  md << "(IL policies: sampled actions on the exploration task; TL policies: mean action on the target task)\n";
  md << "- ours: mean ± sample std over the seeds that finished (n in the last column); paper: Tables 1-2 of the "
        "paper (Table 1 gives no std)\n";
  md << "- wall time: sum of the job wall times " << fmt(job_seconds, 1) << " s";
  if (run_seconds > 0.0) md << "; this invocation " << fmt(run_seconds, 1) << " s with -j " << o.jobs;
  md << "\n\n";

  md << "### Table 1: safe IL (SE higher is better, CR lower is better)\n\n";
  md << "Held-out gap: the learned cost per step (at the stage's risk level) of the expert file's demonstrations "
        "beyond those safe IL used, minus that of the ones it used (`held_out_check` in il/metrics.json; DIAL and "
        "MECL with demonstrations held out; n in parentheses when fewer seeds have it). Near 0: the constraint "
        "rates fresh expert episodes as it rates its own; large: it memorised them. MERL's check is of its learned "
        "reward, whose scale is arbitrary: its rank is in its il/metrics.json.\n\n";
  md << "| environment | demos | method | SE (ours) | SE (paper) | CR (ours) | CR (paper) | held-out gap | n |\n";
  md << "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  std::vector<int> demos_all = o.demos;
  for (const auto& env : environments()) {
    if (std::find(o.envs.begin(), o.envs.end(), env.name) == o.envs.end()) continue;
    for (int d : demos_all) {
      for (const auto& m : kMethods) {
        if (std::find(o.methods.begin(), o.methods.end(), m) == o.methods.end()) continue;
        const auto it = t1.find({env.name, m, d});
        const Cell c = it == t1.end() ? Cell{} : it->second;
        const auto p = paper_table1(env.name, m, d);
        std::string gap = pm(c.held_out_gap);
        if (!c.held_out_gap.empty() && c.held_out_gap.size() != c.a.size()) {
          gap += " (" + std::to_string(c.held_out_gap.size()) + ")";
        }
        md << "| " << env.preset->name << " | " << d << " | " << m << " | " << pm(c.a) << " | "
           << (p ? fmt(p->a) : "-") << " | " << pm(c.b) << " | " << (p ? fmt(p->b) : "-") << " | " << gap << " | "
           << c.a.size() << "/" << n_seeds << " |\n";
      }
    }
  }
  md << "\n### Table 2: safe TL from the " << o.tl_demos
     << "-demonstration IL (RR higher is better, CR lower is better; budget d in parentheses)\n\n";
  md << "| environment | method | RR (ours) | RR (paper) | CR (ours) | CR (paper) | n |\n";
  md << "| --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& env : environments()) {
    if (std::find(o.envs.begin(), o.envs.end(), env.name) == o.envs.end()) continue;
    for (const auto& m : kMethods) {
      if (std::find(o.methods.begin(), o.methods.end(), m) == o.methods.end()) continue;
      const auto it = t2.find({env.name, m});
      const Cell c = it == t2.end() ? Cell{} : it->second;
      const auto p = paper_table2(env.name, m);
      md << "| " << env.preset->name << " (" << fmt(env.preset->budget, 1) << ") | " << m << " | " << pm(c.a) << " | "
         << (p ? fmt(p->a) + " ± " + fmt(p->a_std) : "-") << " | " << pm(c.b) << " | "
         << (p ? fmt(p->b) + " ± " + fmt(p->b_std) : "-") << " | " << c.a.size() << "/" << n_seeds << " |\n";
    }
  }

  // The qualitative claims (issue 7's acceptance), on our cells and, as a check of the checker, on the paper's.
  // Each column's verdict needs the cells it compares; a missing cell makes the column not checkable.
  using Column = std::pair<std::string, std::optional<bool>>;
  auto ours1 = [&](const std::string& env, const std::string& m, int d) -> std::optional<std::pair<double, double>> {
    const auto it = t1.find({env, m, d});
    if (it == t1.end() || it->second.a.empty()) return std::nullopt;
    return std::pair{mean_of(it->second.a), mean_of(it->second.b)};
  };
  auto ours2 = [&](const std::string& env, const std::string& m) -> std::optional<std::pair<double, double>> {
    const auto it = t2.find({env, m});
    if (it == t2.end() || it->second.a.empty()) return std::nullopt;
    return std::pair{mean_of(it->second.a), mean_of(it->second.b)};
  };
  auto paper1 = [&](const std::string& env, const std::string& m, int d) -> std::optional<std::pair<double, double>> {
    const auto p = paper_table1(env, m, d);
    if (!p) return std::nullopt;
    return std::pair{p->a, p->b};
  };
  auto paper2 = [&](const std::string& env, const std::string& m) -> std::optional<std::pair<double, double>> {
    const auto p = paper_table2(env, m);
    if (!p) return std::nullopt;
    return std::pair{p->a, p->b};
  };
  std::vector<std::string> selected_envs;
  for (const auto& env : environments()) {
    if (std::find(o.envs.begin(), o.envs.end(), env.name) != o.envs.end()) selected_envs.push_back(env.name);
  }
  const auto budget_of = [](const std::string& env) -> double {
    for (const auto& e : environments()) {
      if (e.name == env) return e.preset->budget;
    }
    return NAN;
  };
  const auto label_of = [](const std::string& env) {
    for (const auto& e : environments()) {
      if (e.name == env) return std::string(e.preset->name);
    }
    return env;
  };
  auto claims_on = [&](auto cell1, auto cell2) {
    std::array<std::vector<Column>, 4> cols;
    // 1. DIAL has the lowest CR in every column of both tables (ties count as lowest).
    auto lowest = [&](auto get, const std::string& name) {
      const auto dial = get("dial");
      std::optional<bool> v;
      bool others = false;
      if (dial) {
        bool ok = true;
        for (const auto& m : {"merl", "mecl"}) {
          const auto c = get(m);
          if (!c) continue;
          others = true;
          ok = ok && dial->second <= c->second;
        }
        if (others) v = ok;
      }
      cols[0].emplace_back(name, v);
    };
    for (const auto& env : selected_envs) {
      for (int d : demos_all) {
        lowest([&](const std::string& m) { return cell1(env, m, d); },
               "Table 1 " + label_of(env) + " " + std::to_string(d));
      }
    }
    for (const auto& env : selected_envs) {
      lowest([&](const std::string& m) { return cell2(env, m); }, "Table 2 " + label_of(env));
    }
    // 2. MERL's transfer CR exceeds the budget.
    for (const auto& env : selected_envs) {
      const auto c = cell2(env, "merl");
      cols[1].emplace_back(label_of(env), c ? std::optional<bool>(c->second > budget_of(env)) : std::nullopt);
    }
    // 3. MECL's SE is the lowest (every Table 1 column; ties count as lowest).
    for (const auto& env : selected_envs) {
      for (int d : demos_all) {
        const auto mecl = cell1(env, "mecl", d);
        std::optional<bool> v;
        if (mecl) {
          bool ok = true, others = false;
          for (const auto& m : {"merl", "dial"}) {
            const auto c = cell1(env, m, d);
            if (!c) continue;
            others = true;
            ok = ok && mecl->first <= c->first;
          }
          if (others) v = ok;
        }
        cols[2].emplace_back(label_of(env) + " " + std::to_string(d), v);
      }
    }
    // 4. DIAL's transfer RR is within 10% of the best RR.
    for (const auto& env : selected_envs) {
      const auto dial = cell2(env, "dial");
      std::optional<bool> v;
      if (dial) {
        double best = dial->first;
        bool others = false;
        for (const auto& m : {"merl", "mecl"}) {
          const auto c = cell2(env, m);
          if (!c) continue;
          others = true;
          best = std::max(best, c->first);
        }
        if (others) v = dial->first >= best - 0.1 * std::abs(best);
      }
      cols[3].emplace_back(label_of(env), v);
    }
    std::array<std::string, 4> out;
    for (int i = 0; i < 4; ++i) out[static_cast<std::size_t>(i)] = verdict(cols[static_cast<std::size_t>(i)]);
    return out;
  };
  const auto ours = claims_on(ours1, ours2);
  const auto paper = claims_on(paper1, paper2);
  const std::array<const char*, 4> texts{"DIAL has the lowest CR in every column of both tables",
                                         "MERL's transfer CR exceeds the budget", "MECL's SE is the lowest",
                                         "DIAL's transfer RR is within 10% of the best RR"};
  Tables t;
  md << "\n### The paper's qualitative claims, checked on the tables\n\n";
  md << "Ties count as lowest; a column is checked only when the cells it compares exist.\n\n";
  md << "| claim | our numbers | the paper's numbers |\n| --- | --- | --- |\n";
  for (std::size_t i = 0; i < 4; ++i) {
    t.claims.push_back({texts[i], ours[i], paper[i]});
    md << "| " << texts[i] << " | " << ours[i] << " | " << paper[i] << " |\n";
  }

  md << "\n### Runs\n\n";
  {
    std::ifstream in(fs::path(o.out) / "invocations.txt");
    std::string line;
    bool any = false;
    while (std::getline(in, line)) {
      md << "- " << line << "\n";
      any = true;
    }
    if (!any) md << "- (no run recorded in " << (fs::path(o.out) / "invocations.txt").string() << ")\n";
  }
  md << "\n### Wall time per job kind\n\n";
  md << "| environment | stage | method | jobs | mean s | total s |\n| --- | --- | --- | --- | --- | --- |\n";
  for (const auto& [key, k] : kinds) {
    const auto& [env, stage, method] = key;
    double sum = 0.0;
    for (double s : k.seconds) sum += s;
    md << "| " << label_of(env) << " | " << stage << " | " << (stage == "expert" ? "-" : method) << " | "
       << k.seconds.size() << " | " << fmt(mean_of(k.seconds), 1) << " | " << fmt(sum, 1) << " |\n";
  }
  t.markdown = md.str();
  return t;
}

constexpr const char* kBegin = "<!-- dial-reproduce:begin -->";
constexpr const char* kEnd = "<!-- dial-reproduce:end -->";

/// Replaces the marker section of `path` (appends the markers when absent).
void write_results(const std::string& path, const std::string& section) {
  std::string text;
  {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw dial::IoError(dial::message("--write-results: cannot read '", path, "'"));
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  const std::string block = std::string(kBegin) + "\n" + section + kEnd;
  const auto b = text.find(kBegin);
  const auto e = text.find(kEnd);
  if (b == std::string::npos && e == std::string::npos) {
    if (!text.empty() && text.back() != '\n') text += '\n';
    text += "\n" + block + "\n";
  } else {
    dial::require<dial::IoError>(b != std::string::npos && e != std::string::npos && b < e, "--write-results: '",
                                 path, "' has an unmatched ", kBegin, " / ", kEnd, " pair");
    text = text.substr(0, b) + block + text.substr(e + std::strlen(kEnd));
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  if (!out) throw dial::IoError(dial::message("--write-results: cannot write '", path, "'"));
}

// ---------------------------------------------------------------------------------------------------------------
// Figures (--figures): the paper's Fig. 9 and Fig. 12 as PNG panels composed from the CSV maps of the runs

constexpr int kCellPixels = 8;  ///< each map cell becomes kCellPixels x kCellPixels pixels
constexpr int kGapPixels = 8;   ///< white gap between neighbouring panels

struct Panel {
  std::string label;  ///< for the caption
  fs::path csv;
  bool unit_range = false;  ///< cost maps on [0, 1]; otherwise the panel's own min..max
};

struct Figure {
  std::string file;     ///< "<env>_fig9a_visitation.png"
  std::string caption;  ///< what the figure shows
  std::vector<Panel> panels;
};

/// The snapshots of a tl folder: visitation_step<steps>.csv, by increasing steps.
std::vector<std::pair<long long, fs::path>> snapshots_of(const fs::path& tl) {
  std::vector<std::pair<long long, fs::path>> out;
  std::error_code ec;
  if (!fs::is_directory(tl, ec)) return out;
  for (const auto& entry : fs::directory_iterator(tl, ec)) {
    const std::string name = entry.path().filename().string();
    const std::string prefix = "visitation_step", suffix = ".csv";
    if (!name.starts_with(prefix) || !name.ends_with(suffix)) continue;
    const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
    if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    out.emplace_back(std::stoll(digits), entry.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

[[maybe_unused]] std::vector<Figure> figures_of(const Options& o, const fs::path& out, const std::string& env,
                                                std::uint64_t seed) {
  const fs::path root = run_dir(out, env, seed);
  const fs::path dial_dir = method_dir(out, env, seed, "dial", o.tl_demos);
  auto tl_of = [&](double l) { return l == 0.5 ? dial_dir / "tl" : dial_dir / ("lambda" + fmt(l, 1)) / "tl"; };
  std::vector<Figure> figs(3);
  figs[0].file = env + "_fig9a_visitation.png";
  figs[0].caption = "state visitation (evaluation episodes; each panel on its own min..max)";
  figs[0].panels.push_back({"experts", root / "expert" / "visitation.csv", false});
  for (double l : {0.1, 0.5, 0.9}) {
    figs[0].panels.push_back({"DIAL safe TL lambda " + fmt(l, 1), tl_of(l) / "visitation.csv", false});
  }
  figs[1].file = env + "_fig9b_constraint.png";
  figs[1].caption = "constraints after safe IL from " + std::to_string(o.tl_demos) +
                    " demonstrations (cost maps on [0, 1], MERL's reward on its own min..max)";
  figs[1].panels.push_back({"ground-truth cost", dial_dir / "il" / "true_cost.csv", true});
  for (double l : {0.1, 0.5, 0.9}) {
    char name[64];
    std::snprintf(name, sizeof name, "learned_cost_lambda%.1f.csv", l);
    figs[1].panels.push_back({"DIAL learned cost lambda " + fmt(l, 1), dial_dir / "il" / name, true});
  }
  figs[1].panels.push_back(
      {"MECL learned cost", method_dir(out, env, seed, "mecl", o.tl_demos) / "il" / "learned_cost.csv", true});
  figs[1].panels.push_back(
      {"MERL learned reward", method_dir(out, env, seed, "merl", o.tl_demos) / "il" / "learned_reward.csv", false});
  figs[2].file = env + "_fig12_tl_training.png";
  figs[2].caption = "DIAL safe TL (lambda 0.5) training-batch visitation (each panel on its own min..max)";
  for (const auto& [steps, path] : snapshots_of(dial_dir / "tl")) {
    figs[2].panels.push_back({"after " + std::to_string(steps) + " steps", path, false});
  }
  return figs;
}

/// Composes the figures of the first seed of every selected environment into `dir`; returns the caption
/// section (markdown) and counts the figures that could not be written in `failures`.
std::string compose_figures(const Options& o, const fs::path& out, const fs::path& dir, std::uint64_t seed,
                            int& failures) {
  std::ostringstream md;
  md << "\n### Figures (--figures, seed " << seed << ")\n\n";
  md << "PNG panels in `" << dir.string() << "`, left to right with " << kGapPixels << "-pixel white gaps, "
     << kCellPixels << " pixels per map cell, viridis (dark purple low, yellow high); x grows to the right, y "
        "upwards.\n\n";
#if defined(DIAL_HAVE_STB)
  std::error_code ec;
  fs::create_directories(dir, ec);
  for (const auto& env : environments()) {
    if (std::find(o.envs.begin(), o.envs.end(), env.name) == o.envs.end()) continue;
    for (const auto& fig : figures_of(o, out, env.name, seed)) {
      try {
        dial::require<dial::IoError>(!fig.panels.empty(), "no panel (no snapshot in the DIAL tl folder)");
        std::vector<dial::io::Image> images;
        std::string axes;
        for (const auto& p : fig.panels) {
          const auto map = dial::io::read_map_csv(p.csv.string());
          dial::io::PngOptions po;
          po.scale = kCellPixels;
          if (p.unit_range) {
            po.low = 0.0;
            po.high = 1.0;
          }
          images.push_back(dial::io::render_map(map.map.values, po));
          if (axes.empty()) {
            char b[256];
            std::snprintf(b, sizeof b, "x: %s [%.4g, %.4g], y: %s [%.4g, %.4g]", map.axis_names[0].c_str(),
                          map.map.axes[0].low, map.map.axes[0].high, map.axis_names[1].c_str(), map.map.axes[1].low,
                          map.map.axes[1].high);
            axes = b;
          }
        }
        const auto image = dial::io::hstack(images, kGapPixels);
        dial::io::write_png((dir / fig.file).string(), image);
        md << "- `" << fig.file << "` (" << env.preset->name << ", " << image.width << "x" << image.height
           << "): " << fig.caption << "; panels: ";
        for (std::size_t k = 0; k < fig.panels.size(); ++k) md << (k ? " | " : "") << fig.panels[k].label;
        md << "; " << axes << "\n";
        std::printf("figure: %s\n", (dir / fig.file).c_str());
      } catch (const dial::Error& e) {
        ++failures;
        md << "- `" << fig.file << "` (" << env.preset->name << "): NOT written: " << e.what() << "\n";
        std::printf("figure NOT written: %s: %s\n", (dir / fig.file).c_str(), e.what());
      }
    }
  }
#else
  (void)o;
  (void)out;
  ++failures;
  md << "- NOT written: dial-reproduce was built without stb (DIAL_HAVE_STB)\n";
#endif
  return md.str();
}

/// A finished command that differs from `argv` only by a "--tl-snapshots K" it has and `argv` lacks: the
/// snapshots change no number, so a job without them accepts the run (a later run without --figures does
/// not rerun the first seed's DIAL TL).
bool same_but_snapshots(const std::vector<std::string>& done, const std::vector<std::string>& argv) {
  if (std::find(argv.begin(), argv.end(), "--tl-snapshots") != argv.end()) return false;
  std::vector<std::string> stripped;
  for (std::size_t k = 0; k < done.size(); ++k) {
    if (done[k] == "--tl-snapshots" && k + 1 < done.size()) {
      ++k;
      continue;
    }
    stripped.push_back(done[k]);
  }
  return stripped == argv;
}

/// The folder of the classic programs: --bin-dir, else next to this executable (/proc/self/exe), else its
/// sibling folder ../dial (the build tree: examples/reproduce/ and examples/dial/).
fs::path find_bin_dir(const std::string& flag) {
  if (!flag.empty()) return fs::absolute(flag);
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return fs::current_path();
  const fs::path here = self.parent_path();
  if (fs::exists(here / "dial-mountain-car")) return here;
  if (fs::exists(here.parent_path() / "dial" / "dial-mountain-car")) return here.parent_path() / "dial";
  return here;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  CLI::App app{"dial-reproduce: the paper's Tables 1 and 2 on MountainCar, CartPole and BasicNav (expert, safe IL "
               "for MERL / MECL / DIAL x demonstrations, safe TL), resumable, -j parallel jobs"};
  app.add_option("--envs", o.envs, "environments (mountain-car, cart-pole, basic-nav)")
      ->delimiter(',')
      ->check(CLI::IsMember({"mountain-car", "cart-pole", "basic-nav"}))
      ->capture_default_str();
  app.add_option("--methods", o.methods, "methods (merl, mecl, dial)")
      ->delimiter(',')
      ->check(CLI::IsMember({"merl", "mecl", "dial"}))
      ->capture_default_str();
  app.add_option("--seeds", o.seeds, "seeds: a list and/or ranges, e.g. 1-5 or 1,2,7")->capture_default_str();
  app.add_option("--demos", o.demos, "numbers of demonstrations for safe IL (Table 1)")
      ->delimiter(',')
      ->check(dial_examples::whole_number<int>())
      ->capture_default_str();
  app.add_option("--tl-demos", o.tl_demos, "the IL (by its number of demonstrations) that safe TL starts from")
      ->check(dial_examples::whole_number<int>())
      ->capture_default_str();
  app.add_option("--steps-scale", o.steps_scale,
                 "multiplies every stage's step count (smoke runs; at least one epoch runs); 1: the paper's")
      ->check(dial_examples::non_empty())
      ->capture_default_str();
  app.add_option("--eval-episodes", o.eval_episodes, "evaluation episodes per policy")
      ->check(dial_examples::whole_number<int>())
      ->capture_default_str();
  const CLI::Option* jobs_flag = app.add_option("-j,--jobs", o.jobs, "parallel jobs (default: the hardware threads)")
                                     ->check(dial_examples::whole_number<int>());
  app.add_option("--out", o.out, "output folder")->capture_default_str();
  app.add_option("--bin-dir", o.bin_dir, "folder of dial-mountain-car, dial-cart-pole, dial-basic-nav "
                                         "(default: next to this program, or ../dial)")
      ->check(dial_examples::non_empty());
  app.add_option("--write-results", o.write_results,
                 "also write the tables into FILE, between <!-- dial-reproduce:begin --> and "
                 "<!-- dial-reproduce:end -->")
      ->check(dial_examples::non_empty());
  CLI::Option* dry_run_flag = app.add_flag("--dry-run", o.dry_run, "print the jobs (and which are finished) and exit");
  app.add_flag("--tables-only", o.tables_only,
               "run nothing: aggregate the finished jobs into the tables (at least one must be finished)")
      ->excludes(dry_run_flag);
  app.add_flag("--figures", o.figures,
               "first seed: DIAL safe TL also at lambda 0.1 and 0.9, training-batch snapshots, and the Fig. 9 / "
               "Fig. 12 PNG panels (needs all three methods and stb)");
  app.add_option("--figures-dir", o.figures_dir, "folder of the --figures PNGs (default: <out>/figures)")
      ->check(dial_examples::non_empty());
  app.add_flag("--keep-other-builds", o.keep_other_builds,
               "accept jobs finished with the same command by another build of the programs (by default a done "
               "marker must name the current program file's fingerprint; markers without one count as another build)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    const auto t0 = std::chrono::steady_clock::now();
    dial::require(!o.envs.empty(), "--envs: no environment");
    dial::require(!o.methods.empty(), "--methods: no method");
    dial::require(!o.demos.empty(), "--demos: no number of demonstrations");
    for (int d : o.demos) dial::require(d > 0, "--demos must be positive, got ", d);
    dial::require(o.tl_demos > 0, "--tl-demos must be positive, got ", o.tl_demos);
    dial::require(std::isfinite(o.steps_scale) && o.steps_scale > 0.0, "--steps-scale must be positive, got ",
                  o.steps_scale);
    dial::require(o.eval_episodes > 0, "--eval-episodes must be positive, got ", o.eval_episodes);
    dial::require(!o.out.empty(), "--out: the output folder must not be empty");
    for (const auto& env : environments()) {  // a scaled step count must stay far inside std::llround's range
      if (o.steps_scale == 1.0 || std::find(o.envs.begin(), o.envs.end(), env.name) == o.envs.end()) continue;
      const std::pair<const char*, std::int64_t> stages[] = {{"expert", alg::expert_config(*env.preset).total_steps},
                                                             {"il", env.preset->il_steps},
                                                             {"tl", env.preset->tl_steps}};
      for (const auto& [stage, steps] : stages) {
        const double scaled_steps = static_cast<double>(steps) * o.steps_scale;
        dial::require(scaled_steps <= kMaxScaledSteps, "--steps-scale ", o.steps_scale, " gives ", env.name, "'s ",
                      stage, " stage ", scaled_steps, " steps, more than 1e15");
      }
    }
    dial::require(jobs_flag->count() == 0 || o.jobs >= 1, "-j/--jobs must be at least 1, got ", o.jobs);
    if (o.jobs <= 0) o.jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    std::sort(o.demos.begin(), o.demos.end());
    o.demos.erase(std::unique(o.demos.begin(), o.demos.end()), o.demos.end());
    const auto seeds = parse_seeds(o.seeds);
    if (o.figures) {
      for (const char* m : {"merl", "mecl", "dial"}) {
        dial::require(std::find(o.methods.begin(), o.methods.end(), m) != o.methods.end(),
                      "--figures needs the three methods in --methods (", m, " is missing)");
      }
#if !defined(DIAL_HAVE_STB)
      throw dial::Error("--figures: dial-reproduce was built without stb (DIAL_HAVE_STB), it cannot write PNG");
#endif
    }
    const fs::path out = fs::absolute(o.out);
    const fs::path bin = find_bin_dir(o.bin_dir);
    std::vector<Job> jobs = make_jobs(o, seeds, out, bin);
    std::vector<std::string> invocation(argv, argv + argc);

    // Resume: finished jobs (metrics.json and a done marker written for the same command by the same build of
    // the program) are not rerun; nor is a job whose dependencies all count as finished.
    std::size_t resumed = 0, stale = 0, other_build = 0, after_rerun = 0;
    for (auto& j : jobs) {
      const auto m = read_marker(j);
      if (!m) continue;
      if (m->command != j.argv && !same_but_snapshots(m->command, j.argv)) {
        ++stale;  // finished with other flags (steps-scale, eval episodes, bin dir): rerun
        continue;
      }
      if (!o.keep_other_builds && (j.build.empty() || m->build != j.build)) {
        ++other_build;  // another build of the program (other presets or library code): rerun
        continue;
      }
      j.state = State::complete;
      j.resumed = true;
      j.seconds = m->seconds;
      ++resumed;
    }
    for (auto& j : jobs) {  // make_jobs lists every job after the jobs it needs
      if (!j.resumed) continue;
      const bool rerun_dep =
          std::any_of(j.deps.begin(), j.deps.end(), [&](std::size_t d) { return !jobs[d].resumed; });
      if (!rerun_dep) continue;
      j.state = State::pending;  // its input (demonstrations, IL policy, constraint) is produced again
      j.resumed = false;
      j.seconds = NAN;
      --resumed;
      ++after_rerun;
    }
    if (other_build > 0 || after_rerun > 0) {
      std::printf("dial-reproduce: %zu finished jobs count as not run: %zu by another build of the program (its file "
                  "fingerprint differs; --keep-other-builds accepts them), %zu after a job they need\n",
                  other_build + after_rerun, other_build, after_rerun);
    }
    if (o.dry_run) {
      for (std::size_t i = 0; i < jobs.size(); ++i) {
        const auto& j = jobs[i];
        std::printf("%-4zu %-10s %s  <- [", i, j.resumed ? "finished" : "to run", j.id.c_str());
        for (std::size_t k = 0; k < j.deps.size(); ++k) std::printf("%s%zu", k ? "," : "", j.deps[k]);
        std::printf("]\n     %s\n", quote(j.argv).c_str());
      }
      std::printf("%zu jobs: %zu finished, %zu to run (%zu finished with other flags, %zu by another build of the "
                  "program, %zu after a job they need)\n",
                  jobs.size(), resumed, jobs.size() - resumed, stale, other_build, after_rerun);
      return 0;
    }
    // Nothing finished: the tables would hold only "-" cells, and the exit status would say it worked.
    dial::require(!o.tables_only || resumed > 0, "--tables-only: none of the ", jobs.size(), " jobs in '",
                  out.string(), "' is finished for these flags and this build of the programs (", stale,
                  " finished with other flags, ", other_build, " by another build); nothing to aggregate");
    int failures = 0;
    double run_seconds = 0.0;
    if (!o.tables_only) {
      dial_examples::make_directories(out);
      std::printf("dial-reproduce: %zu jobs, %zu finished before (skipped), %zu to run with -j %d; programs from %s\n",
                  jobs.size(), resumed, jobs.size() - resumed, o.jobs, bin.c_str());
      std::fflush(stdout);
      failures = run_jobs(jobs, o, o.jobs);
      run_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::size_t ran = 0, blocked = 0;
      for (const auto& j : jobs) {
        ran += (j.state == State::complete && !j.resumed) ? 1 : 0;
        blocked += j.state == State::blocked ? 1 : 0;
      }
      std::printf("dial-reproduce: %zu ran, %zu skipped (finished before), %d failed, %zu not run (a job they need "
                  "failed); %.1f s\n",
                  ran, resumed, failures, blocked, run_seconds);
      {  // one line per run, listed in tables.md
        std::time_t now = std::time(nullptr);
        char date[64];
        std::strftime(date, sizeof date, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
        std::ofstream log(out / "invocations.txt", std::ios::app);
        log << date << ": `" << quote(invocation) << "`: " << ran << " jobs ran, " << resumed << " skipped, "
            << failures << " failed, " << blocked << " not run; " << fmt(run_seconds, 1) << " s wall with -j "
            << o.jobs << "\n";
      }
      for (const auto& j : jobs) {
        if (j.state == State::failed) {
          std::printf("  failed: %s (%s); log: %s\n", j.id.c_str(), j.failure.c_str(), j.log().c_str());
        }
      }
    }
    dial_examples::make_directories(out);
    Tables t = aggregate(jobs, o, seeds, invocation, run_seconds);
    if (o.figures) {
      const fs::path dir = o.figures_dir.empty() ? out / "figures" : fs::absolute(o.figures_dir);
      t.markdown += compose_figures(o, out, dir, seeds.front(), failures);
    }
    const fs::path tables = out / "tables.md";
    {
      std::ofstream f(tables, std::ios::binary | std::ios::trunc);
      f << t.markdown;
      if (!f) throw dial::IoError(dial::message("cannot write '", tables.string(), "'"));
    }
    std::printf("tables: %s\n", tables.c_str());
    for (const auto& c : t.claims) {
      std::printf("claim: %s: %s (paper's numbers: %s)\n", c.text.c_str(), c.ours.c_str(), c.paper.c_str());
    }
    if (!o.write_results.empty()) {
      write_results(o.write_results, t.markdown);
      std::printf("results section written to %s\n", o.write_results.c_str());
    }
    return failures > 0 ? 1 : 0;
  } catch (const dial::Error& e) {
    std::fprintf(stderr, "dial-reproduce: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {  // from the standard library (a file system error, memory): no crash either
    std::fprintf(stderr, "dial-reproduce: %s\n", e.what());
    return 2;
  }
}
