// Tests of include/dial/algorithms/baselines: the MERL reward loss against central differences and an
// independent evaluation, a synthetic expert region, the MERL and MECL drivers on a tiny BasicNav (seeded,
// bit-identical across two runs, different for another seed; no allocation after the first epoch),
// configuration errors.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "dial/algorithms/baselines/mecl.hpp"
#include "dial/algorithms/baselines/merl.hpp"
#include "dial/core/error.hpp"
#include "dial/entropy/knn_entropy.hpp"
#include "dial/envs/basic_nav.hpp"
#include "dial/envs/mountain_car.hpp"

#include "allocation_counter.hpp"
#include "tiny_basic_nav.hpp"

namespace {

using dial::Index;
using dial::Matrix;
using dial::Vector;
namespace alg = dial::algorithms;
namespace base = dial::algorithms::baselines;
using View = dial::RolloutBuffer::View;

using dial_test::hand_demonstrations;
using dial_test::tiny_nav;

template <class Config>
void shrink(Config& c) {
  c.policy.hidden = {16, 16};
  c.value.hidden = {16, 16};
  c.trajectories_per_epoch = 3;
  c.ppo.minibatch_size = 30;
}

base::MerlILConfig tiny_merl_il() {
  auto c = base::merl_il_config(alg::basic_nav_preset);
  shrink(c);
  c.total_steps = 2 * 3 * 40;
  c.reward_steps = 3;
  c.expert_trajectories_per_step = 2;
  c.reward.hidden = {16, 16};
  return c;
}

base::MerlTLConfig tiny_merl_tl() {
  auto c = base::merl_tl_config(alg::basic_nav_preset);
  shrink(c);
  c.total_steps = 2 * 3 * 40;
  return c;
}

alg::SafeILConfig tiny_mecl_il() {
  auto c = base::mecl_il_config(alg::basic_nav_preset);
  shrink(c);
  c.total_steps = 2 * 3 * 40;
  c.gradient_steps = 3;
  c.expert_trajectories_per_step = 2;
  c.budget = 1.0;
  c.constraint.hidden = {16, 16};
  return c;
}

template <class P>
std::vector<double> flat(const P& p) {
  return std::vector<double>(p.data(), p.data() + p.size());
}

/// The loss of RewardModel written out independently (plain loops over the rows, a direct log of the mean of
/// exp): -mean_E r + (J / n) log((1/J) sum_j exp(Delta_j)) + l2 (mean_E r^2 + mean_N r^2).
double reference_loss(const base::RewardModel& m, const Matrix& expert, const Matrix& nominal, const Vector& old,
                      const std::vector<View>& views) {
  Vector re(expert.rows()), rn(nominal.rows());
  m.reward(expert, re);
  m.reward(nominal, rn);
  double sum_exp = 0.0;
  for (const auto& v : views) {
    double delta = 0.0;
    for (Index t = v.begin; t < v.begin + v.length; ++t) delta += rn(t) - old(t);
    sum_exp += std::exp(delta);
  }
  const double J = static_cast<double>(views.size()), n = static_cast<double>(nominal.rows());
  double mean_e = 0.0, sq_e = 0.0, sq_n = 0.0;
  for (Index i = 0; i < re.size(); ++i) {
    mean_e += re(i) / static_cast<double>(re.size());
    sq_e += re(i) * re(i) / static_cast<double>(re.size());
  }
  for (Index i = 0; i < rn.size(); ++i) sq_n += rn(i) * rn(i) / n;
  return -mean_e + (J / n) * std::log(sum_exp / J) + m.config().l2_weight * (sq_e + sq_n);
}

}  // namespace

TEST_CASE("MERL reward loss: gradient against central differences and an independent loss", "[baselines]") {
  base::RewardModelConfig cfg;
  cfg.hidden = {6, 5};
  cfg.l2_weight = 0.1;
  cfg.max_batch = 4;  // several chunks per batch
  cfg.init.output_gain = 1.0;
  dial::Generator gen(3);
  base::RewardModel model(3, cfg, gen);
  Matrix expert(7, 3), nominal(10, 3);
  for (Index i = 0; i < expert.rows(); ++i)
    for (Index j = 0; j < 3; ++j) expert(i, j) = gen.normal();
  for (Index i = 0; i < nominal.rows(); ++i)
    for (Index j = 0; j < 3; ++j) nominal(i, j) = gen.normal();
  const std::vector<View> views{{0, 3, true}, {3, 4, false}, {7, 3, true}};
  model.begin_epoch(nominal);
  Vector old(nominal.rows());
  model.reward(nominal, old);
  // Move away from psi_old so that the importance weights are not uniform.
  auto& theta = model.network().parameters();
  for (Index i = 0; i < theta.size(); ++i) theta(i) += 0.3 * gen.normal();

  base::RewardUpdateStats stats;
  const double loss = model.loss_and_gradient(expert, nominal, views, stats);
  CHECK(loss == Approx(reference_loss(model, expert, nominal, old, views)).epsilon(1e-12));
  CHECK(stats.forward_kl > 0.0);
  CHECK(stats.backward_kl > 0.0);
  const Vector analytic = model.gradient();
  const double h = 1e-6;
  double worst = 0.0;
  for (Index i = 0; i < theta.size(); ++i) {
    const double keep = theta(i);
    theta(i) = keep + h;
    const double up = reference_loss(model, expert, nominal, old, views);
    theta(i) = keep - h;
    const double down = reference_loss(model, expert, nominal, old, views);
    theta(i) = keep;
    const double numeric = (up - down) / (2.0 * h);
    worst = std::max(worst, std::abs(numeric - analytic(i)) / std::max(1.0, std::abs(numeric)));
  }
  CHECK(worst < 1e-7);

  // At psi = psi_old the weights are uniform: the nominal term is the plain row mean.
  base::RewardModel fresh(3, cfg, gen);
  fresh.begin_epoch(nominal);
  base::RewardUpdateStats s0;
  (void)fresh.loss_and_gradient(expert, nominal, views, s0);
  CHECK(s0.forward_kl == Approx(0.0).margin(1e-14));
  CHECK(s0.backward_kl == Approx(0.0).margin(1e-14));
}

TEST_CASE("MERL reward: a few updates rank expert rows above rows the experts never visit", "[baselines]") {
  // Experts stay near (0.7, 0.7); the nominal policy covers the box, half of it inside the disc around
  // (-0.5, -0.5) the experts never enter.
  dial::Generator gen(11);
  Matrix expert(200, 2), nominal(400, 2);
  for (Index i = 0; i < expert.rows(); ++i) {
    expert(i, 0) = 0.7 + 0.1 * gen.normal();
    expert(i, 1) = 0.7 + 0.1 * gen.normal();
  }
  for (Index i = 0; i < nominal.rows(); ++i) {
    if (i % 2 == 0) {
      nominal(i, 0) = -0.5 + 0.1 * gen.normal();
      nominal(i, 1) = -0.5 + 0.1 * gen.normal();
    } else {
      nominal(i, 0) = gen.uniform(-1.0, 1.0);
      nominal(i, 1) = gen.uniform(-1.0, 1.0);
    }
  }
  std::vector<View> views;
  for (Index j = 0; j < 10; ++j) views.push_back({40 * j, 40, true});
  base::RewardModelConfig cfg;
  cfg.hidden = {32, 32};
  base::RewardModel model(2, cfg, gen);
  Vector re(expert.rows()), rn(nominal.rows());
  model.reward(expert, re);
  model.reward(nominal, rn);
  const double gap0 = re.mean() - rn.mean();
  Index steps = 0;
  for (int epoch = 0; epoch < 5; ++epoch) {
    model.begin_epoch(nominal);
    for (int g = 0; g < 10; ++g) {
      const auto s = model.update(expert, nominal, views);
      if (s.early_stopped) break;
      CHECK(std::isfinite(s.loss));
      ++steps;
    }
  }
  CHECK(steps >= 5);
  model.reward(expert, re);
  model.reward(nominal, rn);
  double region = 0.0;
  for (Index i = 0; i < nominal.rows(); i += 2) region += rn(i) / 200.0;
  CHECK(std::abs(gap0) < 0.05);
  CHECK(re.mean() > rn.mean() + 0.5);
  CHECK(re.mean() > region + 0.5);
  CHECK(re.minCoeff() > region);
}

TEST_CASE("MERL reward update: an early stop when the backward KL alone exceeds the bound", "[baselines]") {
  // J = 3 trajectories, so KL(w || u) <= log 3 < 10 = the bound, while KL(u || w) grows without bound as two
  // weights vanish. One input, one hidden layer of 4 and every parameter 1: r(x) = 4 relu(x + 1) + 1 whatever
  // the layout, 13 at x = 2 and 1 at x = -1, so Delta_0 - Delta_j is about 24.
  base::RewardModelConfig cfg;
  cfg.hidden = {4};
  dial::Generator gen(3);
  base::RewardModel model(1, cfg, gen);
  const Matrix nominal = (Matrix(6, 1) << 2.0, 2.0, -1.0, -1.0, -1.0, -1.0).finished();
  const Matrix expert = Matrix::Zero(2, 1);
  const std::vector<View> views{{0, 2, true}, {2, 2, true}, {4, 2, true}};
  model.begin_epoch(nominal);
  Vector old(6), now(6);
  model.reward(nominal, old);
  model.network().parameters().setConstant(1.0);
  model.reward(nominal, now);
  CHECK(now(0) == Approx(13.0).epsilon(1e-12));
  CHECK(now(5) == Approx(1.0).epsilon(1e-12));
  // The two KLs of the normalised weights w_j = exp(Delta_j) / sum_k exp(Delta_k), written out.
  Vector delta(3);
  for (Index j = 0; j < 3; ++j) delta(j) = now.segment(2 * j, 2).sum() - old.segment(2 * j, 2).sum();
  const Vector w = (delta.array() - delta.maxCoeff()).exp().matrix() / (delta.array() - delta.maxCoeff()).exp().sum();
  double forward = 0.0, backward = 0.0;
  for (Index j = 0; j < 3; ++j) {
    forward += w(j) * std::log(3.0 * w(j));
    backward -= std::log(3.0 * w(j)) / 3.0;
  }
  REQUIRE(forward <= cfg.weight_kl_bound);
  REQUIRE(backward > cfg.weight_kl_bound);
  const auto before = flat(model.network().parameters());
  const auto s = model.update(expert, nominal, views);
  CHECK(s.early_stopped);
  CHECK(s.forward_kl == Approx(forward).epsilon(1e-9));
  CHECK(s.backward_kl == Approx(backward).epsilon(1e-9));
  CHECK(flat(model.network().parameters()) == before);
}

TEST_CASE("MERL: seeded IL and TL runs on a tiny BasicNav are bit-identical", "[baselines]") {
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  auto run_il = [&](std::uint64_t seed) {
    // Two tasks: two reward models, one policy on their average.
    std::vector<std::vector<dial::Trajectory>> tasks{{demos[0], demos[1]}, {demos[2], demos[3]}};
    base::MerlIL<dial::envs::BasicNav> il(env, tasks, tiny_merl_il());
    il.init(seed);
    std::vector<alg::Progress> curve;
    while (!il.done()) curve.push_back(il.step());
    il.finish();
    return std::make_pair(std::move(il), std::move(curve));
  };
  // References, not a structured binding: run_tl below captures `a`, which clang accepts only from 16 on.
  auto run_a = run_il(5);
  auto& a = run_a.first;
  auto& curve_a = run_a.second;
  auto [b, curve_b] = run_il(5);
  auto [c, curve_c] = run_il(6);
  REQUIRE(curve_a.size() == 2);
  REQUIRE(a.reward_models().size() == 2);
  CHECK(flat(a.policy().parameters()) == flat(b.policy().parameters()));
  CHECK(flat(a.policy().parameters()) != flat(c.policy().parameters()));
  for (std::size_t k = 0; k < 2; ++k) {
    CHECK(flat(a.reward_models()[k].network().parameters()) == flat(b.reward_models()[k].network().parameters()));
  }
  CHECK(flat(a.reward_models()[0].network().parameters()) != flat(a.reward_models()[1].network().parameters()));
  for (std::size_t i = 0; i < curve_a.size(); ++i) {
    CHECK(curve_a[i].reward_return == curve_b[i].reward_return);
    CHECK(curve_a[i].entropy == curve_b[i].entropy);
    CHECK(curve_a[i].constraint_updates >= 1);  // reward updates, over both task models
    CHECK(curve_a[i].constraint_updates <= 2 * 3);
    CHECK(a.reward_history()[i].expert_reward == b.reward_history()[i].expert_reward);
    CHECK(std::isfinite(a.reward_history()[i].nominal_reward));
  }
  CHECK(curve_a.back().done);
  CHECK_THROWS_WITH(a.step(), Catch::Contains("finished"));

  auto run_tl = [&](std::uint64_t seed) {
    base::MerlTL<dial::envs::BasicNav> tl(env, a.reward_models(), a.reward_normalization(), tiny_merl_tl());
    tl.init(seed, &a.policy());
    CHECK(tl.policy().parameters() == a.policy().parameters());
    std::vector<alg::Progress> curve;
    while (!tl.done()) curve.push_back(tl.step());
    tl.finish();
    return std::make_pair(flat(tl.policy().parameters()), tl.learned_reward_history());
  };
  const auto [tl_a, learned_a] = run_tl(9);
  const auto [tl_b, learned_b] = run_tl(9);
  const auto [tl_c, learned_c] = run_tl(10);
  CHECK(tl_a == tl_b);
  CHECK(tl_a != tl_c);
  REQUIRE(learned_a.size() == 2);
  CHECK(learned_a == learned_b);
  CHECK(std::isfinite(learned_a[1]));
}

TEST_CASE("MERL TL adds the average inferred reward to the target reward", "[baselines]") {
  // With reward_weight 0 the transfer is plain PPO on the target reward: the learned rewards do not matter.
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 2);
  base::MerlIL<dial::envs::BasicNav> il(env, demos, tiny_merl_il());
  il.init(1);
  while (!il.done()) (void)il.step();
  auto cfg = tiny_merl_tl();
  cfg.reward_weight = 0.0;
  base::MerlTL<dial::envs::BasicNav> one(env, il.reward_models(), il.reward_normalization(), cfg);
  std::vector<base::RewardModel> perturbed = il.reward_models();
  perturbed[0].network().parameters().array() += 0.5;
  base::MerlTL<dial::envs::BasicNav> two(env, perturbed, il.reward_normalization(), cfg);
  one.init(2);
  two.init(2);
  while (!one.done()) {
    (void)one.step();
    (void)two.step();
  }
  CHECK(one.policy().parameters() == two.policy().parameters());
  cfg.reward_weight = 1.0;
  base::MerlTL<dial::envs::BasicNav> three(env, perturbed, il.reward_normalization(), cfg);
  three.init(2);
  while (!three.done()) (void)three.step();
  CHECK(three.policy().parameters() != one.policy().parameters());

  // The shaped reward itself: a replay of MerlTL's epochs on its own parts (the same forward pass, seed and
  // frozen models), with PPO's reward set by hand to the target reward plus w times the models' average reward
  // on the normalised batch rows, ends with the same bits as MerlTL. Two different models (the average, not the
  // first one) and w = 0.5; w = 0 is plain PPO on the target reward.
  const std::vector<base::RewardModel> pair{il.reward_models()[0], perturbed[0]};
  auto replay = [&](double w) {
    auto c = tiny_merl_tl();
    base::detail::MerlForward<dial::envs::BasicNav> f;
    f.init(env, dial::Generator(4), c.trajectories_per_epoch, c.collector_copies, c.ppo, c.policy, c.value);
    Matrix rows;
    Vector learned, scratch;
    for (std::int64_t steps = 0; steps < c.total_steps; steps += f.rows_per_epoch) {
      f.collect();
      alg::constraint_rows(f.buffer, c.reward_input, rows);
      il.reward_normalization().apply(rows);
      learned.resize(rows.rows());
      base::average_reward(pair, rows, learned, scratch);
      if (w == 0.0) {
        f.rewards = f.buffer.rewards();
      } else {
        f.rewards = f.buffer.rewards() + w * learned;
      }
      (void)f.update();
    }
    return flat(f.ppo->policy().parameters());
  };
  for (const double w : {0.5, 0.0}) {
    auto c = tiny_merl_tl();
    c.reward_weight = w;
    base::MerlTL<dial::envs::BasicNav> shaped(env, pair, il.reward_normalization(), c);
    shaped.init(4);
    Index epochs = 0;
    while (!shaped.done()) {
      (void)shaped.step();
      ++epochs;
    }
    CHECK(epochs == 2);
    INFO("reward_weight " << w);
    CHECK(flat(shaped.policy().parameters()) == replay(w));
  }
  CHECK(replay(0.5) != replay(0.0));

  // average_reward is the mean of the models' rewards.
  Matrix rows = Matrix::Random(5, 4);
  Vector avg(5), r0(5), r1(5), scratch;
  const std::vector<base::RewardModel> models{il.reward_models()[0], perturbed[0]};
  base::average_reward(models, rows, avg, scratch);
  models[0].reward(rows, r0);
  models[1].reward(rows, r1);
  for (Index i = 0; i < 5; ++i) CHECK(avg(i) == Approx(0.5 * (r0(i) + r1(i))).epsilon(1e-14));
}

TEST_CASE("MERL held-out check: the average inferred reward of training and held-out demonstrations", "[baselines]") {
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  const auto held_out = hand_demonstrations(env, 3, 91);  // the same hand expert, other start states
  const std::vector<std::vector<dial::Trajectory>> tasks{{demos[0], demos[1]}, {demos[2], demos[3]}};
  auto run = [&](Index check_every, Index epochs = 2) {  // check_every 0: no check
    auto cfg = tiny_merl_il();
    cfg.total_steps = epochs * cfg.trajectories_per_epoch * env.max_episode_steps();
    base::MerlIL<dial::envs::BasicNav> il(env, tasks, cfg);
    if (check_every > 0) il.set_held_out_demonstrations(held_out, check_every);
    il.init(5);
    while (!il.done()) (void)il.step();
    return il;
  };
  const auto with = run(1);
  const auto without = run(0);
  // Learning is unchanged.
  CHECK(flat(with.policy().parameters()) == flat(without.policy().parameters()));
  for (std::size_t k = 0; k < 2; ++k) {
    CHECK(flat(with.reward_models()[k].network().parameters()) ==
          flat(without.reward_models()[k].network().parameters()));
  }
  // The values are (1/K) sum_k r_k per step, computed again here from the trained models.
  const auto input = tiny_merl_il().reward_input;
  auto mean_average_reward = [&](const std::vector<dial::Trajectory>& set) {
    Matrix rows = alg::constraint_rows(set, input);
    with.reward_normalization().apply(rows);
    Vector r0(rows.rows()), r1(rows.rows());
    with.reward_models()[0].reward(rows, r0);
    with.reward_models()[1].reward(rows, r1);
    return 0.5 * (r0.mean() + r1.mean());
  };
  for (const auto& r : with.reward_history()) {
    CHECK(std::isfinite(r.training_demo_reward));
    CHECK(std::isfinite(r.held_out_demo_reward));
  }
  const auto& last = with.reward_history().back();
  CHECK(last.training_demo_reward == Approx(mean_average_reward(demos)).epsilon(1e-12));
  CHECK(last.held_out_demo_reward == Approx(mean_average_reward(held_out)).epsilon(1e-12));
  CHECK(last.training_demo_reward != last.held_out_demo_reward);
  // expert_reward: (1/K) sum_k of model k's mean reward on task k's rows (the last epoch's models are the final ones).
  double expert = 0.0;
  for (std::size_t k = 0; k < 2; ++k) {
    Matrix rows = alg::constraint_rows(tasks[k], input);
    with.reward_normalization().apply(rows);
    Vector r(rows.rows());
    with.reward_models()[k].reward(rows, r);
    expert += 0.5 * r.mean();
  }
  CHECK(last.expert_reward == Approx(expert).epsilon(1e-12));
  // The normalisation's mean: the column mean of the demonstration rows of all tasks (not of task 0 alone).
  {
    const Matrix all = alg::constraint_rows(demos, input), first = alg::constraint_rows(tasks[0], input);
    Vector mu = Vector::Zero(all.cols()), mu0 = Vector::Zero(all.cols());
    for (Index i = 0; i < all.rows(); ++i) mu += all.row(i).transpose() / static_cast<double>(all.rows());
    for (Index i = 0; i < first.rows(); ++i) mu0 += first.row(i).transpose() / static_cast<double>(first.rows());
    REQUIRE(with.reward_normalization().mean.size() == mu.size());
    CHECK((mu - mu0).cwiseAbs().maxCoeff() > 1e-3);  // the scene tells the two apart
    for (Index j = 0; j < mu.size(); ++j) CHECK(with.reward_normalization().mean(j) == Approx(mu(j)).margin(1e-12));
  }
  for (const auto& r : without.reward_history()) {
    CHECK(std::isnan(r.training_demo_reward));
    CHECK(std::isnan(r.held_out_demo_reward));
  }

  // The rank: how often a training episode's mean reward exceeds a held-out one's, from the same models.
  auto episode_means = [&](const std::vector<dial::Trajectory>& set) {
    Vector out(static_cast<Index>(set.size()));
    for (std::size_t e = 0; e < set.size(); ++e) out(static_cast<Index>(e)) = mean_average_reward({set[e]});
    return out;
  };
  const Vector train_means = episode_means(demos), held_means = episode_means(held_out);
  double wins = 0.0;
  for (Index i = 0; i < train_means.size(); ++i) {
    for (Index j = 0; j < held_means.size(); ++j) wins += train_means(i) > held_means(j) ? 1.0 : 0.0;
  }
  CHECK(last.held_out_rank == Approx(wins / 12.0).epsilon(1e-12));
  for (const auto& r : without.reward_history()) CHECK(std::isnan(r.held_out_rank));

  // check_every = 3 over 4 epochs: the check runs after epochs 3 and 4 (the last), with the values of a check after
  // every epoch; epochs 1 and 2 hold NaN; learning is unchanged.
  {
    const auto every1 = run(1, 4), every3 = run(3, 4);
    CHECK(flat(every1.policy().parameters()) == flat(every3.policy().parameters()));
    const auto &h1 = every1.reward_history(), &h3 = every3.reward_history();
    REQUIRE(h1.size() == 4);
    REQUIRE(h3.size() == 4);
    for (std::size_t i = 0; i < 4; ++i) {
      INFO("epoch " << i + 1);
      if (i >= 2) {
        CHECK(h3[i].training_demo_reward == h1[i].training_demo_reward);
        CHECK(h3[i].held_out_demo_reward == h1[i].held_out_demo_reward);
        CHECK(h3[i].held_out_rank == h1[i].held_out_rank);
      } else {
        CHECK(std::isnan(h3[i].training_demo_reward));
        CHECK(std::isnan(h3[i].held_out_demo_reward));
        CHECK(std::isnan(h3[i].held_out_rank));
      }
    }
  }

  // rank_probability on hand values: ties count half.
  const Vector a = (Vector(3) << 1.0, 2.0, 3.0).finished();
  CHECK(base::rank_probability(a, (Vector(2) << 0.0, 0.5).finished()) == 1.0);
  CHECK(base::rank_probability(a, (Vector(1) << 4.0).finished()) == 0.0);
  CHECK(base::rank_probability(a, a) == Approx(0.5));
  CHECK(base::rank_probability(a, (Vector(2) << 2.0, 2.5).finished()) == Approx(2.5 / 6.0));  // 3 > both, 2 = 2
  CHECK_THROWS_WITH(base::rank_probability(a, Vector(0)), Catch::Contains("non-empty"));
  CHECK_THROWS_AS(base::rank_probability(a, (Vector(1) << std::nan("")).finished()), dial::InvalidArgument);

  // Bad input.
  base::MerlIL<dial::envs::BasicNav> il(env, tasks, tiny_merl_il());
  CHECK_THROWS_WITH(il.set_held_out_demonstrations({}), Catch::Contains("at least one"));
  CHECK_THROWS_WITH(il.set_held_out_demonstrations(held_out, 0),
                    Catch::Contains("check_every must be at least 1, got 0"));
  auto wrong = held_out;
  wrong[1].observations.conservativeResize(Eigen::NoChange, 1);  // drops a column: no new entries
  CHECK_THROWS_AS(il.set_held_out_demonstrations(wrong), dial::DimensionError);
  il.init(1);
  CHECK_THROWS_WITH(il.set_held_out_demonstrations(held_out), Catch::Contains("before init"));
}

TEST_CASE("MECL: SafeIL / SafeTL with the logistic constraint, seeded and bit-identical", "[baselines]") {
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  auto run_il = [&](std::uint64_t seed) {
    base::MeclIL<dial::envs::BasicNav> il(env, demos, tiny_mecl_il());
    il.init(seed);
    std::vector<alg::Progress> curve;
    while (!il.done()) curve.push_back(il.step());
    il.finish();
    return std::make_pair(std::move(il), std::move(curve));
  };
  // References, not a structured binding: run_tl below captures `a`, which clang accepts only from 16 on.
  auto run_a = run_il(5);
  auto& a = run_a.first;
  auto& curve_a = run_a.second;
  auto [b, curve_b] = run_il(5);
  auto [c, curve_c] = run_il(6);
  REQUIRE(curve_a.size() == 2);
  CHECK(flat(a.policy().parameters()) == flat(b.policy().parameters()));
  CHECK(flat(a.policy().parameters()) != flat(c.policy().parameters()));
  // The logistic model: hidden layers from SafeILConfig::constraint, ICRL's regulariser 0, lambda ignored.
  CHECK(a.constraint().config().hidden == std::vector<Index>{16, 16});
  CHECK(a.constraint().config().regularizer_weight == 0.0);
  Matrix rows = Matrix::Random(7, 4);
  Vector fa(7), fb(7), fc(7), f9(7);
  a.constraint().feasibility(rows, 0.5, fa);
  a.constraint().feasibility(rows, 0.9, f9);
  b.constraint().feasibility(rows, 0.5, fb);
  c.constraint().feasibility(rows, 0.5, fc);
  CHECK(fa == fb);
  CHECK(fa != fc);
  CHECK(fa == f9);
  for (std::size_t i = 0; i < curve_a.size(); ++i) {
    CHECK(curve_a[i].kappa == curve_b[i].kappa);
    CHECK(curve_a[i].expert_feasibility == curve_b[i].expert_feasibility);
    CHECK(curve_a[i].policy_steps == 3);  // no k-NN trust region: every gradient step updates the policy
  }

  auto run_tl = [&](std::uint64_t seed) {
    auto cfg = base::mecl_tl_config(alg::basic_nav_preset);
    shrink(cfg);
    cfg.total_steps = 2 * 3 * 40;
    cfg.budget = 1.0;
    base::MeclTL<dial::envs::BasicNav> tl(env, a.constraint(), a.constraint_normalization(), cfg);
    (void)tl.set_demonstrations(demos);
    tl.init(seed, &a.policy());
    std::vector<alg::Progress> curve;
    while (!tl.done()) curve.push_back(tl.step());
    return std::make_pair(flat(tl.policy().parameters()), curve);
  };
  const auto [tl_a, tl_curve_a] = run_tl(9);
  const auto [tl_b, tl_curve_b] = run_tl(9);
  CHECK(tl_a == tl_b);
  REQUIRE(tl_curve_a.size() == 2);
  CHECK(tl_curve_a[1].learned_cost == tl_curve_b[1].learned_cost);
  CHECK(tl_curve_a[1].kappa == tl_curve_b[1].kappa);

  // The average of several inferred constraints (one per task) is a ConstraintModel SafeTL accepts.
  base::AverageConstraint<base::MeclConstraint> avg({a.constraint(), c.constraint()});
  Vector fm(7);
  avg.feasibility(rows, 0.5, fm);
  for (Index i = 0; i < 7; ++i) CHECK(fm(i) == Approx(0.5 * (fa(i) + fc(i))).epsilon(1e-14));
  // Its loss is the mean of the models' losses sum_i w_i log clip(zeta_k(x_i), floor, 1), written out here from
  // the feasibilities above (on a copy: the gradient buffers of `avg` stay as they were).
  {
    const Vector w = Vector::LinSpaced(7, 0.5, 2.0);
    const double floor = a.constraint().config().feasibility_floor;
    double expected = 0.0;
    for (Index i = 0; i < 7; ++i) {
      expected += 0.5 * w(i) * (std::log(std::max(fa(i), floor)) + std::log(std::max(fc(i), floor)));
    }
    auto copy = avg;
    CHECK(copy.accumulate_gradient(rows, w, 0.5) == Approx(expected).epsilon(1e-12));
  }
  auto cfg = base::mecl_tl_config(alg::basic_nav_preset);
  shrink(cfg);
  cfg.total_steps = 3 * 40;
  alg::SafeTL<dial::envs::BasicNav, base::AverageConstraint<base::MeclConstraint>> tl(env, avg,
                                                                                     a.constraint_normalization(), cfg);
  (void)tl.set_demonstrations(demos);
  tl.init(1, &a.policy());
  CHECK(std::isfinite(tl.step().learned_cost));
}

TEST_CASE("MERL and MECL: an epoch after the first allocates nothing", "[baselines]") {
  // Demonstrations of four lengths, so the expert draws of the reward / constraint updates change their row
  // count; the MECL runs use the brute-force k-NN backend (the KD-tree builds its tree once per batch).
  const auto env = tiny_nav();
  const auto demos = dial_test::demonstrations_of_lengths({40, 33, 27, 22});
  REQUIRE(demos[1].length() == 33);
  REQUIRE(demos[3].length() == 22);
  constexpr Index kEpochs = 5;
  auto allocations_after_the_first_epoch = [](auto& driver) {
    const long allocations = dial_test::allocations_after_the_first_epoch(driver);
    CHECK(driver.history().size() == static_cast<std::size_t>(kEpochs));
    return allocations;
  };

  auto merl_il_config = tiny_merl_il();
  merl_il_config.total_steps = kEpochs * 3 * 40;
  std::vector<std::vector<dial::Trajectory>> tasks{{demos[0], demos[3]}, {demos[1], demos[2]}};
  base::MerlIL<dial::envs::BasicNav> merl_il(env, tasks, merl_il_config);
  merl_il.init(3);
  CHECK(allocations_after_the_first_epoch(merl_il) == 0);
  merl_il.finish();
  auto merl_tl_config = tiny_merl_tl();
  merl_tl_config.total_steps = kEpochs * 3 * 40;
  base::MerlTL<dial::envs::BasicNav> merl_tl(env, merl_il.reward_models(), merl_il.reward_normalization(),
                                             merl_tl_config);
  merl_tl.init(4, &merl_il.policy());
  CHECK(allocations_after_the_first_epoch(merl_tl) == 0);

  dial::entropy::KnnEntropyConfig knn;
  knn.backend = dial::entropy::KnnBackend::brute_force;
  const dial::entropy::KnnEntropy estimator(knn);
  auto mecl_il_config = tiny_mecl_il();
  mecl_il_config.total_steps = kEpochs * 3 * 40;
  base::MeclIL<dial::envs::BasicNav> mecl_il(env, demos, mecl_il_config, estimator);
  mecl_il.init(5);
  CHECK(allocations_after_the_first_epoch(mecl_il) == 0);
  auto mecl_tl_config = base::mecl_tl_config(alg::basic_nav_preset);
  shrink(mecl_tl_config);
  mecl_tl_config.total_steps = kEpochs * 3 * 40;
  mecl_tl_config.budget = 1.0;
  base::MeclTL<dial::envs::BasicNav> mecl_tl(env, mecl_il.constraint(), mecl_il.constraint_normalization(),
                                             mecl_tl_config);
  (void)mecl_tl.set_demonstrations(demos);
  mecl_tl.init(6, &mecl_il.policy());
  CHECK(allocations_after_the_first_epoch(mecl_tl) == 0);
}

TEST_CASE("baseline configurations: presets and bad values raising dial::Error", "[baselines]") {
  const auto il = base::mecl_il_config(alg::cart_pole_preset);
  const auto dial_il = alg::safe_il_config(alg::cart_pole_preset);
  CHECK(il.tase.entropy_coef == 0.0);
  CHECK(il.ppo.entropy_coef == 0.01);
  CHECK(il.total_steps == dial_il.total_steps);
  CHECK(il.budget == dial_il.budget);
  CHECK(il.gradient_steps == dial_il.gradient_steps);
  CHECK(base::is_mecl_config(il));
  // BasicNav, whose safe-IL beta is 1.0: MECL's PPO action-entropy bonus is still 0.01, the paper's safe-TL
  // entropy coefficient (dial.tex, Table "Hyperparameters for Each Environment in Safe TL": 0.01 for every
  // environment; presets.hpp tl_entropy_coef), as mecl.hpp documents.
  const auto nav_il = base::mecl_il_config(alg::basic_nav_preset);
  CHECK(nav_il.ppo.entropy_coef == 0.01);
  CHECK(nav_il.tase.entropy_coef == 0.0);
  CHECK(base::mecl_il_config(alg::point_goal_preset).ppo.entropy_coef == 0.01);  // safe-IL beta 0.1
  CHECK_FALSE(base::is_mecl_config(dial_il));
  CHECK_NOTHROW(il.validate());
  CHECK(base::mecl_tl_config(alg::basic_nav_preset).total_steps == 500'000);
  CHECK(base::mecl_tl_config(alg::point_goal_preset).ppo.clip_cost_term);  // DIAL's transfer, PointGoal's clip
  const auto m = base::merl_il_config(alg::basic_nav_preset);
  CHECK(m.total_steps == 200'000);
  CHECK(m.reward.hidden == std::vector<Index>{256, 256});
  CHECK(m.policy.hidden == alg::safe_il_config(alg::basic_nav_preset).policy.hidden);
  CHECK(base::merl_tl_config(alg::cart_pole_preset).total_steps == 500'000);

  auto r = base::RewardModelConfig{};
  r.l2_weight = -1.0;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("l2_weight"));
  r = {};
  r.hidden = {};
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("hidden must have at least one layer"));
  r = {};
  r.weight_kl_bound = 0.0;
  CHECK_THROWS_WITH(r.validate(), Catch::Contains("weight_kl_bound"));
  auto mi = tiny_merl_il();
  mi.reward_steps = 0;
  CHECK_THROWS_WITH(mi.validate(), Catch::Contains("reward_steps"));
  mi = tiny_merl_il();
  mi.total_steps = 0;
  CHECK_THROWS_WITH(mi.validate(), Catch::Contains("total_steps"));
  mi = tiny_merl_il();
  mi.ppo.clip = -0.1;
  CHECK_THROWS_WITH(mi.validate(), Catch::Contains("clip") && Catch::Contains("got -0.1"));
  auto mt = tiny_merl_tl();
  mt.reward_weight = std::nan("");
  CHECK_THROWS_WITH(mt.validate(), Catch::Contains("reward_weight"));

  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 2);
  using Merl = base::MerlIL<dial::envs::BasicNav>;
  CHECK_THROWS_WITH(Merl(env, std::vector<std::vector<dial::Trajectory>>{}, tiny_merl_il()), Catch::Contains("task"));
  CHECK_THROWS_WITH(Merl(env, std::vector<std::vector<dial::Trajectory>>{demos, {}}, tiny_merl_il()),
                    Catch::Contains("task 1"));
  auto bad = demos;
  bad[0].actions.conservativeResizeLike(Matrix::Zero(bad[0].actions.rows(), 3));  // new entries 0
  CHECK_THROWS_AS(Merl(env, bad, tiny_merl_il()), dial::Error);
  Merl not_started(env, demos, tiny_merl_il());
  CHECK_THROWS_WITH(not_started.step(), Catch::Contains("init"));
  mi = tiny_merl_il();
  mi.reward_input = static_cast<alg::ConstraintInput>(4);
  CHECK_THROWS_WITH(mi.validate(), Catch::Contains("MERL reward_input is not a ConstraintInput"));
  mt = tiny_merl_tl();
  mt.reward_input = static_cast<alg::ConstraintInput>(4);
  CHECK_THROWS_WITH(mt.validate(), Catch::Contains("MERL TL reward_input"));
  // m demonstrations x the longest one's steps: checked for overflow and against the storage cap.
  mi = tiny_merl_il();
  mi.expert_trajectories_per_step = Index(1) << 62;
  Merl too_many(env, demos, mi);
  CHECK_THROWS_WITH(too_many.init(1), Catch::Contains("MERL expert_trajectories_per_step 4611686018427387904"));

  dial::Generator gen(1);
  base::RewardModelConfig small_cfg;
  small_cfg.hidden = {4};
  base::RewardModel small(3, small_cfg, gen);
  CHECK_THROWS_AS(base::MerlTL<dial::envs::BasicNav>(env, {small}, alg::RowNormalization{}, tiny_merl_tl()),
                  dial::DimensionError);
  CHECK_THROWS_WITH(base::MerlTL<dial::envs::BasicNav>(env, {}, alg::RowNormalization{}, tiny_merl_tl()),
                    Catch::Contains("reward model"));
  // Reward updates on mismatched batches.
  Matrix e = Matrix::Zero(2, 3), n = Matrix::Zero(4, 3);
  small.begin_epoch(n);
  CHECK_THROWS_AS(small.update(e, n, std::vector<View>{{0, 3, true}}), dial::DimensionError);
  CHECK_THROWS_AS(small.update(e, Matrix::Zero(5, 3), std::vector<View>{{0, 5, true}}), dial::DimensionError);
  CHECK_THROWS_AS(small.update(Matrix::Zero(0, 3), n, std::vector<View>{{0, 4, true}}), dial::Error);
  // Lengths whose sum overflows Index: refused at the first one beyond the batch.
  const Index huge = std::numeric_limits<Index>::max();
  CHECK_THROWS_WITH(small.update(e, n, std::vector<View>{{0, huge, true}, {huge, huge, true}, {-2, 6, true}}),
                    Catch::Contains("trajectory 0 begins at row 0 with length " + std::to_string(huge)));
  Matrix nan_rows = n;
  nan_rows(1, 1) = std::nan("");
  CHECK_THROWS_AS(small.update(e, nan_rows, std::vector<View>{{0, 4, true}}), dial::Error);

  CHECK_THROWS_AS(base::AverageConstraint<base::MeclConstraint>({}), dial::Error);
}

TEST_CASE("timing of one paper-size IL epoch: MERL, MECL, DIAL on MountainCar (hidden: run with [timing])",
          "[.][timing]") {
  // The paper's sizes (2 x 256 networks, N = 20 trajectories of T = 400 steps, G = 10): the first epoch of each
  // driver from the same demonstrations, timed in the same run.
  dial::envs::MountainCarParams explore;
  explore.terminate_at_goal = false;
  const dial::envs::MountainCar env(explore);
  // Demonstrations: an energy-pumping controller (push in the direction of the velocity), 10 episodes.
  std::vector<dial::Trajectory> demos;
  const dial::Generator root(5);
  for (int e = 0; e < 10; ++e) {
    auto copy = env;
    dial::Generator gen = root.split(static_cast<std::uint64_t>(e));
    dial::RolloutBuffer b(2, 1, 1, copy.max_episode_steps());
    auto obs = copy.reset(gen);
    for (;;) {
      dial::envs::MountainCar::Action a;
      a(0) = obs(1) >= 0.0 ? 1.0 : -1.0;
      const auto s = copy.step(a);
      b.push(obs, a, s);
      if (s.terminated || s.truncated) break;
      obs = s.observation;
    }
    demos.push_back(b.to_trajectory(0));
  }
  const auto& preset = alg::mountain_car_preset;
  auto seconds_of = [](auto& driver) {
    driver.init(1);
    const auto p = driver.step();
    return p.seconds;
  };
  base::MerlIL<dial::envs::MountainCar> merl(env, demos, base::merl_il_config(preset));
  base::MeclIL<dial::envs::MountainCar> mecl(env, demos, base::mecl_il_config(preset));
  alg::SafeIL<dial::envs::MountainCar> dial_il(env, demos, alg::safe_il_config(preset));
  const double t_merl = seconds_of(merl), t_mecl = seconds_of(mecl), t_dial = seconds_of(dial_il);
  WARN("one IL epoch (8,000 steps): MERL " << t_merl << " s, MECL " << t_mecl << " s, DIAL " << t_dial
                                           << " s; MERL reward updates " << merl.history().back().constraint_updates
                                           << ", MECL constraint updates " << mecl.history().back().constraint_updates
                                           << ", DIAL " << dial_il.history().back().constraint_updates);
  CHECK(t_merl > 0.0);
}

TEST_CASE("MERL: non-finite gains, non-finite rewards, bad normalisations and policy() before init", "[baselines]") {
  base::RewardModelConfig cfg;
  cfg.hidden = {4};
  cfg.init.output_gain = std::nan("");
  CHECK_THROWS_WITH(cfg.validate(), Catch::Contains("output_gain") && Catch::Contains("nan"));
  cfg.init.output_gain = 0.01;
  cfg.init.hidden_gain = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(cfg.validate(), Catch::Contains("hidden_gain") && Catch::Contains("inf"));
  cfg.init.hidden_gain = -1.0;
  CHECK_THROWS_AS(cfg.validate(), dial::InvalidArgument);
  cfg.init.hidden_gain = 1.0;
  dial::Generator gen(1);
  base::RewardModel model(4, cfg, gen);
  model.network().parameters().setConstant(1e200);  // overflows to inf in the forward pass
  Vector out(2);
  CHECK_THROWS_AS(model.reward(Matrix::Ones(2, 4), out), dial::NumericalError);
  CHECK_THROWS_WITH(model.reward(Matrix::Ones(2, 4), out), Catch::Contains("RewardModel::reward must be finite") &&
                                                                Catch::Contains("index 0"));

  const auto env = tiny_nav();
  base::RewardModel good(4, cfg, gen);
  using TL = base::MerlTL<dial::envs::BasicNav>;
  alg::RowNormalization half;
  half.mean = Vector::Zero(4);  // scale empty: was read out of bounds
  CHECK_THROWS_AS(TL(env, {good}, half, tiny_merl_tl()), dial::DimensionError);
  alg::RowNormalization n;
  n.identity(4);
  n.clip = std::nan("");
  CHECK_THROWS_WITH(TL(env, {good}, n, tiny_merl_tl()), Catch::Contains("clip"));
  n.clip = 10.0;
  TL tl(env, {good}, n, tiny_merl_tl());
  CHECK_THROWS_WITH(tl.policy(), Catch::Contains("init(seed)"));
  CHECK_THROWS_WITH(tl.learner(), Catch::Contains("init(seed)"));
}
