// dial's version (kept equal to the CMake project version).
// Reference: CMakeLists.txt project(VERSION).
#pragma once

#define DIAL_VERSION_MAJOR 0
#define DIAL_VERSION_MINOR 1
#define DIAL_VERSION_PATCH 0

namespace dial {
inline constexpr const char* version_string = "0.1.0";
}  // namespace dial
