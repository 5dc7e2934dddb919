// CLI11 checks shared by the programs that parse their flags with CLI11 (the DIAL programs' pipeline.hpp and
// dial-reproduce): whole_number<T>() for an integer flag's text, non_empty() for a value that must be given.
#pragma once

#include <CLI/CLI.hpp>

#include <limits>
#include <string>

#include "parse_number.hpp"

namespace dial_examples {

/// A CLI11 check of an integer flag's text: the whole of it reads as a T (read_number: no sign on an unsigned
/// type, nothing after the digits, within T's range). CLI11 itself wraps "-1" to 2^64 - 1 for an unsigned
/// option and saturates a 64-bit value that overflows; this check rejects both, naming the flag and the text.
template <class T>
CLI::Validator whole_number() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        if (read_number<T>(text)) return {};
        return "'" + text + "' is not a whole number in [" + std::to_string(std::numeric_limits<T>::min()) + ", " +
               std::to_string(std::numeric_limits<T>::max()) + "]";
      },
      "");
}

/// CLI11 reads an empty value of an optional number or a list as "not given" (or as 0), so --risk-level '' ran
/// with the preset's lambda; this check refuses it, naming the flag.
inline CLI::Validator non_empty() {
  return CLI::Validator([](std::string& text) -> std::string { return text.empty() ? "an empty value" : ""; }, "");
}

}  // namespace dial_examples
