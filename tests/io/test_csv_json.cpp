// Tests of the CSV writer/reader (exact text, bit-exact round trips, malformed files) and the JSON writer.
// Reference: RFC 4180 and RFC 8259; the JSON output is also parsed by Python's json module when python3 exists.
#include <catch2/catch.hpp>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "dial/io/csv.hpp"
#include "dial/io/json.hpp"
#include "temp_path.hpp"

using Catch::Matchers::Contains;
using dial::Index;
using dial_test::TempPath;
namespace io = dial::io;

namespace {

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void put(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

}  // namespace

TEST_CASE("numbers are written in shortest round-trip form", "[io]") {
  CHECK(io::format_number(0.1) == "0.1");
  CHECK(io::format_number(1e6) == "1000000");
  CHECK(io::format_number(-3.0) == "-3");
  CHECK(io::format_number(-0.0) == "-0");
  CHECK(io::format_number(1e300) == "1e+300");
  CHECK(io::format_number(999999999999999.0) == "999999999999999");  // integral and below 1e15: fixed (docs/io.md)
  CHECK(io::format_number(1e15) == "1e+15");
  CHECK(io::format_number(1.0 / 3.0) == "0.3333333333333333");
  CHECK(io::format_number(std::numeric_limits<double>::denorm_min()) == "5e-324");
  CHECK(io::format_number(NAN) == "nan");
  CHECK(io::format_number(-INFINITY) == "-inf");
  // Every one of these parses back to the same bits.
  for (double v : {0.1, 1.0 / 3.0, 2.0 / 3.0, 1e-310, 6.02214076e23, -123456.789, 9007199254740993.0, -0.0}) {
    double back = 0.0;
    REQUIRE(io::parse_number(io::format_number(v), back));
    CHECK(same_bits(back, v));
  }
  double x = 0.0;
  CHECK_FALSE(io::parse_number("1.5x", x));
  CHECK_FALSE(io::parse_number("", x));
  CHECK_FALSE(io::parse_number("1e999", x));
  CHECK(io::parse_number("+2.5", x));
  CHECK(x == 2.5);
  CHECK_FALSE(io::parse_number("+-5", x));  // a sign after the '+' is not a number
  CHECK_FALSE(io::parse_number("+-inf", x));
  CHECK_FALSE(io::parse_number("+", x));
  CHECK(io::parse_number("-5", x));
  CHECK(x == -5.0);
}

TEST_CASE("CsvWriter writes a header and rows with exact text", "[io]") {
  TempPath file(".csv");
  {
    io::CsvWriter writer(file, {"step", "reward return", "a,b", "say \"hi\"", " edge"});
    writer.write_row({1000000.0, 0.1, -2.5, NAN, 1.0});
    writer.write_row(Eigen::Matrix<double, 5, 1>(2.0, 1e-20, INFINITY, -0.0, 1.0));
    CHECK(writer.rows() == 2);
    writer.close();
  }
  // A name with an edge space is quoted, like one with a comma or a quote (RFC 4180, docs/io.md).
  CHECK(slurp(file) == "step,reward return,\"a,b\",\"say \"\"hi\"\"\",\" edge\"\n1000000,0.1,-2.5,nan,1\n"
                       "2,1e-20,inf,-0,1\n");
}

TEST_CASE("CSV round trip is bit-exact, names with quotes and commas included", "[io]") {
  TempPath file(".csv");
  io::CsvTable table;
  table.columns = {"x", "weird, \"name\"", " padded "};
  table.values.resize(5, 3);
  table.values << 0.1, 1.0 / 3.0, -0.0,  //
      1e-310, 6.02214076e23, NAN,       //
      INFINITY, -INFINITY, 7.0,         //
      9007199254740993.0, -123456.789, 1e300, //
      std::nextafter(1.0, 2.0), 2.0 / 3.0, 0.0;
  io::write_csv(file, table);
  const auto back = io::read_csv(file);
  REQUIRE(back.columns == table.columns);
  REQUIRE(back.rows() == 5);
  REQUIRE(back.values.cols() == 3);
  for (Index r = 0; r < 5; ++r) {
    for (Index c = 0; c < 3; ++c) {
      INFO("row " << r << " column " << c);
      if (std::isnan(table.values(r, c))) {
        CHECK(std::isnan(back.values(r, c)));
      } else {
        CHECK(same_bits(back.values(r, c), table.values(r, c)));
      }
    }
  }
  CHECK(back.column("x")(3) == 9007199254740993.0);
  CHECK_THROWS_WITH(back.column("y"), Contains("no column 'y'") && Contains("x"));
}

TEST_CASE("read_csv accepts CRLF, a byte-order mark, blanks around numbers and a header-only file", "[io]") {
  TempPath file(".csv");
  put(file, "\xEF\xBB\xBF" "a,b\r\n 1 ,+2e3\r\n-4\t,\t5\r\n\r\n");
  const auto t = io::read_csv(file);
  REQUIRE(t.columns == std::vector<std::string>{"a", "b"});
  REQUIRE(t.rows() == 2);
  CHECK(t.values(0, 0) == 1.0);
  CHECK(t.values(0, 1) == 2000.0);
  CHECK(t.values(1, 0) == -4.0);
  CHECK(t.values(1, 1) == 5.0);
  put(file, "only,header\n");
  const auto empty = io::read_csv(file);
  CHECK(empty.rows() == 0);
  CHECK(empty.values.cols() == 2);
}

TEST_CASE("malformed CSV files raise IoError naming the file and the problem", "[io]") {
  TempPath file(".csv");
  CHECK_THROWS_AS(io::read_csv(file.str() + ".missing"), dial::IoError);
  CHECK_THROWS_WITH(io::read_csv(file.str() + ".missing"), Contains("cannot open") && Contains(".missing"));
  put(file, "");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("empty") && Contains(file.str()));
  put(file, "a,b\n1,2\n3\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 3") && Contains("1 fields, expected 2"));
  put(file, "a,b\n1,2,3\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 2") && Contains("3 fields"));
  put(file, "a,b\n1,two\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 2") && Contains("column 'b'") && Contains("'two'"));
  put(file, "a,b\n1,\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("column 'b'"));
  put(file, "\"a,b\n1\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("unterminated quote"));
  put(file, "a,a\n1,2\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("'a' appears twice"));
  put(file, "a,,c\n1,2,3\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("column 1 has an empty name"));
  put(file, "a\n1\n\n2\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 3") && Contains("blank line"));
  put(file, "a,b\n1,\"2\"x\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 2") && Contains("malformed quoted field"));
  put(file, "a\n+-5\n");
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 2") && Contains("cannot read '+-5'"));
  put(file, "a,b\r1,2\r3,4\r");  // CR-only line ends
  CHECK_THROWS_AS(io::read_csv(file), dial::IoError);
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 1 column 4") && Contains("carriage return without a line feed"));
  put(file, "a,b\r\n1,2\r\n3\r4,5\r\n");  // a stray CR inside a CRLF file
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 3 column 2") && Contains("carriage return"));
  put(file, "a,b\r\n1,2\r");  // a last line ending in a lone CR
  CHECK_THROWS_WITH(io::read_csv(file), Contains("line 2 column 4") && Contains("carriage return"));
  put(file, "a\n1e999\n");
  CHECK_THROWS_AS(io::read_csv(file), dial::IoError);  // out of the double range
  CHECK_THROWS_AS(io::read_csv(std::filesystem::temp_directory_path().string()), dial::IoError);  // a directory
}

TEST_CASE("CsvWriter rejects bad columns, wrong row sizes and unwritable paths", "[io]") {
  TempPath file(".csv");
  CHECK_THROWS_AS(io::CsvWriter(file, {}), dial::InvalidArgument);
  CHECK_THROWS_WITH(io::CsvWriter(file, {"a", "a"}), Contains("'a' appears twice"));
  CHECK_THROWS_WITH(io::CsvWriter(file, {"a", ""}), Contains("column 1 has an empty name"));
  // read_csv reads one record per line: a name with a line break could not be read back.
  CHECK_THROWS_AS(io::CsvWriter(file, {"a", "b\nc"}), dial::InvalidArgument);
  CHECK_THROWS_WITH(io::CsvWriter(file, {"a\rb"}), Contains("column 0 name 'a\rb' contains a line break"));
  CHECK_THROWS_AS(io::write_csv(file, io::CsvTable{{"x\r\ny"}, dial::Matrix::Zero(1, 1)}), dial::InvalidArgument);
  io::CsvWriter writer(file, {"a", "b"});
  CHECK_THROWS_AS(writer.write_row({1.0}), dial::DimensionError);
  CHECK_THROWS_WITH(writer.write_row({1.0, 2.0, 3.0}), Contains("3 values, expected 2"));
  writer.close();
  CHECK_THROWS_WITH(writer.write_row({1.0, 2.0}), Contains("closed"));
  CHECK_THROWS_AS(io::CsvWriter("/nonexistent-dir-dial/x.csv", {"a"}), dial::IoError);
  io::CsvTable bad{{"a", "b"}, dial::Matrix::Zero(2, 3)};
  CHECK_THROWS_AS(io::write_csv(file, bad), dial::DimensionError);
}

TEST_CASE("write_map_csv writes one line per cell with the cell centres", "[io]") {
  TempPath file(".csv");
  dial::metrics::GridMap map;
  map.axes = {dial::PrimaryDimension{0, -1.0, 1.0, 2, "position"}, dial::PrimaryDimension{1, 0.0, 3.0, 3, "velocity"}};
  map.values.resize(2, 3);
  map.values << 0.1, 0.2, 0.3, 1.0 / 3.0, 0.5, 0.6;
  io::write_map_csv(file, map, "visits");
  const auto t = io::read_csv(file);
  REQUIRE(t.columns == std::vector<std::string>{"i", "j", "position", "velocity", "visits"});
  REQUIRE(t.rows() == 6);
  for (Index r = 0; r < 6; ++r) {
    const auto i = static_cast<Index>(t.values(r, 0));
    const auto j = static_cast<Index>(t.values(r, 1));
    CHECK(t.values(r, 2) == map.x_center(i));
    CHECK(t.values(r, 3) == map.y_center(j));
    CHECK(same_bits(t.values(r, 4), map.values(i, j)));
  }
  CHECK(t.values(3, 2) == 0.5);   // i = 1: centre of [0, 1]
  CHECK(t.values(3, 3) == 0.5);   // j = 0: centre of [0, 1]
}

TEST_CASE("Json dumps nested values compactly and indented", "[io]") {
  io::Json j = io::Json::object({{"name", "MountainCar"}, {"seed", 3}, {"ok", true}, {"none", nullptr}});
  j["RR"] = io::Json::object({{"mean", 92.9}, {"std", 0.5}});
  j["curve"] = io::Json::array(std::vector<double>{1.0, 0.1, 1e-300});
  j["empty"] = io::Json::array();
  j["nothing"] = io::Json::object();
  j["mixed"] = io::Json::array({1, "two", io::Json::array({3.5})});
  j["big"] = std::numeric_limits<std::uint64_t>::max();
  j["neg"] = std::numeric_limits<std::int64_t>::min();
  CHECK(j.dump(0) ==
        "{\"name\":\"MountainCar\",\"seed\":3,\"ok\":true,\"none\":null,\"RR\":{\"mean\":92.9,\"std\":0.5},"
        "\"curve\":[1.0,0.1,1e-300],\"empty\":[],\"nothing\":{},\"mixed\":[1,\"two\",[3.5]],"
        "\"big\":18446744073709551615,\"neg\":-9223372036854775808}");
  io::Json small = io::Json::object({{"a", io::Json::array({1, 2})}, {"b", io::Json::object({{"c", false}})}});
  CHECK(small.dump(2) == "{\n  \"a\": [\n    1,\n    2\n  ],\n  \"b\": {\n    \"c\": false\n  }\n}\n");
  // operator[] finds an existing member instead of appending a second one.
  j["seed"] = 4;
  CHECK(j.size() == 11);
  io::Json list;
  list.push_back(1.5);
  list.push_back("x");
  CHECK(list.dump(0) == "[1.5,\"x\"]");
  CHECK_THROWS_AS(list["key"], dial::InvalidArgument);
  CHECK_THROWS_AS(j.push_back(1), dial::InvalidArgument);
  CHECK(io::Json::array(Eigen::Vector3d(1.0, 2.0, 0.25)).dump(0) == "[1.0,2.0,0.25]");
  CHECK(io::Json(-0.0).dump(0) == "-0.0");
  CHECK(io::Json(1e6).dump(0) == "1000000.0");
  CHECK(io::Json(1e21).dump(0) == "1e+21");
}

TEST_CASE("Json copies are deep, values nested a million levels are copied and destroyed without recursion",
          "[io]") {
  io::Json original = io::Json::object({{"a", io::Json::array({1, io::Json::object({{"b", "text"}})})},
                                        {"c", 2.5}, {"d", io::Json::array()}});
  const std::string text = original.dump(0);
  io::Json copy = original;
  CHECK(copy.dump(0) == text);
  original["a"].push_back(3);  // the copy does not share the original's arrays
  CHECK(copy.dump(0) == text);
  io::Json assigned = 7;
  assigned = copy;
  CHECK(assigned.dump(0) == text);
  const io::Json& same = assigned;  // through a reference: clang warns on a spelled-out self-assignment
  assigned = same;                   // self-assignment keeps the value
  CHECK(assigned.dump(0) == text);
  assigned = assigned["a"];  // a value inside the target is copied before the target is replaced
  CHECK(assigned.dump(0) == R"([1,{"b":"text"}])");
  CHECK(assigned.at(1).dump(0) == R"({"b":"text"})");
  CHECK_THROWS_WITH(assigned.at(2), Contains("at(2)") && Contains("2 elements"));
  CHECK_THROWS_WITH(io::Json(1).at(0), Contains("not an array"));

  // A million nested arrays with a string at the bottom. Destroying or copying them recursed one call per
  // level and overflowed the 8 MiB stack (a segmentation fault at 1e6 levels in a -O2 build).
  constexpr int kLevels = 1'000'000;
  io::Json deep = "bottom";
  for (int i = 0; i < kLevels; ++i) {
    io::Json parent = io::Json::Array{};
    parent.push_back(std::move(deep));
    deep = std::move(parent);
  }
  io::Json deep_copy = deep;
  CHECK_THROWS_WITH(deep_copy.dump(0), Contains("nested deeper than 512"));
  // Walk down both values: the copy has the same shape and its own arrays.
  const io::Json* a = &deep;
  const io::Json* b = &deep_copy;
  int levels = 0;
  bool same_shape = true;
  while (same_shape && a->is_array()) {
    same_shape = b->is_array() && a->size() == 1 && b->size() == 1 && a != b;
    if (same_shape) {
      a = &a->at(0);
      b = &b->at(0);
      ++levels;
    }
  }
  CHECK(same_shape);
  CHECK(levels == kLevels);
  CHECK(b->dump(0) == "\"bottom\"");
  deep = nullptr;  // the million levels are destroyed here and, for deep_copy, at the end of the scope
  CHECK(deep.is_null());
}

TEST_CASE("Json escapes strings and rejects invalid UTF-8 and non-finite numbers naming the path", "[io]") {
  io::Json s = std::string("q\"b\\s/n\nt\tr\rf\fb\b\x01\x1f\x7f \xC3\xA9 \xE6\xBC\xA2 \xF0\x9F\x98\x80");
  CHECK(s.dump(0) == "\"q\\\"b\\\\s/n\\nt\\tr\\rf\\fb\\b\\u0001\\u001f\x7f \xC3\xA9 \xE6\xBC\xA2 \xF0\x9F\x98\x80\"");
  io::Json key = io::Json::object({{"a\"b", 1}});
  CHECK(key.dump(0) == "{\"a\\\"b\":1}");

  io::Json doc;
  doc["summary"]["se"] = NAN;
  CHECK_THROWS_AS(doc.dump(), dial::InvalidArgument);
  CHECK_THROWS_WITH(doc.dump(), Contains("$.summary.se") && Contains("nan"));
  io::Json arr = io::Json::object({{"curve", io::Json::array({1.0, INFINITY})}});
  CHECK_THROWS_WITH(arr.dump(), Contains("$.curve[1]") && Contains("inf"));
  for (const char* bad : {"\xC0\xAF", "\xE0\x80\xAF", "\xED\xA0\x80", "\xF4\x90\x80\x80", "\xFF", "\xC3", "\x80",
                          "\xE6\xBC\x41", "\xF0\x9F\x98\x41"}) {  // the last two: a bad third or fourth byte
    io::Json b = io::Json::object({{"text", std::string(bad)}});
    CHECK_THROWS_WITH(b.dump(), Contains("$.text") && Contains("UTF-8"));
  }
  io::Json twice = io::Json::object({{"run", io::Json::object({{"a", 1}, {"a", 2}})}});
  CHECK_THROWS_WITH(twice.dump(), Contains("$.run") && Contains("'a' twice"));
  const char* no_text = nullptr;  // std::string(nullptr) threw std::logic_error before
  CHECK_THROWS_AS(io::Json(no_text), dial::InvalidArgument);
  CHECK(io::Json(nullptr).is_null());
  // Nesting: kMaxDepth arrays are written; deeper values raise InvalidArgument (a stack overflow before).
  auto nested = [](int levels) {
    io::Json j = 1;
    for (int i = 0; i < levels; ++i) {
      io::Json a = io::Json::Array{};
      a.push_back(std::move(j));
      j = std::move(a);
    }
    return j;
  };
  const std::string deepest = nested(io::Json::kMaxDepth).dump(0);
  CHECK(deepest.size() == 2 * static_cast<std::size_t>(io::Json::kMaxDepth) + 1);
  CHECK_THROWS_AS(nested(io::Json::kMaxDepth + 1).dump(0), dial::InvalidArgument);
  CHECK_THROWS_WITH(nested(600).dump(2), Contains("$[0][0]") && Contains("nested deeper than 512"));
  CHECK_THROWS_AS(io::write_json("/nonexistent-dir-dial/x.json", io::Json(1)), dial::IoError);
  // A write that fails (its partial file cannot be created) leaves the previous file as it was.
  TempPath kept(".json");
  io::write_json(kept, io::Json::object({{"RR", 92.9}}));
  std::filesystem::create_directory(kept.str() + ".partial");
  CHECK_THROWS_WITH(io::write_json(kept, io::Json(1)), Contains("write_json") && Contains(kept.str()));
  std::filesystem::remove(kept.str() + ".partial");
  std::ifstream in(kept.str());
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  CHECK(text == "{\n  \"RR\": 92.9\n}\n");
}

TEST_CASE("write_json output is read back exactly by Python's json module", "[io]") {
#ifndef DIAL_TEST_PYTHON
  WARN("python3 not found at configure time: the independent JSON parse is skipped");
#else
  TempPath json_file(".json"), expected_file(".txt"), script_file(".py");
  const std::string text = "q\"b\\ \n\t\x01\x1f \xC3\xA9 \xE6\xBC\xA2 \xF0\x9F\x98\x80 end";
  const std::vector<double> numbers{0.1, 1.0 / 3.0, 5e-324, 1.7976931348623157e308, -0.0, 1e6, 92.9};
  io::Json doc = io::Json::object({{"text", text}, {"numbers", io::Json::array(numbers)}});
  doc["nested"]["deep"] = io::Json::array({io::Json::object({{"k", nullptr}}), true, -7});
  doc["u64"] = std::numeric_limits<std::uint64_t>::max();
  io::write_json(json_file, doc);
  // Expected values in forms Python decodes without ambiguity: hex bytes of the string, hex floats.
  std::string expected;
  for (unsigned char c : text) {
    char hex[3];
    std::snprintf(hex, sizeof hex, "%02x", c);
    expected += hex;
  }
  expected += '\n';
  for (double v : numbers) {
    char hex[40];
    std::snprintf(hex, sizeof hex, "%a\n", v);
    expected += hex;
  }
  put(expected_file, expected);
  put(script_file,
      "import json, math, sys\n"
      "d = json.load(open(sys.argv[1], encoding='utf-8'))\n"
      "lines = open(sys.argv[2]).read().split('\\n')\n"
      "assert d['text'].encode('utf-8') == bytes.fromhex(lines[0]), d['text']\n"
      "nums = [float.fromhex(x) for x in lines[1:] if x]\n"
      "assert len(d['numbers']) == len(nums)\n"
      "for a, b in zip(d['numbers'], nums):\n"
      "    assert a == b and math.copysign(1, a) == math.copysign(1, b), (a, b)\n"
      "assert d['nested'] == {'deep': [{'k': None}, True, -7]}\n"
      "assert all(isinstance(x, float) for x in d['numbers'])\n"
      "assert d['u64'] == 2**64 - 1\n"
      "assert list(d.keys()) == ['text', 'numbers', 'nested', 'u64']\n");
  const std::string command = std::string(DIAL_TEST_PYTHON) + " " + script_file.str() + " " + json_file.str() + " " +
                              expected_file.str();
  CHECK(std::system(command.c_str()) == 0);
#endif
}

TEST_CASE("evaluation summaries and episodes export to JSON and CSV under the paper's names", "[io]") {
  std::vector<dial::metrics::EpisodeStats> episodes(2);
  episodes[0].reward_return = 10.0;
  episodes[0].cost_return = dial::CostVector::Constant(1, 1.0);
  episodes[0].length = 400;
  episodes[0].truncated = true;
  episodes[1].reward_return = 20.0;
  episodes[1].cost_return = dial::CostVector::Constant(1, 3.0);
  episodes[1].length = 120;
  episodes[1].terminated = true;
  const auto summary = dial::metrics::summarize(episodes, 0.005, 400);  // CR / T: 0.0025, 0.0075
  CHECK(io::to_json(summary).dump(0) ==
        "{\"episodes\":2,\"RR\":{\"mean\":15.0,\"std\":5.0},\"CR\":{\"mean\":2.0,\"std\":1.0},"
        "\"CR_per_constraint\":[{\"mean\":2.0,\"std\":1.0}],\"CV\":{\"mean\":0.5,\"std\":0.5},"
        "\"CV_per_constraint\":[0.5],\"SE\":{\"mean\":null,\"std\":null},\"length\":{\"mean\":260.0,\"std\":140.0}}");

  TempPath file(".csv");
  io::write_episodes_csv(file, episodes);
  const auto t = io::read_csv(file);
  REQUIRE(t.columns == std::vector<std::string>{"episode", "RR", "CR", "length", "terminated", "truncated", "SE"});
  REQUIRE(t.rows() == 2);
  CHECK(t.column("RR")(1) == 20.0);
  CHECK(t.column("CR")(1) == 3.0);
  CHECK(t.column("length")(0) == 400.0);
  CHECK(t.column("terminated")(1) == 1.0);
  CHECK(t.column("truncated")(0) == 1.0);
  CHECK(std::isnan(t.column("SE")(0)));
  episodes[1].cost_return = dial::CostVector::Zero(2);
  CHECK_THROWS_AS(io::write_episodes_csv(file, episodes), dial::DimensionError);
  // Two constraints: one CR column each, CR_0 and CR_1.
  episodes[0].cost_return = dial::CostVector::Constant(2, 4.0);
  io::write_episodes_csv(file, episodes);
  const auto two = io::read_csv(file);
  REQUIRE(two.columns ==
          std::vector<std::string>{"episode", "RR", "CR_0", "CR_1", "length", "terminated", "truncated", "SE"});
  CHECK(two.column("CR_0")(0) == 4.0);
  CHECK(two.column("CR_1")(1) == 0.0);
}

TEST_CASE("read_map_csv reads back write_map_csv exactly and rejects malformed maps", "[io]") {
  dial_test::TempPath file(".csv");
  dial::metrics::GridMap map;
  map.axes = {dial::PrimaryDimension{0, -1.2, 0.6, 6, "position"},
              dial::PrimaryDimension{1, -0.07, 0.07, 4, "velocity"}};
  map.values.resize(6, 4);
  for (Index i = 0; i < 6; ++i) {
    for (Index j = 0; j < 4; ++j) {
      map.values(i, j) = 0.1 * static_cast<double>(i) - std::exp(0.3 * static_cast<double>(j));
    }
  }
  io::write_map_csv(file.str(), map, "frequency");
  const auto back = io::read_map_csv(file.str());
  CHECK(back.map.values == map.values);  // shortest round-trip numbers: bit for bit
  CHECK(back.axis_names[0] == "position");
  CHECK(back.axis_names[1] == "velocity");
  CHECK(back.value_name == "frequency");
  CHECK(back.map.axes[0].bins == 6);
  CHECK(back.map.axes[1].bins == 4);
  CHECK(back.map.axes[0].low == Approx(-1.2).margin(1e-12));
  CHECK(back.map.axes[0].high == Approx(0.6).margin(1e-12));
  CHECK(back.map.axes[1].low == Approx(-0.07).margin(1e-12));
  CHECK(back.map.axes[1].high == Approx(0.07).margin(1e-12));

  auto write = [&](const std::string& text) {
    std::ofstream f(file.str(), std::ios::trunc);
    f << text;
  };
  write("i,j,x,y,v\n0,0,0.5,0.5,1\n1,0,1.5,0.5,2\n0,1,0.5,1.5,3\n");  // cell (1, 1) missing
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("3 lines for a 2x2 grid"));
  write("i,j,x,y,v\n0,0,0.5,0.5,1\n1,0,1.5,0.5,2\n0,1,0.5,1.5,3\n0,0,0.5,0.5,4\n");  // (1, 1) -> (0, 0)
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("appears twice"));
  write("i,j,x,y,v\n0.5,0,0.5,0.5,1\n");
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("not a non-negative integer"));
  write("a,j,x,y,v\n0,0,0.5,0.5,1\n");
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("must have the columns i, j, x, y, value"));
  write("i,j,x,y,v\n0,0,0.5,0.5,1\n1,0,1.5,0.5,2\n0,1,0.7,1.5,3\n1,1,1.5,1.5,4\n");
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("another centre"));
  write("i,j,x,y,v\n0,0,0,0,1\n1,0,10,0,2\n2,0,2,0,3\n");  // centres 0, 10, 2: not evenly spaced
  CHECK_THROWS_AS(io::read_map_csv(file.str()), dial::IoError);
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("x centre of cell 1 is 10") && Contains("put it at 1"));
  write("i,j,x,y,v\n0,0,0,0,1\n0,1,0,1,2\n0,2,0,2.5,3\n0,3,0,3,4\n");
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("y centre of cell 2 is 2.5"));
  write("i,j,x,y,v\n0,0,-1e308,0,1\n1,0,1e308,0,2\n");  // finite centres, infinite bounds
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("the x centres") && Contains("not a finite interval"));
  write("i,j,x,y,v\n0,0,0,1e17,1\n");  // one bin of width 1 vanishes next to 1e17
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("the y centres") && Contains("not a finite interval"));
  write("i,j,x,y,v\n");
  CHECK_THROWS_WITH(io::read_map_csv(file.str()), Contains("no cell"));
  CHECK_THROWS_AS(io::read_map_csv(file.str() + ".missing"), dial::IoError);
}
