// Replacing a file all at once: the bytes are written beside it, then renamed over it, so a failed or interrupted
// write never leaves a truncated checkpoint or metrics file where the previous one was.
// Reference: POSIX rename(2) (atomic replacement within one file system); DESIGN.md 5 (nothing is lost).
#pragma once

#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>

#include "dial/core/error.hpp"

namespace dial {

/// Writes `bytes` to `path`, replacing what is there only once all of them are written: they go to
/// `path + ".partial"` first, which is then renamed over `path`. On failure `path` keeps its previous contents
/// (or stays absent), the partial file is removed, and IoError names `what` and the path.
inline void write_file_atomically(const std::string& path, std::string_view bytes, std::string_view what) {
  const std::string temporary = path + ".partial";
  bool created = false;
  bool written = false;
  {
    std::ofstream out(temporary, std::ios::binary | std::ios::trunc);
    created = out.is_open();
    if (created) {
      out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
      out.close();
      written = !out.fail();
    }
  }
  std::error_code ec;
  if (written) {
    std::filesystem::rename(temporary, path, ec);
    if (!ec) return;
  }
  if (created) {
    std::error_code ignored;
    std::filesystem::remove(temporary, ignored);  // only what this call created
  }
  if (!created) throw IoError(message(what, ": cannot create '", temporary, "' to write '", path, "'"));
  if (!written) throw IoError(message(what, ": writing '", temporary, "' for '", path, "' failed"));
  throw IoError(message(what, ": cannot replace '", path, "': ", ec.message()));
}

}  // namespace dial
