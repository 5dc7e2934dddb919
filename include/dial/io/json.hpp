// A small JSON value and writer for final metrics and run summaries: nested objects/arrays, escaped strings.
// Reference: RFC 8259 (JSON); numbers in shortest round-trip form (io/number_format.hpp).
#pragma once

#include <cmath>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include "dial/core/atomic_file.hpp"
#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/io/number_format.hpp"
#include "dial/metrics/statistics.hpp"

namespace dial::io {

/// A JSON value: null, boolean, integer, floating-point number, string, array or object. Objects keep their
/// members in insertion order (so files diff well). Doubles are written in shortest round-trip form and always
/// as floating-point text ("3.0", "-0.0", "1e-300"), integers as integers. Strings must be valid UTF-8, numbers
/// finite (JSON has no NaN or infinity) and keys unique: dump() throws InvalidArgument naming the offending
/// value's path otherwise.
///
///     Json summary = Json::object({{"environment", "MountainCar"}, {"seed", 3}});
///     summary["RR"] = Json::object({{"mean", 92.9}, {"std", 1.5}});
///     summary["curve"] = Json::array(std::vector<double>{1.0, 2.0});
///     write_json("metrics.json", summary);
class Json {
 public:
  using Array = std::vector<Json>;
  using Member = std::pair<std::string, Json>;
  using Object = std::vector<Member>;

  Json() noexcept = default;
  Json(std::nullptr_t) noexcept {}
  Json(bool b) noexcept : value_(b) {}
  template <std::integral T>
    requires(!std::same_as<T, bool> && !std::same_as<T, char>)
  Json(T i) noexcept {
    if constexpr (std::is_signed_v<T>) {
      value_ = static_cast<std::int64_t>(i);
    } else {
      value_ = static_cast<std::uint64_t>(i);
    }
  }
  Json(double d) noexcept : value_(d) {}
  Json(float f) noexcept : value_(static_cast<double>(f)) {}
  /// A string; a null pointer throws InvalidArgument (Json(nullptr) is the JSON null).
  Json(const char* s) : value_(std::string(not_null(s))) {}
  Json(std::string s) noexcept : value_(std::move(s)) {}
  Json(std::string_view s) : value_(std::string(s)) {}
  Json(Array a) noexcept : value_(std::move(a)) {}
  Json(Object o) noexcept : value_(std::move(o)) {}

  // Copying and destroying walk the tree with a heap stack instead of recursing, so that a value nested
  // arbitrarily deep (built in code: dump() and the parsers stop at kMaxDepth) cannot overflow the call stack.
  Json(const Json& other) { copy_from(other); }
  Json(Json&&) noexcept = default;
  Json& operator=(const Json& other) {
    if (this != &other) {
      Json copy(other);  // a copy of a value inside this one stays valid while this one is replaced
      *this = std::move(copy);
    }
    return *this;
  }
  Json& operator=(Json&&) noexcept = default;
  ~Json() { dismantle(); }

  /// An array of the given values: Json::array({1, "two", 3.0}).
  [[nodiscard]] static Json array(std::initializer_list<Json> values = {}) { return Json(Array(values)); }
  /// An array of numbers.
  [[nodiscard]] static Json array(std::span<const double> values) {
    Array a;
    a.reserve(values.size());
    for (double v : values) a.emplace_back(v);
    return Json(std::move(a));
  }
  /// An array of the entries of an Eigen vector.
  template <class Derived>
  [[nodiscard]] static Json array(const Eigen::DenseBase<Derived>& values) {
    Array a;
    a.reserve(static_cast<std::size_t>(values.size()));
    for (Index i = 0; i < values.size(); ++i) a.emplace_back(static_cast<double>(values.derived()(i)));
    return Json(std::move(a));
  }
  /// An object with the given members, in order: Json::object({{"a", 1}, {"b", true}}).
  [[nodiscard]] static Json object(std::initializer_list<Member> members = {}) { return Json(Object(members)); }

  [[nodiscard]] bool is_null() const noexcept { return std::holds_alternative<std::nullptr_t>(value_); }
  [[nodiscard]] bool is_object() const noexcept { return std::holds_alternative<Object>(value_); }
  [[nodiscard]] bool is_array() const noexcept { return std::holds_alternative<Array>(value_); }

  /// The member `key` of an object, appended as null when absent; a null value becomes an empty object first.
  /// Throws InvalidArgument when this value is neither null nor an object.
  Json& operator[](std::string_view key) {
    if (is_null()) value_ = Object{};
    auto* object = std::get_if<Object>(&value_);
    require(object != nullptr, "Json::operator[]: '", key, "' looked up in a value that is not an object");
    for (auto& member : *object) {
      if (member.first == key) return member.second;
    }
    object->emplace_back(std::string(key), Json());
    return object->back().second;
  }

  /// Appends to an array; a null value becomes an empty array first. Throws InvalidArgument otherwise.
  Json& push_back(Json value) {
    if (is_null()) value_ = Array{};
    auto* array = std::get_if<Array>(&value_);
    require(array != nullptr, "Json::push_back on a value that is not an array");
    array->push_back(std::move(value));
    return array->back();
  }

  /// The element `index` of an array. Throws InvalidArgument when this value is not an array or the index is
  /// out of range.
  [[nodiscard]] const Json& at(std::size_t index) const {
    const auto* array = std::get_if<Array>(&value_);
    require(array != nullptr, "Json::at(", index, ") on a value that is not an array");
    require(index < array->size(), "Json::at(", index, "): the array has ", array->size(), " elements");
    return (*array)[index];
  }
  [[nodiscard]] Json& at(std::size_t index) { return const_cast<Json&>(std::as_const(*this).at(index)); }

  /// Number of members (object) or elements (array); 0 for other values.
  [[nodiscard]] std::size_t size() const noexcept {
    if (const auto* o = std::get_if<Object>(&value_)) return o->size();
    if (const auto* a = std::get_if<Array>(&value_)) return a->size();
    return 0;
  }

  /// Deepest nesting of arrays and objects dump() writes (a deeper value would overflow the stack of the
  /// recursive writer; Python's json reader stops near 1000 levels too).
  static constexpr int kMaxDepth = 512;

  /// The JSON text. indent > 0: one member or element per line, indented by `indent` spaces per level;
  /// indent = 0: everything on one line. Throws InvalidArgument for arrays / objects nested deeper than
  /// kMaxDepth levels.
  [[nodiscard]] std::string dump(int indent = 2) const {
    require(indent >= 0, "Json::dump: indent must be non-negative, got ", indent);
    std::string out;
    std::string path = "$";
    write(out, indent, 0, path);
    if (indent > 0) out += '\n';
    return out;
  }

 private:
  static const char* not_null(const char* s) {
    require(s != nullptr, "Json: a null const char* is not a string (Json(nullptr) makes a JSON null)");
    return s;
  }

  /// Makes this value (null) a deep copy of `source`, one array / object at a time.
  void copy_from(const Json& source) {
    if (!source.has_nested_values()) {
      value_ = source.value_;  // at most one level: the elements copied are scalars or empty
      return;
    }
    std::vector<std::pair<const Json*, Json*>> pending{{&source, this}};
    while (!pending.empty()) {
      const auto [from, to] = pending.back();
      pending.pop_back();
      if (const auto* a = std::get_if<Array>(&from->value_)) {
        auto& copy = to->value_.emplace<Array>(a->size());  // sized first: the pointers below stay valid
        for (std::size_t k = 0; k < a->size(); ++k) pending.emplace_back(&(*a)[k], &copy[k]);
      } else if (const auto* o = std::get_if<Object>(&from->value_)) {
        auto& copy = to->value_.emplace<Object>();
        copy.reserve(o->size());
        for (const auto& member : *o) copy.emplace_back(member.first, Json());
        for (std::size_t k = 0; k < o->size(); ++k) pending.emplace_back(&(*o)[k].second, &copy[k].second);
      } else {
        to->value_ = from->value_;  // a scalar or a string: nothing below it
      }
    }
  }

  /// True when an element or member of this value is a non-empty array or object.
  [[nodiscard]] bool has_nested_values() const noexcept {
    const auto nested = [](const Json& j) { return j.size() > 0; };
    if (const auto* a = std::get_if<Array>(&value_)) {
      for (const auto& element : *a) {
        if (nested(element)) return true;
      }
    } else if (const auto* o = std::get_if<Object>(&value_)) {
      for (const auto& member : *o) {
        if (nested(member.second)) return true;
      }
    }
    return false;
  }

  /// Moves the non-empty arrays and objects below this value into `pending` and empties this value.
  void move_children_into(std::vector<Json>& pending) {
    if (auto* a = std::get_if<Array>(&value_)) {
      for (auto& element : *a) {
        if (element.size() > 0) pending.push_back(std::move(element));
      }
      a->clear();
    } else if (auto* o = std::get_if<Object>(&value_)) {
      for (auto& member : *o) {
        if (member.second.size() > 0) pending.push_back(std::move(member.second));
      }
      o->clear();
    }
  }

  /// Destroys the tree below this value without recursion: each array or object is emptied of its nested
  /// values before it is destroyed. A value whose elements / members are all scalars or empty allocates nothing.
  void dismantle() noexcept {
    if (!has_nested_values()) return;
    try {
      std::vector<Json> pending;
      move_children_into(pending);
      while (!pending.empty()) {
        Json node = std::move(pending.back());
        pending.pop_back();
        node.move_children_into(pending);
      }
    } catch (...) {
      // Out of memory for the heap stack: what is left is destroyed recursively.
    }
  }

  static void newline(std::string& out, int indent, int depth) {
    if (indent == 0) return;
    out += '\n';
    out.append(static_cast<std::size_t>(indent) * static_cast<std::size_t>(depth), ' ');
  }

  void write(std::string& out, int indent, int depth, std::string& path) const {
    if (depth >= kMaxDepth && (is_array() || is_object()) && size() > 0) {
      constexpr std::size_t kShown = 40;
      const std::string shown = path.size() <= kShown ? path : path.substr(0, kShown) + "...";
      throw InvalidArgument(message("Json: the value at ", shown, " is nested deeper than ", kMaxDepth,
                                    " arrays / objects"));
    }
    if (std::holds_alternative<std::nullptr_t>(value_)) {
      out += "null";
    } else if (const auto* b = std::get_if<bool>(&value_)) {
      out += *b ? "true" : "false";
    } else if (const auto* i = std::get_if<std::int64_t>(&value_)) {
      out += std::to_string(*i);
    } else if (const auto* u = std::get_if<std::uint64_t>(&value_)) {
      out += std::to_string(*u);
    } else if (const auto* d = std::get_if<double>(&value_)) {
      if (!std::isfinite(*d)) {
        throw InvalidArgument(message("Json: the number at ", path, " is ", *d,
                                      "; JSON has no NaN or infinity (store null or a string instead)"));
      }
      // A double stays a double for readers that distinguish (Python: 3.0 is a float, 3 an int, -0 is 0).
      const std::size_t start = out.size();
      append_number(out, *d);
      if (out.find_first_of(".e", start) == std::string::npos) out += ".0";
    } else if (const auto* s = std::get_if<std::string>(&value_)) {
      append_string(out, *s, path);
    } else if (const auto* a = std::get_if<Array>(&value_)) {
      if (a->empty()) {
        out += "[]";
        return;
      }
      out += '[';
      const std::size_t path_size = path.size();
      for (std::size_t k = 0; k < a->size(); ++k) {
        if (k > 0) out += ',';
        newline(out, indent, depth + 1);
        path += '[';
        path += std::to_string(k);
        path += ']';
        (*a)[k].write(out, indent, depth + 1, path);
        path.resize(path_size);
      }
      newline(out, indent, depth);
      out += ']';
    } else {
      const auto& o = std::get<Object>(value_);
      if (o.empty()) {
        out += "{}";
        return;
      }
      out += '{';
      const std::size_t path_size = path.size();
      for (std::size_t k = 0; k < o.size(); ++k) {
        for (std::size_t m = 0; m < k; ++m) {
          if (o[m].first == o[k].first) {
            throw InvalidArgument(message("Json: the object at ", path, " has the key '", o[k].first, "' twice"));
          }
        }
        if (k > 0) out += ',';
        newline(out, indent, depth + 1);
        path += '.';
        path += o[k].first;
        append_string(out, o[k].first, path);
        out += indent == 0 ? ":" : ": ";
        o[k].second.write(out, indent, depth + 1, path);
        path.resize(path_size);
      }
      newline(out, indent, depth);
      out += '}';
    }
  }

  /// Writes `s` as a JSON string: quotes, backslashes and control characters escaped, UTF-8 passed through
  /// after validation (overlong forms, surrogates and code points above U+10FFFF are rejected).
  static void append_string(std::string& out, std::string_view s, const std::string& path) {
    static constexpr char hex[] = "0123456789abcdef";
    out += '"';
    for (std::size_t i = 0; i < s.size();) {
      const auto c = static_cast<unsigned char>(s[i]);
      if (c < 0x80) {
        switch (c) {
          case '"': out += "\\\""; break;
          case '\\': out += "\\\\"; break;
          case '\b': out += "\\b"; break;
          case '\f': out += "\\f"; break;
          case '\n': out += "\\n"; break;
          case '\r': out += "\\r"; break;
          case '\t': out += "\\t"; break;
          default:
            if (c < 0x20) {
              out += "\\u00";
              out += hex[c >> 4];
              out += hex[c & 0xF];
            } else {
              out += static_cast<char>(c);
            }
        }
        ++i;
        continue;
      }
      const std::size_t length = utf8_sequence_length(s, i);
      if (length == 0) {
        throw InvalidArgument(message("Json: the string at ", path, " is not valid UTF-8 (byte ", i, " = 0x",
                                      hex[c >> 4], hex[c & 0xF], ")"));
      }
      out.append(s.substr(i, length));
      i += length;
    }
    out += '"';
  }

  /// Length of the valid UTF-8 sequence starting at s[i] (a byte >= 0x80), or 0 when it is invalid.
  static std::size_t utf8_sequence_length(std::string_view s, std::size_t i) {
    const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
    const unsigned char c = byte(i);
    std::size_t n = 0;
    unsigned char low = 0x80, high = 0xBF;  // allowed range of the second byte
    if (c >= 0xC2 && c <= 0xDF) {
      n = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      n = 3;
      if (c == 0xE0) low = 0xA0;   // no overlong forms
      if (c == 0xED) high = 0x9F;  // no surrogates
    } else if (c >= 0xF0 && c <= 0xF4) {
      n = 4;
      if (c == 0xF0) low = 0x90;
      if (c == 0xF4) high = 0x8F;  // nothing above U+10FFFF
    } else {
      return 0;
    }
    if (i + n > s.size()) return 0;
    if (byte(i + 1) < low || byte(i + 1) > high) return 0;
    for (std::size_t k = 2; k < n; ++k) {
      if (byte(i + k) < 0x80 || byte(i + k) > 0xBF) return 0;
    }
    return n;
  }

  std::variant<std::nullptr_t, bool, std::int64_t, std::uint64_t, double, std::string, Array, Object> value_{nullptr};
};

/// {"mean": m, "std": s}; a NaN entry (a metric that was not computed) becomes null.
[[nodiscard]] inline Json to_json(const metrics::Statistic& statistic) {
  auto number = [](double v) { return std::isnan(v) ? Json(nullptr) : Json(v); };
  return Json::object({{"mean", number(statistic.mean)}, {"std", number(statistic.std)}});
}

/// The evaluation summary under the paper's names: {"episodes", "RR", "CR", "CR_per_constraint", "CV",
/// "CV_per_constraint", "SE", "length"}; RR, CR, CV, SE and length as {"mean", "std"}, both null for a metric that
/// was not computed (SE without primary dimensions).
[[nodiscard]] inline Json to_json(const metrics::EvaluationSummary& summary) {
  Json per_constraint = Json::array();
  for (const auto& s : summary.cost_return_per_constraint) per_constraint.push_back(to_json(s));
  Json rates = Json::array();
  for (double r : summary.violation_rate_per_constraint) rates.push_back(r);
  return Json::object({{"episodes", summary.episodes},
                       {"RR", to_json(summary.reward_return)},
                       {"CR", to_json(summary.cost_return)},
                       {"CR_per_constraint", std::move(per_constraint)},
                       {"CV", to_json(summary.constraint_violation)},
                       {"CV_per_constraint", std::move(rates)},
                       {"SE", to_json(summary.state_entropy)},
                       {"length", to_json(summary.length)}});
}

/// Writes `value.dump(indent)` to `path`, replacing it only once the whole text is written
/// (write_file_atomically: a failed write leaves the previous file as it was). Throws IoError when the file
/// cannot be written, InvalidArgument for values JSON cannot hold (see Json). Nothing is written when dump()
/// throws.
inline void write_json(const std::string& path, const Json& value, int indent = 2) {
  const std::string text = value.dump(indent);
  write_file_atomically(path, text, "write_json");
}

}  // namespace dial::io
