// A small strict JSON reader (RFC 8259) for dial-reproduce: it reads back the metrics.json files the classic
// programs write with dial::io::write_json. Strict: one value, no trailing commas, comments, NaN or leading
// zeros, escapes checked (\uXXXX with surrogate pairs to UTF-8), no raw control characters, no duplicate keys,
// nesting at most 256 deep. Errors raise dial::IoError naming the source and the byte offset.
#pragma once

#include <charconv>
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"

namespace dial_reproduce {

struct JsonMember;

struct JsonValue {
  enum class Kind { null, boolean, number, string, array, object };
  Kind kind = Kind::null;
  bool boolean = false;
  double number = 0.0;
  std::string string;
  std::vector<JsonValue> array;
  /// Members in file order. A struct of its own, not std::pair<std::string, JsonValue>: instantiating that pair
  /// inside JsonValue's definition needs JsonValue complete, which clang enforces.
  std::vector<JsonMember> object;

  [[nodiscard]] bool is_number() const noexcept { return kind == Kind::number; }
  /// The member `key` of an object, or nullptr (also when this is not an object).
  [[nodiscard]] const JsonValue* find(std::string_view key) const noexcept;
  /// The number at the path keys[0].keys[1]..., or nullptr when a member is missing or not a number.
  [[nodiscard]] const double* number_at(std::initializer_list<std::string_view> keys) const noexcept;
  /// The string at the path, or nullptr.
  [[nodiscard]] const std::string* string_at(std::initializer_list<std::string_view> keys) const noexcept;
};

struct JsonMember {
  std::string first;  // the key
  JsonValue second;   // the value
};

inline const JsonValue* JsonValue::find(std::string_view key) const noexcept {
  if (kind != Kind::object) return nullptr;
  for (const auto& [k, v] : object) {
    if (k == key) return &v;
  }
  return nullptr;
}

inline const double* JsonValue::number_at(std::initializer_list<std::string_view> keys) const noexcept {
  const JsonValue* v = this;
  for (auto k : keys) {
    v = v->find(k);
    if (v == nullptr) return nullptr;
  }
  return v->is_number() ? &v->number : nullptr;
}

inline const std::string* JsonValue::string_at(std::initializer_list<std::string_view> keys) const noexcept {
  const JsonValue* v = this;
  for (auto k : keys) {
    v = v->find(k);
    if (v == nullptr) return nullptr;
  }
  return v->kind == Kind::string ? &v->string : nullptr;
}

namespace detail {

class JsonParser {
 public:
  JsonParser(std::string_view text, std::string origin) : text_(text), origin_(std::move(origin)) {}

  JsonValue document() {
    skip_space();
    JsonValue v = value(0);
    skip_space();
    if (pos_ != text_.size()) fail("unexpected text after the JSON value");
    return v;
  }

 private:
  [[noreturn]] void fail(std::string_view what) const {
    throw dial::IoError(dial::message("'", origin_, "': invalid JSON at byte ", pos_, ": ", what));
  }
  [[nodiscard]] bool at_end() const noexcept { return pos_ >= text_.size(); }
  [[nodiscard]] char peek() const noexcept { return at_end() ? '\0' : text_[pos_]; }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  void skip_space() noexcept {
    while (!at_end() && (text_[pos_] == ' ' || text_[pos_] == '\t' || text_[pos_] == '\n' || text_[pos_] == '\r')) {
      ++pos_;
    }
  }
  void literal(std::string_view word) {
    if (text_.substr(pos_, word.size()) != word) fail("unknown literal");
    pos_ += word.size();
  }

  JsonValue value(int depth) {
    if (depth > 256) fail("nesting deeper than 256");
    JsonValue v;
    switch (peek()) {
      case '{':
        v.kind = JsonValue::Kind::object;
        ++pos_;
        skip_space();
        if (peek() == '}') {
          ++pos_;
          return v;
        }
        for (;;) {
          skip_space();
          if (peek() != '"') fail("expected a member name");
          std::string key = string_body();
          for (const auto& member : v.object) {
            if (member.first == key) fail("duplicate key '" + key + "'");
          }
          skip_space();
          expect(':');
          skip_space();
          JsonValue member = value(depth + 1);
          v.object.push_back(JsonMember{std::move(key), std::move(member)});
          skip_space();
          if (peek() == ',') {
            ++pos_;
            continue;
          }
          expect('}');
          return v;
        }
      case '[':
        v.kind = JsonValue::Kind::array;
        ++pos_;
        skip_space();
        if (peek() == ']') {
          ++pos_;
          return v;
        }
        for (;;) {
          skip_space();
          v.array.push_back(value(depth + 1));
          skip_space();
          if (peek() == ',') {
            ++pos_;
            continue;
          }
          expect(']');
          return v;
        }
      case '"':
        v.kind = JsonValue::Kind::string;
        v.string = string_body();
        return v;
      case 't':
        literal("true");
        v.kind = JsonValue::Kind::boolean;
        v.boolean = true;
        return v;
      case 'f':
        literal("false");
        v.kind = JsonValue::Kind::boolean;
        return v;
      case 'n':
        literal("null");
        return v;
      default:
        v.kind = JsonValue::Kind::number;
        v.number = number();
        return v;
    }
  }

  static bool digit(char c) noexcept { return c >= '0' && c <= '9'; }

  double number() {
    const std::size_t begin = pos_;
    if (peek() == '-') ++pos_;
    if (peek() == '0') {
      ++pos_;
    } else if (peek() >= '1' && peek() <= '9') {
      while (digit(peek())) ++pos_;
    } else {
      fail("expected a value");
    }
    if (peek() == '.') {
      ++pos_;
      if (!digit(peek())) fail("expected a digit after '.'");
      while (digit(peek())) ++pos_;
    }
    if (peek() == 'e' || peek() == 'E') {
      ++pos_;
      if (peek() == '+' || peek() == '-') ++pos_;
      if (!digit(peek())) fail("expected a digit in the exponent");
      while (digit(peek())) ++pos_;
    }
    double out = 0.0;
    const char* first = text_.data() + begin;
    const char* last = text_.data() + pos_;
    const auto [end, ec] = std::from_chars(first, last, out);
    if (ec != std::errc() || end != last) {
      pos_ = begin;
      fail("number out of range");
    }
    return out;
  }

  unsigned hex4() {
    unsigned code = 0;
    for (int i = 0; i < 4; ++i) {
      const char c = peek();
      unsigned d = 0;
      if (c >= '0' && c <= '9') {
        d = static_cast<unsigned>(c - '0');
      } else if (c >= 'a' && c <= 'f') {
        d = static_cast<unsigned>(c - 'a' + 10);
      } else if (c >= 'A' && c <= 'F') {
        d = static_cast<unsigned>(c - 'A' + 10);
      } else {
        fail("expected four hexadecimal digits after \\u");
      }
      code = code * 16 + d;
      ++pos_;
    }
    return code;
  }

  static void append_utf8(std::string& out, std::uint32_t cp) {
    if (cp < 0x80) {
      out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      out += static_cast<char>(0xC0 | (cp >> 6));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      out += static_cast<char>(0xE0 | (cp >> 12));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
      out += static_cast<char>(0xF0 | (cp >> 18));
      out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    }
  }

  std::string string_body() {
    expect('"');
    std::string out;
    for (;;) {
      if (at_end()) fail("unterminated string");
      const char c = text_[pos_];
      if (c == '"') {
        ++pos_;
        return out;
      }
      if (static_cast<unsigned char>(c) < 0x20) fail("raw control character in a string");
      if (c != '\\') {
        out += c;
        ++pos_;
        continue;
      }
      ++pos_;
      const char e = peek();
      ++pos_;
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'n': out += '\n'; break;
        case 'r': out += '\r'; break;
        case 't': out += '\t'; break;
        case 'u': {
          std::uint32_t cp = hex4();
          if (cp >= 0xD800 && cp <= 0xDBFF) {
            if (peek() != '\\') fail("unpaired high surrogate");
            ++pos_;
            if (peek() != 'u') fail("unpaired high surrogate");
            ++pos_;
            const std::uint32_t low = hex4();
            if (low < 0xDC00 || low > 0xDFFF) fail("invalid low surrogate");
            cp = 0x10000 + ((cp - 0xD800) << 10) + (low - 0xDC00);
          } else if (cp >= 0xDC00 && cp <= 0xDFFF) {
            fail("unpaired low surrogate");
          }
          append_utf8(out, cp);
          break;
        }
        default:
          --pos_;
          fail("invalid escape");
      }
    }
  }

  std::string_view text_;
  std::string origin_;
  std::size_t pos_ = 0;
};

}  // namespace detail

/// Parses one JSON document; `origin` names it in errors (a path, "<string>").
[[nodiscard]] inline JsonValue parse_json(std::string_view text, const std::string& origin = "<string>") {
  return detail::JsonParser(text, origin).document();
}

/// Reads and parses a JSON file; IoError when it cannot be read or is not valid JSON.
[[nodiscard]] inline JsonValue read_json_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw dial::IoError(dial::message("cannot open '", path, "'"));
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return parse_json(text, path);
}

}  // namespace dial_reproduce
