// Decimal text for doubles that reads back bit for bit (shortest round-trip form), shared by the CSV and JSON writers.
// Reference: C++17 <charconv> std::to_chars (shortest representation that round-trips through std::from_chars).
#pragma once

#include <charconv>
#include <cmath>
#include <string>
#include <string_view>
#include <system_error>

namespace dial::io {

/// Appends the shortest decimal text that parses back to exactly `value`. Integral values below 1e15 in
/// magnitude are written without exponent ("1000000", not "1e+06"), so step counters stay readable.
/// Non-finite values are written "nan", "inf", "-inf" (callers that cannot represent them check first).
inline void append_number(std::string& out, double value) {
  if (std::isnan(value)) {
    out += "nan";
    return;
  }
  char buffer[64];
  std::to_chars_result result{};
  if (std::isfinite(value) && value == std::trunc(value) && std::abs(value) < 1e15) {
    result = std::to_chars(buffer, buffer + sizeof(buffer), value, std::chars_format::fixed);
  } else {
    result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  }
  out.append(buffer, result.ptr);
}

/// The text append_number writes for `value`.
[[nodiscard]] inline std::string format_number(double value) {
  std::string s;
  append_number(s, value);
  return s;
}

/// Parses the whole of `text` as a double (decimal or exponent form, "nan", "inf", "-inf", an optional leading
/// '+'). Returns false when any character is left over or nothing parses, or for a '+' followed by a '-'.
[[nodiscard]] inline bool parse_number(std::string_view text, double& value) {
  if (!text.empty() && text.front() == '+') {
    text.remove_prefix(1);
    if (!text.empty() && text.front() == '-') return false;  // "+-5": from_chars would take the '-'
  }
  if (text.empty()) return false;
  const auto result = std::from_chars(text.data(), text.data() + text.size(), value);
  return result.ec == std::errc() && result.ptr == text.data() + text.size();
}

}  // namespace dial::io
