// The strict JSON reader of dial-reproduce (examples/reproduce/json_reader.hpp): it reads back what
// dial::io::write_json writes (numbers bit-exact), and rejects malformed documents with dial::IoError naming
// the source and the offset.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <string>

#include "../../examples/reproduce/json_reader.hpp"
#include "dial/core/error.hpp"
#include "dial/io/json.hpp"
#include "temp_path.hpp"

using Catch::Matchers::Contains;
using dial_reproduce::JsonValue;
using dial_reproduce::parse_json;

TEST_CASE("reproduce JSON reader: round trip of write_json output", "[baselines][json]") {
  dial::io::Json j = dial::io::Json::object({{"method", "mecl"}, {"seconds", 12.5}});
  j["summary"] = dial::io::Json::object({{"RR", dial::io::Json::object({{"mean", 0.1}, {"std", 1e-300}})},
                                         {"SE", dial::io::Json::object({{"mean", nullptr}, {"std", nullptr}})},
                                         {"episodes", 20}});
  j["list"] = dial::io::Json::array({1, -2.5, "x\"y\\z\n", true, false, nullptr});
  const dial_test::TempPath path(".json", "json-reader");
  dial::io::write_json(path, j);
  const JsonValue v = dial_reproduce::read_json_file(path);
  REQUIRE(v.kind == JsonValue::Kind::object);
  CHECK(*v.string_at({"method"}) == "mecl");
  CHECK(*v.number_at({"seconds"}) == 12.5);
  CHECK(*v.number_at({"summary", "RR", "mean"}) == 0.1);
  CHECK(*v.number_at({"summary", "RR", "std"}) == 1e-300);
  CHECK(*v.number_at({"summary", "episodes"}) == 20.0);
  CHECK(v.number_at({"summary", "SE", "mean"}) == nullptr);  // null, not a number
  CHECK(v.number_at({"summary", "missing"}) == nullptr);
  const JsonValue& list = *v.find("list");
  REQUIRE(list.array.size() == 6);
  CHECK(list.array[1].number == -2.5);
  CHECK(list.array[2].string == "x\"y\\z\n");
  CHECK(list.array[3].boolean);
  CHECK(list.array[5].kind == JsonValue::Kind::null);
  // Numbers of every magnitude written by write_json read back bit-exactly.
  for (double x : {0.3, -1.0 / 3.0, 6.02214076e23, 5e-324, std::numeric_limits<double>::max(), -0.0}) {
    const JsonValue n = parse_json(dial::io::Json(x).dump(0));
    CHECK(n.number == x);
    CHECK(std::signbit(n.number) == std::signbit(x));
  }
  CHECK(parse_json(R"("\u00e9\ud83d\ude00\/")").string == "\xc3\xa9\xf0\x9f\x98\x80/");
  CHECK(parse_json(" [ ] ").array.empty());
  CHECK(parse_json("{}").object.empty());
}

TEST_CASE("reproduce JSON reader: malformed documents raise IoError", "[baselines][json]") {
  for (const char* bad : {"", "{", "[1,]", "{\"a\":1,}", "01", "1.", ".5", "1e", "+1", "NaN", "Infinity", "tru",
                          "\"abc", "\"a\x01\"", "\"\\x\"", "\"\\ud800\"", "\"\\udc00\"", "{\"a\":1 \"b\":2}",
                          "{\"a\":1,\"a\":2}", "[1] 2", "// c\n1", "{a:1}", "1e999"}) {
    INFO(bad);
    CHECK_THROWS_AS(parse_json(bad, "doc.json"), dial::IoError);
  }
  CHECK_THROWS_WITH(parse_json("[1,]", "doc.json"), Contains("doc.json") && Contains("byte 3"));
  CHECK_THROWS_WITH(parse_json("{\"a\":1,\"a\":2}"), Contains("duplicate key 'a'"));
  CHECK_THROWS_WITH(dial_reproduce::read_json_file("/nonexistent/dial.json"), Contains("/nonexistent/dial.json"));
  CHECK_THROWS_AS(parse_json(std::string(300, '[') + std::string(300, ']')), dial::IoError);
}
