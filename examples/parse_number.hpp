// read_number<T>(text) / parse_number<T>(flag, text): a command-line value read with std::from_chars, for the
// example programs (dial-ppo and dial-point-goal-render parse their flags by hand; the DIAL programs' column lists).
#pragma once

#include <charconv>
#include <optional>
#include <string_view>
#include <system_error>
#include <type_traits>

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

}  // namespace dial_examples
