// Tests of dial/io/svg_plot.hpp: the 1-2-5 ticks against hand-computed ranges, tick labels, the data-to-pixel
// map on known geometry, gaps, logarithmic axes, escaping, the errors, and the document parsed by Python's
// XML parser (an independent check of well-formedness) when Python was found at configure time.
#include <catch2/catch.hpp>

#include <dial/io/csv.hpp>
#include <dial/io/svg_plot.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

#include "temp_path.hpp"

namespace io = dial::io;
using Catch::Matchers::Contains;
using dial_test::TempPath;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::size_t count(const std::string& text, const std::string& needle) {
  std::size_t n = 0;
  for (std::size_t at = text.find(needle); at != std::string::npos; at = text.find(needle, at + needle.size())) ++n;
  return n;
}

io::PlotPanel line_panel(std::vector<double> x, std::vector<double> y, std::string label = "run") {
  io::PlotPanel panel;
  panel.title = "panel";
  io::PlotSeries s;
  s.label = std::move(label);
  s.x = std::move(x);
  s.y = std::move(y);
  panel.series.push_back(std::move(s));
  return panel;
}

}  // namespace

TEST_CASE("nice steps and linear ticks follow the 1-2-5 series", "[io]") {
  CHECK(io::nice_step(0.3) == Approx(0.5));
  CHECK(io::nice_step(1.0) == Approx(1.0));
  CHECK(io::nice_step(1.1) == Approx(2.0));
  CHECK(io::nice_step(7.0) == Approx(10.0));
  CHECK(io::nice_step(0.0012) == Approx(0.002));
  CHECK(io::nice_step(1460.0) == Approx(2000.0));
  CHECK_THROWS_AS(io::nice_step(0.0), dial::InvalidArgument);
  CHECK_THROWS_AS(io::nice_step(kNaN), dial::InvalidArgument);

  auto a = io::linear_ticks(0.0, 97.0);  // 97 / 5 = 19.4 -> 20
  CHECK(a.step == Approx(20.0));
  CHECK(a.lo == 0.0);
  CHECK(a.hi == Approx(100.0));
  REQUIRE(a.ticks.size() == 6);
  CHECK(a.ticks[3] == Approx(60.0));

  auto b = io::linear_ticks(-3.2, 4.1);  // 7.3 / 5 = 1.46 -> 2
  CHECK(b.step == Approx(2.0));
  CHECK(b.lo == Approx(-4.0));
  CHECK(b.hi == Approx(6.0));
  CHECK(b.ticks.size() == 6);

  auto c = io::linear_ticks(5.0, 5.0);  // widened to [4.5, 5.5]: step 0.2, from 4.4 to 5.6
  CHECK(c.step == Approx(0.2));
  CHECK(c.lo == Approx(4.4));
  CHECK(c.hi == Approx(5.6));
  auto tight = io::linear_ticks(24000.0, 504000.0, 5, false);  // x axes span their data: ticks inside only
  CHECK(tight.lo == 24000.0);
  CHECK(tight.hi == 504000.0);
  CHECK(tight.step == Approx(100000.0));
  REQUIRE(tight.ticks.size() == 5);
  CHECK(tight.ticks.front() == Approx(100000.0));
  CHECK(tight.ticks.back() == Approx(500000.0));
  auto z = io::linear_ticks(-0.6, 0.6);  // 0 is exactly 0, not a rounding residue
  CHECK(std::count(z.ticks.begin(), z.ticks.end(), 0.0) == 1);

  CHECK_THROWS_AS(io::linear_ticks(2.0, 1.0), dial::InvalidArgument);
  CHECK_THROWS_AS(io::linear_ticks(kNaN, 1.0), dial::InvalidArgument);
  CHECK_THROWS_AS(io::linear_ticks(0.0, 1.0, 0), dial::InvalidArgument);
  // A range far narrower than its magnitude in many intervals: the tick indices would pass 2^52, where k + 1 is
  // k (the loop would never end); and more ticks than an axis holds.
  CHECK_THROWS_WITH(io::linear_ticks(1.0, 1.0 + 2e-12, 100000), Catch::Contains("too narrow a range"));
  CHECK_THROWS_AS(io::linear_ticks(0.0, 1.0, 20000), dial::InvalidArgument);
  CHECK(io::linear_ticks(0.0, 1.0, 5000).ticks.size() == 5001);
}

TEST_CASE("logarithmic ticks are decades, thinned beyond eight", "[io]") {
  auto a = io::log_ticks(0.003, 70.0);
  CHECK(a.lo == Approx(1e-3));
  CHECK(a.hi == Approx(100.0));
  CHECK(a.step == 1.0);
  CHECK(a.ticks.size() == 6);

  auto b = io::log_ticks(1e-5, 1e12);  // 17 decades: every third, from 1e-6 to 1e12
  CHECK(b.step == 3.0);
  REQUIRE(b.ticks.size() == 7);
  CHECK(b.ticks.front() == Approx(1e-6));
  CHECK(b.ticks.back() == Approx(1e12));

  auto c = io::log_ticks(10.0, 10.0);  // one decade at least
  CHECK(c.lo == Approx(10.0));
  CHECK(c.hi == Approx(100.0));

  // Subnormal and huge values: the decades stay in [1e-307, 1e308] (10^-328 was 0 before: log10 = -inf).
  auto d = io::log_ticks(5e-324, 1.0);
  CHECK(d.lo == 1e-307);
  CHECK(d.hi == 1.0);
  CHECK(d.step == 39.0);
  REQUIRE_FALSE(d.ticks.empty());
  CHECK(d.ticks.front() == Approx(1e-273));
  for (const double t : d.ticks) CHECK((std::isnormal(t) && t >= d.lo && t <= d.hi));
  auto e = io::log_ticks(1.0, 1.7e308);
  CHECK(e.lo == 1.0);
  CHECK(e.hi == 1e308);
  for (const double t : e.ticks) CHECK((std::isnormal(t) && t >= e.lo && t <= e.hi));
  auto f = io::log_ticks(1e308, 1.7e308);  // the top decade: one decade below it
  CHECK(f.lo == 1e307);
  CHECK(f.hi == 1e308);
  CHECK(io::log_ticks(1e-320, 1e-315).lo == 1e-307);

  CHECK_THROWS_AS(io::log_ticks(0.0, 1.0), dial::InvalidArgument);
  CHECK_THROWS_AS(io::log_ticks(-1.0, 1.0), dial::InvalidArgument);
  CHECK_THROWS_AS(io::log_ticks(10.0, 1.0), dial::InvalidArgument);
}

TEST_CASE("tick labels carry the decimals the step needs and k / M on large axes", "[io]") {
  CHECK(io::tick_label(200000.0, 50000.0, 1e6) == "200k");
  CHECK(io::tick_label(1500000.0, 500000.0, 2e7) == "1.5M");
  CHECK(io::tick_label(12000.0, 2000.0, 2e4) == "12k");
  CHECK(io::tick_label(0.0, 10000.0, 6e4) == "0");
  CHECK(io::tick_label(600.0, 200.0, 1000.0) == "600");
  CHECK(io::tick_label(0.4, 0.2, 1.0) == "0.4");
  CHECK(io::tick_label(0.05, 0.05, 0.3) == "0.05");
  CHECK(io::tick_label(-1e-17, 0.5, 3.0) == "0.0");
  CHECK(io::tick_label(1e-5, 1.0, 1.0, true) == "1e-5");
  CHECK(io::tick_label(0.01, 1.0, 1.0, true) == "0.01");
  CHECK(io::tick_label(100.0, 1.0, 1.0, true) == "100");
  CHECK(io::tick_label(1e6, 1.0, 1.0, true) == "1e6");
  // A step or a logarithmic tick without a finite logarithm: refused (the decimals would come from +-inf).
  CHECK_THROWS_WITH(io::tick_label(1.0, 0.0, 1.0), Catch::Contains("step must be positive and finite, got 0"));
  CHECK_THROWS_AS(io::tick_label(1.0, kNaN, 1.0), dial::InvalidArgument);
  CHECK_THROWS_AS(io::tick_label(1.0, -0.5, 1.0), dial::InvalidArgument);
  CHECK_THROWS_WITH(io::tick_label(0.0, 1.0, 1.0, true), Catch::Contains("logarithmic tick must be positive"));
}

TEST_CASE("svg_plot maps data to pixels on the documented geometry", "[io]") {
  // One 440 x 300 panel: plot area x in [62, 424], y in [30, 256]; x axis [0, 10], y axis [0, 1].
  const std::vector<io::PlotPanel> panels{line_panel({0.0, 5.0, 10.0}, {0.0, 0.5, 1.0})};
  const std::string svg = io::svg_plot(panels);
  CHECK(svg.find("points=\"62.00,256.00 243.00,143.00 424.00,30.00\"") != std::string::npos);
  CHECK(count(svg, "<polyline") == 1);
  CHECK(svg.find("stroke=\"#1f77b4\"") != std::string::npos);  // the palette's first colour
  CHECK(svg.find(">run<") != std::string::npos);                // legend entry
  CHECK(svg == io::svg_plot(panels));                           // the same bytes every time
  // The legend's row adds 18 pixels to the 300 of the panel.
  CHECK(svg.find("height=\"318.00\"") != std::string::npos);

  SECTION("gaps split the line, and a point between gaps is a dot") {
    const std::vector<io::PlotPanel> p{line_panel({0, 1, 2, 3, 4, 5}, {1, kNaN, 2, kNaN, 3, 4})};
    const std::string s = io::svg_plot(p);
    CHECK(count(s, "<polyline") == 1);
    CHECK(count(s, "<circle") == 2);
  }
  SECTION("a logarithmic axis puts decades at equal steps and skips non-positive values") {
    auto panel = line_panel({0.0, 5.0, 10.0, 12.0}, {1.0, 10.0, 100.0, -1.0});
    panel.log_y = true;
    const std::vector<io::PlotPanel> p{panel};
    const std::string s = io::svg_plot(p);
    // The point at x = 12 is not drawn and does not widen the x axis, [0, 10]; the three positive points lie at
    // the bottom, the middle and the top.
    CHECK(s.find("points=\"62.00,256.00 243.00,143.00 424.00,30.00\"") != std::string::npos);
    CHECK(s.find(">100<") != std::string::npos);
  }
  SECTION("a fixed range clips to the plot area, and reference lines are drawn and labelled") {
    auto panel = line_panel({0.0, 10.0}, {-5.0, 5.0});
    panel.y_min = 0.0;
    panel.y_max = 1.0;
    panel.references.push_back({0.5, "d = 0.5", "#d62728"});
    const std::vector<io::PlotPanel> p{panel};
    const std::string s = io::svg_plot(p);
    CHECK(s.find("clip-path=\"url(#dial-clip-0)\"") != std::string::npos);
    CHECK(s.find("points=\"62.00,1386.00 424.00,-874.00\"") != std::string::npos);
    CHECK(s.find("y1=\"143.00\" x2=\"424.00\" y2=\"143.00\" stroke=\"#d62728\"") != std::string::npos);
    CHECK(s.find(">d = 0.5<") != std::string::npos);
    CHECK(s.find(">d = 0.5<") > s.find("<polyline"));  // the label is drawn over the curves
  }
  SECTION("a subnormal y on a log axis is clipped, with finite coordinates") {
    io::PlotPanel panel = line_panel({0.0, 1.0, 2.0}, {5e-324, 1.0, 1.7e308}, "tiny");
    panel.log_y = true;
    const std::vector<io::PlotPanel> p{panel};
    const std::string s = io::svg_plot(p);
    CHECK(s.find("nan") == std::string::npos);
    CHECK(s.find("inf") == std::string::npos);
    CHECK(s.find(">1e-231<") != std::string::npos);  // every 77th decade of [1e-307, 1e308]
  }
  SECTION("text that XML cannot hold is rejected, naming it") {
    for (const std::string& bad : {std::string("bad\x01title"), std::string("bad\xfftitle"),
                                  std::string("a\xC3"), std::string("\xC0\xAF"), std::string("\xED\xA0\x80"),
                                  std::string("\xEF\xBF\xBE"), std::string("\xEF\xBF\xBF"),  // U+FFFE, U+FFFF
                                  std::string("\xF4\x90\x80\x80")}) {
      auto panel = line_panel({0.0, 1.0}, {0.0, 1.0}, "s");
      panel.x_label = bad;
      const std::vector<io::PlotPanel> p{panel};
      CHECK_THROWS_AS(io::svg_plot(p), dial::InvalidArgument);
    }
    auto panel = line_panel({0.0, 1.0}, {0.0, 1.0}, "s");
    panel.title = std::string("bad\x01title");
    const std::vector<io::PlotPanel> p{panel};
    CHECK_THROWS_WITH(io::svg_plot(p), Contains("text 'bad\\x01title'") && Contains("at byte 3"));
    auto ok = line_panel({0.0, 1.0}, {0.0, 1.0}, "tab\tand \xC3\xA9 \xE6\xBC\xA2 \xF0\x9F\x98\x80");
    const std::vector<io::PlotPanel> q{ok};
    CHECK(io::svg_plot(q).find("\xC3\xA9 \xE6\xBC\xA2 \xF0\x9F\x98\x80") != std::string::npos);
  }
  SECTION("text is escaped") {
    auto panel = line_panel({0.0, 1.0}, {0.0, 1.0}, "a<b & \"c\"");
    panel.title = "x > y";
    const std::vector<io::PlotPanel> p{panel};
    io::PlotOptions options;
    options.title = "R&D";
    const std::string s = io::svg_plot(p, options);
    CHECK(s.find(">a&lt;b &amp; &quot;c&quot;<") != std::string::npos);
    CHECK(s.find(">x &gt; y<") != std::string::npos);
    CHECK(s.find(">R&amp;D<") != std::string::npos);
  }
  SECTION("panels fill rows of `columns`, and a wrapped legend adds rows to every cell") {
    io::PlotPanel many = line_panel({0.0, 1.0}, {0.0, 1.0}, "first run with a long label");
    for (int i = 0; i < 5; ++i) {
      io::PlotSeries s = many.series.front();
      s.label = "another run, number " + std::to_string(i);
      many.series.push_back(s);
    }
    const std::vector<io::PlotPanel> p{many, many, many};
    io::PlotOptions options;
    options.columns = 2;
    const std::string s = io::svg_plot(p, options);
    CHECK(s.find("width=\"880.00\"") != std::string::npos);
    const std::size_t at = s.find("height=\"");
    REQUIRE(at != std::string::npos);
    const double height = std::stod(s.substr(at + 8));
    CHECK(height > 2 * 300.0 + 2 * 2 * 18.0);  // two rows of panels, each with at least two legend rows
    CHECK(count(s, "<polyline") == 18);
    // Series without a colour take the palette in turn.
    CHECK(s.find(std::string("stroke=\"") + io::palette_color(5) + "\"") != std::string::npos);
  }
}

TEST_CASE("svg_plot rejects malformed input, naming the panel and the series", "[io]") {
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{}), Catch::Contains("at least one panel"));
  auto mismatch = line_panel({0.0, 1.0}, {0.0}, "seed 3");
  CHECK_THROWS_AS(io::svg_plot(std::vector<io::PlotPanel>{mismatch}), dial::DimensionError);
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{mismatch}),
                    Catch::Contains("panel 'panel', series 0 ('seed 3') has 2 x values and 1 y values"));
  auto color = line_panel({0.0}, {0.0});
  color.series[0].color = "red";
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{color}), Catch::Contains("colour 'red'"));
  auto empty = line_panel({0.0, 1.0}, {kNaN, kNaN});
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{empty}), Catch::Contains("has no finite point"));
  auto log_negative = line_panel({0.0, 1.0}, {-1.0, -2.0});
  log_negative.log_y = true;
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{log_negative}),
                    Catch::Contains("no finite point with a positive y"));
  auto bad_line = line_panel({0.0, 1.0}, {0.0, 1.0});
  bad_line.references.push_back({kNaN, "budget"});
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{bad_line}),
                    Catch::Contains("reference line 'budget' must be at a finite y, got nan"));
  auto reversed = line_panel({0.0, 1.0}, {0.0, 1.0});
  reversed.y_min = 2.0;
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{reversed}), Catch::Contains("is empty or reversed"));
  io::PlotOptions narrow;
  narrow.panel_width = 100;
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{line_panel({0}, {0})}, narrow),
                    Catch::Contains("panel_width must be at least 160 pixels, got 100"));
  io::PlotOptions no_columns;
  no_columns.columns = 0;
  CHECK_THROWS_AS(io::svg_plot(std::vector<io::PlotPanel>{line_panel({0}, {0})}, no_columns), dial::InvalidArgument);
  // Data near +-1e308 have no finite linear axis: the error names the panel, the span and the series at each end
  // (it was linear_ticks' or nice_step's bare "value must be positive and finite, got inf", or NaN coordinates
  // once the widened y axis overflowed).
  auto huge = line_panel({0.0, 1.0}, {0.0, 1.0}, "small");
  huge.series.push_back(line_panel({0.0, 1.0}, {-1e308, 1e308}, "huge").series[0]);
  CHECK_THROWS_AS(io::svg_plot(std::vector<io::PlotPanel>{huge}), dial::InvalidArgument);
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{huge}),
                    Catch::Contains("panel 'panel': the y values span [-1e+308, 1e+308] (lowest in series 1 ('huge'), "
                                    "highest in series 1 ('huge')), too wide for a finite axis"));
  huge.series[1].y = {0.5, 1.7e308};  // finite width, but the axis widened to round ticks overflows
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{huge}),
                    Catch::Contains("lowest in series 0 ('small'), highest in series 1 ('huge')"));
  huge.series[1].y = {0.0, 1.0};
  huge.series[1].x = {-1e308, 1e308};
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{huge}),
                    Catch::Contains("panel 'panel': the x values span [-1e+308, 1e+308]") &&
                        Catch::Contains("series 1 ('huge')"));
  auto fixed_wide = line_panel({0.0, 1.0}, {0.0, 1.0});
  fixed_wide.y_min = -1e308;
  fixed_wide.y_max = 1e308;
  CHECK_THROWS_WITH(io::svg_plot(std::vector<io::PlotPanel>{fixed_wide}),
                    Catch::Contains("(lowest in y_min, highest in y_max)"));
  CHECK_NOTHROW(io::svg_plot(std::vector<io::PlotPanel>{line_panel({0.0, 1.0}, {0.0, 1e308})}));  // still drawable
  // A reference line alone is enough to draw.
  io::PlotPanel lines_only;
  lines_only.references.push_back({5.0, "d"});
  CHECK_NOTHROW(io::svg_plot(std::vector<io::PlotPanel>{lines_only}));
  CHECK_THROWS_AS(io::write_svg_plot("/nonexistent-dial-folder/x.svg", std::vector<io::PlotPanel>{lines_only}),
                  dial::IoError);
}

TEST_CASE("svg_plot writes a document that an XML parser reads back", "[io]") {
  auto a = line_panel({0, 1, 2, 3}, {3, kNaN, 1, 0.5}, "seed <1>");
  a.references.push_back({1.0, "d & e"});
  auto b = line_panel({0, 1, 2}, {0.01, 1.0, 100.0});
  b.log_y = true;
  TempPath file(".svg");
  io::PlotOptions options;
  options.title = "curves";
  io::write_svg_plot(file, std::vector<io::PlotPanel>{a, b}, options);
  {  // the file holds exactly the document svg_plot returns
    std::ifstream in(file.str(), std::ios::binary);
    const std::string written{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    CHECK(written == io::svg_plot(std::vector<io::PlotPanel>{a, b}, options));
    CHECK(written.size() > 1000);
  }
#ifndef DIAL_TEST_PYTHON
  WARN("python3 not found at configure time: the independent XML parse is skipped");
#else
  TempPath script(".py");
  {
    std::ofstream out(script.str());
    out << "import sys, xml.dom.minidom as m\n"
           "d = m.parse(sys.argv[1])\n"
           "assert d.documentElement.tagName == 'svg', d.documentElement.tagName\n"
           "assert len(d.getElementsByTagName('polyline')) == 2\n"
           "assert len(d.getElementsByTagName('circle')) == 1\n"
           "texts = [t.firstChild.data for t in d.getElementsByTagName('text') if t.firstChild]\n"
           "assert 'seed <1>' in texts and 'd & e' in texts and 'curves' in texts, texts\n";
  }
  const std::string command = std::string(DIAL_TEST_PYTHON) + " " + script.str() + " " + file.str();
  CHECK(std::system(command.c_str()) == 0);
#endif
}

TEST_CASE("the docs/io.md example draws a curve.csv column with its budget", "[io]") {
  TempPath csv(".csv"), svg_file(".svg");
  dial::io::write_csv(csv, {{"environment_steps", "cost_return"}, (dial::Matrix(3, 2) << 8000, 40, 16000, kNaN,
                                                                    24000, 3).finished()});
  // The snippet of docs/io.md, "Learning-curve figures", with the file names replaced.
  const auto curve = dial::io::read_csv(csv);
  dial::io::PlotPanel cr;
  cr.title = "training CR per episode";
  cr.x_label = "environment steps";
  const auto x = curve.column("environment_steps"), y = curve.column("cost_return");
  cr.series.push_back({"seed 1", {x.begin(), x.end()}, {y.begin(), y.end()}});
  cr.references.push_back({5.0, "d = 5"});
  dial::io::write_svg_plot(svg_file, std::vector{cr});

  std::ifstream in(svg_file.str());
  const std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  CHECK(count(s, "<circle") == 2);  // the nan epoch leaves two single points
  CHECK(s.find(">d = 5<") != std::string::npos);
  CHECK(s.find(">10k<") != std::string::npos);  // x axis [5k, 25k] in steps of 5k
}
