// read_number<T>(text) / parse_number<T>(flag, text): a command-line value read with std::from_chars, for the
// example programs (the DIAL programs' column lists, and the programs that parse their flags by hand); FlagReader,
// the flag loop of those programs (dial-ppo, dial-rollouts, dial-plot-curves, dial-point-goal-render,
// dial-intersection-experts, bring-your-own-env).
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

/// Reads the flags of a program that parses them by hand, in order:
///
///     dial_examples::FlagReader flags(argc, argv);
///     while (flags.next()) {
///       if (flags.is("--seed")) seed = flags.number<std::uint64_t>();
///       else if (flags.is("--out")) out = flags.value();
///       else flags.unknown();
///     }
///
/// is(name) tests the current argument and records it: a flag matched twice raises InvalidArgument "<flag> is
/// given twice" (its last value once won silently), except the `repeatable` ones (dial-plot-curves' --curve and
/// --panel). value() takes the next argument ("<flag> needs a value (see --help)" at the end of the line).
/// Only a flag that matched takes a value, so an unknown flag at the end of the line is reported as unknown, not
/// as missing its value, and no second list of the flag names is needed.
class FlagReader {
 public:
  FlagReader(int argc, const char* const* argv, std::initializer_list<std::string_view> repeatable = {})
      : argc_(argc), argv_(argv), repeatable_(repeatable) {}

  /// Moves to the next argument; false after the last one.
  bool next() {
    if (index_ + 1 >= argc_) return false;
    ++index_;
    return true;
  }
  /// The current argument.
  [[nodiscard]] std::string_view flag() const { return argv_[index_]; }
  /// Whether the current argument is `name` (then recorded; InvalidArgument when it was matched before).
  bool is(std::string_view name) {
    if (flag() != name) return false;
    if (std::find(repeatable_.begin(), repeatable_.end(), name) == repeatable_.end()) {
      dial::require(std::find(seen_.begin(), seen_.end(), name) == seen_.end(), name, " is given twice");
      seen_.emplace_back(name);
    }
    return true;
  }
  /// The value of the current flag: the next argument, which it consumes.
  std::string value() {
    dial::require(index_ + 1 < argc_, flag(), " needs a value (see --help)");
    return argv_[++index_];
  }
  /// value() read as a T by parse_number (the message names the flag).
  template <class T>
  T number() {
    const std::string_view name = flag();
    return parse_number<T>(name, value());
  }
  /// Throws InvalidArgument "unknown flag '<argument>' (see --help)".
  [[noreturn]] void unknown() const {
    throw dial::InvalidArgument(dial::message("unknown flag '", flag(), "' (see --help)"));
  }

 private:
  int argc_;
  const char* const* argv_;
  int index_ = 0;  // argv_[0] is the program
  std::vector<std::string_view> repeatable_;
  std::vector<std::string> seen_;
};

}  // namespace dial_examples
