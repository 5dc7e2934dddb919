// Temporary files and folders of the tests: named after the test module and this process, so two test processes
// (ctest -j, or a Release and a sanitizer tree run at once) never share one, and removed at scope exit, so a test
// run leaves nothing behind in the temporary folder.
// Reference: std::filesystem::temp_directory_path; test hygiene (no files left behind).
#pragma once

#include <atomic>
#include <filesystem>
#include <string>
#include <string_view>
#include <system_error>

#include <unistd.h>

namespace dial_test {

namespace detail {

/// <tmp>/dial-test-<stem>-<pid>-<n><suffix>, n counting the calls of this process. (Built by appends only: g++ 12
/// at -O3 reports a false -Wrestrict on "literal" + std::string&&.)
inline std::filesystem::path unique_temp_path(std::string_view stem, std::string_view suffix) {
  static std::atomic<int> counter{0};
  std::string name("dial-test-");
  name.append(stem).append(1, '-').append(std::to_string(::getpid()));
  name.append(1, '-').append(std::to_string(counter++)).append(suffix);
  return std::filesystem::temp_directory_path() / name;
}

}  // namespace detail

/// A unique path for one temporary file (not created); whatever is at the path is removed at scope exit.
class TempPath {
 public:
  explicit TempPath(std::string_view suffix, std::string_view stem = "io")
      : path_(detail::unique_temp_path(stem, suffix).string()) {}
  TempPath(const TempPath&) = delete;
  TempPath& operator=(const TempPath&) = delete;
  ~TempPath() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  [[nodiscard]] const std::string& str() const noexcept { return path_; }
  operator const std::string&() const noexcept { return path_; }

 private:
  std::string path_;
};

/// A unique temporary folder, created here and removed with its contents at scope exit.
class TempDir {
 public:
  explicit TempDir(std::string_view stem) : path_(detail::unique_temp_path(stem, "")) {
    std::filesystem::create_directories(path_);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  [[nodiscard]] const std::filesystem::path& path() const noexcept { return path_; }
  /// The path of `name` inside the folder.
  [[nodiscard]] std::string file(std::string_view name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

}  // namespace dial_test
