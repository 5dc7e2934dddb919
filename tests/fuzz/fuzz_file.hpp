// Helpers of the fuzz harnesses (tests/fuzz): the readers under test take paths, so each input is written to a
// file of its own process first.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include <unistd.h>

namespace dial_fuzz {

/// A file in the temporary folder named after `tag` and this process (libFuzzer's -jobs / -fork run several).
inline std::string input_path(const char* tag) {
  return (std::filesystem::temp_directory_path() / ("dial-fuzz-" + std::string(tag) + "-" + std::to_string(getpid())))
      .string();
}

inline void write_file(const std::string& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace dial_fuzz
