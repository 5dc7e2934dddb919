// Helpers of the fuzz harnesses (tests/fuzz): the readers under test take paths, so each input is written to a
// file of its own process first.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>

#include <unistd.h>

namespace dial_fuzz {

/// Writes `bytes` to `path`, replacing the file; throws (outside dial::Error, so libFuzzer reports it) when the
/// file cannot be written: a harness that fuzzes nothing must not pass.
inline void write_file(const std::string& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("fuzz: cannot write '" + path + "'");
}

/// The input file of one fuzzing process: <tmp>/dial-fuzz-<tag>-<pid> (libFuzzer's -jobs / -fork run several
/// processes). It is removed when the process exits normally (libFuzzer returns after -runs or -max_total_time);
/// after a crash it stays, beside libFuzzer's crash-* copy.
class InputFile {
 public:
  explicit InputFile(const char* tag)
      : path_((std::filesystem::temp_directory_path() /
               ("dial-fuzz-" + std::string(tag) + "-" + std::to_string(::getpid())))
                  .string()) {}
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;
  ~InputFile() {
    std::error_code ec;
    std::filesystem::remove(path_, ec);
  }
  /// Replaces the file's contents by `bytes`; returns its path.
  const std::string& write(std::string_view bytes) const {
    write_file(path_, bytes);
    return path_;
  }

 private:
  std::string path_;
};

inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace dial_fuzz
