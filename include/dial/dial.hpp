// dial umbrella header: every public header that needs only the required dependencies (Eigen, Boost.Math, nanoflann).
// Reference: DESIGN.md section 2. Opt-in headers (MuJoCo, HDF5, stb: envs/point_goal.hpp, io/demonstrations.hpp,
// io/png.hpp, io/point_goal_render.hpp, envs/intersection/render_png.hpp) are included separately.
#pragma once

#include "dial/version.hpp"

#include "dial/core/error.hpp"
#include "dial/core/parallel.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/tiling.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"

#include "dial/concepts.hpp"

#include "dial/math/beta.hpp"
#include "dial/math/beta_sampling.hpp"
#include "dial/math/special.hpp"

#include "dial/entropy/knn_entropy.hpp"

#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/nn/serialization.hpp"
#include "dial/nn/value_function.hpp"

#include "dial/rl/cross_entropy_method.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"

#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/logistic_constraint.hpp"

#include "dial/algorithms/experts.hpp"
#include "dial/algorithms/presets.hpp"
#include "dial/algorithms/safe_il.hpp"
#include "dial/algorithms/safe_tl.hpp"

#include "dial/algorithms/baselines/mecl.hpp"
#include "dial/algorithms/baselines/merl.hpp"

#include "dial/envs/basic_nav.hpp"
#include "dial/envs/cart_pole.hpp"
#include "dial/envs/cart_pole_features.hpp"
#include "dial/envs/common.hpp"
#include "dial/envs/intersection/intersection.hpp"
#include "dial/envs/intersection/render.hpp"
#include "dial/envs/mountain_car.hpp"

#include "dial/metrics/evaluate.hpp"
#include "dial/metrics/maps.hpp"
#include "dial/metrics/statistics.hpp"

#include "dial/io/csv.hpp"
#include "dial/io/json.hpp"
#include "dial/io/number_format.hpp"
#include "dial/io/svg_plot.hpp"
