// dial::Error hierarchy and argument validation helpers.
// Reference: DESIGN.md section 5 (errors name the bad value; nothing is silently clamped).
#pragma once

#include <cmath>
#include <cstdint>
#include <iomanip>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>

namespace dial {

/// Base of every exception dial throws. Catch this to handle any dial failure.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A function argument or configuration field is out of its domain (lambda outside (0,1], k < 1, ...).
class InvalidArgument : public Error {
 public:
  using Error::Error;
};

/// Sizes of inputs do not agree (wrong action dimension, mismatched batch rows, ...).
class DimensionError : public InvalidArgument {
 public:
  using InvalidArgument::InvalidArgument;
};

/// A computation produced, or was given, a non-finite value it cannot recover from.
class NumericalError : public Error {
 public:
  using Error::Error;
};

/// Reading or writing a file failed: missing, empty, truncated, corrupt or of the wrong layout.
class IoError : public Error {
 public:
  using Error::Error;
};

namespace detail {

inline void append_value(std::ostringstream& os, const char* value) { os << value; }
inline void append_value(std::ostringstream& os, const std::string& value) { os << value; }
inline void append_value(std::ostringstream& os, std::string_view value) { os << value; }
inline void append_value(std::ostringstream& os, bool value) { os << (value ? "true" : "false"); }
template <class T>
void append_value(std::ostringstream& os, const T& value) {
  if constexpr (std::is_floating_point_v<T>) {
    os << std::setprecision(std::numeric_limits<T>::max_digits10) << value;
  } else {
    os << value;
  }
}

}  // namespace detail

/// Builds a message from any streamable pieces; doubles are printed with full precision.
template <class... Parts>
[[nodiscard]] std::string message(const Parts&... parts) {
  std::ostringstream os;
  (detail::append_value(os, parts), ...);
  return os.str();
}

/// Throws `E` with the concatenated message when `condition` is false.
template <class E = InvalidArgument, class... Parts>
void require(bool condition, const Parts&... parts) {
  if (!condition) throw E(message(parts...));
}

/// Throws InvalidArgument naming `name` and the value when `value` is NaN or infinite.
template <class T>
void require_finite(std::string_view name, T value) {
  if (!std::isfinite(value)) throw InvalidArgument(message(name, " must be finite, got ", value));
}

/// Throws InvalidArgument unless low < value <= high (the usual domain of a risk level).
template <class T>
void require_in_left_open(std::string_view name, T value, T low, T high) {
  if (!(value > low && value <= high)) {
    throw InvalidArgument(message(name, " must lie in (", low, ", ", high, "], got ", value));
  }
}

/// Throws InvalidArgument unless low <= value <= high.
template <class T>
void require_in_closed(std::string_view name, T value, T low, T high) {
  if (!(value >= low && value <= high)) {
    throw InvalidArgument(message(name, " must lie in [", low, ", ", high, "], got ", value));
  }
}

/// Throws InvalidArgument unless value > 0 (and finite).
template <class T>
void require_positive(std::string_view name, T value) {
  if (!(value > T(0)) || !std::isfinite(static_cast<double>(value))) {
    throw InvalidArgument(message(name, " must be positive and finite, got ", value));
  }
}

/// Throws InvalidArgument unless value >= 0 (and finite).
template <class T>
void require_non_negative(std::string_view name, T value) {
  if (!(value >= T(0)) || !std::isfinite(static_cast<double>(value))) {
    throw InvalidArgument(message(name, " must be non-negative and finite, got ", value));
  }
}

/// Throws DimensionError when `got != expected`.
template <class A, class B>
void require_dimension(std::string_view name, A got, B expected) {
  if (static_cast<std::int64_t>(got) != static_cast<std::int64_t>(expected)) {
    throw DimensionError(message(name, " has dimension ", got, ", expected ", expected));
  }
}

}  // namespace dial
