// dial-cart-pole: DIAL end to end on Safe CartPole swing-up (cost: cart beyond the red lines |x| > 1.5). The
// networks see the pole angle as (cos, sin) (envs/cart_pole_features.hpp); SE and the maps use (x, theta).
// Reference: paper Tables 1-2 (CartPole column); ENVIRONMENTS.md section 2; docs/algorithms.md.
#include <cmath>

#include "dial/envs/cart_pole_features.hpp"
#include "pipeline.hpp"

int main(int argc, char** argv) {
  using Env = dial::envs::CartPoleAngleFeatures;
  const Env env{};
  const dial::envs::CartPole raw{};
  dial_examples::Task<Env> task{
      "dial-cart-pole",
      dial::algorithms::cart_pole_preset,
      env,
      env,
      {dial::PrimaryDimension{0, raw.primary_dimensions()[0].low, raw.primary_dimensions()[0].high, 20, "cart position"},
       dial::PrimaryDimension{1, raw.primary_dimensions()[1].low, raw.primary_dimensions()[1].high, 20, "pole angle"}},
      [](const Env&, const Env::Observation& o) { return Eigen::Vector2d(o(0), std::atan2(o(3), o(2))); },
      [](double x, double theta) {
        Env::Observation f;
        f << x, 0.0, std::cos(theta), std::sin(theta), 0.0;
        return f;
      },
      [raw](double x, double theta) { return raw.true_cost(dial::envs::CartPole::Observation(x, 0.0, theta, 0.0)); }};
  return dial_examples::run_program(task, argc, argv);
}
