// A unique temporary file path for the io tests, removed (with its siblings of the same stem) at scope exit.
// Reference: std::filesystem::temp_directory_path; test hygiene (no files left behind).
#pragma once

#include <atomic>
#include <filesystem>
#include <string>
#include <system_error>

#include <unistd.h>

namespace dial_test {

class TempPath {
 public:
  explicit TempPath(const std::string& suffix) {
    static std::atomic<int> counter{0};
    const auto dir = std::filesystem::temp_directory_path();
    path_ = (dir / ("dial-io-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + suffix)).string();
  }
  TempPath(const TempPath&) = delete;
  TempPath& operator=(const TempPath&) = delete;
  ~TempPath() {
    std::error_code ec;
    std::filesystem::remove(path_, ec);
  }
  [[nodiscard]] const std::string& str() const noexcept { return path_; }
  operator const std::string&() const noexcept { return path_; }

 private:
  std::string path_;
};

}  // namespace dial_test
