// read_number<T>(text) / parse_number<T>(flag, text): a command-line value read with std::from_chars, for the
// example programs (dial-ppo and dial-point-goal-render parse their flags by hand; the DIAL programs' column lists);
// SeenFlags and require_known_flag for the programs that parse their flags by hand.
#pragma once

#include <algorithm>
#include <charconv>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <vector>

#include "dial/core/error.hpp"

namespace dial_examples {

/// The whole of `text` as a T: no sign prefix '+', no trailing characters, in T's range (so "-2" is not an
/// unsigned seed and "10k" is not 10); nullopt otherwise.
template <class T>
std::optional<T> read_number(std::string_view text) {
  T value{};
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || error != std::errc() || end != text.data() + text.size()) return std::nullopt;
  return value;
}

/// read_number, or an InvalidArgument naming the flag and the text.
template <class T>
T parse_number(std::string_view flag, std::string_view text) {
  const auto value = read_number<T>(text);
  dial::require(value.has_value(), flag, ": '", text, "' is not a ",
                std::is_floating_point_v<T> ? "number" : "whole number in range");
  return *value;
}

/// The flags a hand-parsed program has seen. Each may be given once (a repeat raises an InvalidArgument naming it;
/// the last one used to win silently), except the `repeatable` ones (dial-plot-curves' --curve and --panel).
class SeenFlags {
 public:
  explicit SeenFlags(std::initializer_list<std::string_view> repeatable = {}) : repeatable_(repeatable) {}
  void add(std::string_view flag) {
    if (std::find(repeatable_.begin(), repeatable_.end(), flag) != repeatable_.end()) return;
    dial::require(std::find(seen_.begin(), seen_.end(), flag) == seen_.end(), flag, " is given twice");
    seen_.emplace_back(flag);
  }

 private:
  std::vector<std::string_view> repeatable_;
  std::vector<std::string> seen_;
};

/// Throws InvalidArgument "unknown flag '<flag>' (see --help)" unless `flag` is one of `known`: checked before
/// the value is taken, so that an unknown flag at the end of the line is not reported as missing its value.
inline void require_known_flag(std::string_view flag, std::initializer_list<std::string_view> known) {
  dial::require(std::find(known.begin(), known.end(), flag) != known.end(), "unknown flag '", flag,
                "' (see --help)");
}

}  // namespace dial_examples
