// make_directories(dir): std::filesystem::create_directories for the example programs, with a failure raised as
// a dial::IoError that names the folder (a filesystem_error would end a program that catches dial::Error);
// require_folder_of(flag, file): the folder an output file is to be written in must exist.
#pragma once

#include <filesystem>
#include <string_view>
#include <system_error>

#include "dial/core/error.hpp"

namespace dial_examples {

/// Creates `dir` and its parents (nothing to do when it exists); IoError naming the folder when it cannot.
inline void make_directories(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw dial::IoError("cannot create the output folder '" + dir.string() + "': " + ec.message());
}

/// Throws InvalidArgument naming the flag unless the folder that `file` would be written in exists (nothing to
/// check for a bare file name: the current folder). The programs check it while they read their flags, so that a
/// mistyped folder fails before the work, not after it (dial-ppo's --save once failed after every seed had trained).
inline void require_folder_of(std::string_view flag, const std::filesystem::path& file) {
  const std::filesystem::path folder = file.parent_path();
  if (folder.empty()) return;
  std::error_code ec;
  dial::require(std::filesystem::is_directory(folder, ec), flag, " '", file.string(), "': the folder '",
                folder.string(), "' does not exist");
}

}  // namespace dial_examples
