// make_directories(dir): std::filesystem::create_directories for the example programs, with a failure raised as
// a dial::IoError that names the folder (a filesystem_error would end a program that catches dial::Error).
#pragma once

#include <filesystem>
#include <system_error>

#include "dial/core/error.hpp"

namespace dial_examples {

/// Creates `dir` and its parents (nothing to do when it exists); IoError naming the folder when it cannot.
inline void make_directories(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw dial::IoError("cannot create the output folder '" + dir.string() + "': " + ec.message());
}

}  // namespace dial_examples
