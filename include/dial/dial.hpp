// dial umbrella header: every public header that needs only the required dependencies (Eigen, Boost.Math, nanoflann).
// Reference: DESIGN.md section 2. Opt-in headers (MuJoCo, HDF5, stb) are included separately.
#pragma once

#include "dial/version.hpp"

#include "dial/core/error.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"

#include "dial/concepts.hpp"

#include "dial/envs/basic_nav.hpp"
#include "dial/envs/cart_pole.hpp"
#include "dial/envs/common.hpp"
#include "dial/envs/mountain_car.hpp"
