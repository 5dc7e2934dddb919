// parse_number<T>(flag, text): a command-line value read with std::from_chars, for the example programs that
// parse their flags by hand (dial-ppo, dial-point-goal-render).
#pragma once

#include <charconv>
#include <string_view>
#include <system_error>
#include <type_traits>

#include "dial/core/error.hpp"

namespace dial_examples {

/// The whole of `text` as a T: no sign prefix '+', no trailing characters, in T's range (so "-2" is not an
/// unsigned seed and "10k" is not 10). Otherwise an InvalidArgument naming the flag and the text.
template <class T>
T parse_number(std::string_view flag, std::string_view text) {
  T value{};
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  dial::require(!text.empty() && error == std::errc() && end == text.data() + text.size(), flag, ": '", text,
                "' is not a ", std::is_floating_point_v<T> ? "number" : "whole number in range");
  return value;
}

}  // namespace dial_examples
