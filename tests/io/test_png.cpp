// Tests of the PNG map writer: colormap anchors, orientation, overlays, and a decode of the written file.
// Reference: matplotlib viridis samples (hex values in png.hpp); stb_image decodes the file independently.
#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <limits>
#include <span>
#include <vector>

#include "dial/io/png.hpp"
#include "temp_path.hpp"

#if defined(DIAL_STB_LINKED) && DIAL_STB_LINKED
#include <stb_image.h>
#else
#define STB_IMAGE_STATIC
#define STB_IMAGE_IMPLEMENTATION
#include <stb_image.h>
#endif

using Catch::Matchers::Contains;
using dial::Index;
using dial::io::Rgb;
namespace io = dial::io;

TEST_CASE("viridis passes through its anchors and interpolates linearly between them", "[io]") {
  CHECK(io::viridis(0.0) == Rgb{0x44, 0x01, 0x54});
  CHECK(io::viridis(0.5) == Rgb{0x21, 0x91, 0x8c});
  CHECK(io::viridis(1.0) == Rgb{0xfd, 0xe7, 0x25});
  CHECK(io::viridis(0.125) == Rgb{0x47, 0x2d, 0x7b});
  // Half way between the first two anchors: (0x44 + 0x47) / 2 = 69.5 -> 70, (1 + 45) / 2 = 23, (84 + 123) / 2 -> 104.
  CHECK(io::viridis(1.0 / 16.0) == Rgb{70, 23, 104});
  CHECK(io::viridis(-3.0) == io::viridis(0.0));
  CHECK(io::viridis(7.0) == io::viridis(1.0));
  CHECK_THROWS_AS(io::viridis(NAN), dial::InvalidArgument);
  // Lightness (Rec. 709 luma) increases monotonically along the map.
  double previous = -1.0;
  for (int k = 0; k <= 64; ++k) {
    const Rgb c = io::viridis(k / 64.0);
    const double luma = 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b;
    CHECK(luma > previous);
    previous = luma;
  }
}

TEST_CASE("render_map puts x to the right and y upwards, one scale x scale block per cell", "[io]") {
  dial::Matrix values(3, 2);  // x cells 0..2, y cells 0..1
  values << 0.0, 1.0,  //
      2.0, 3.0,        //
      4.0, 8.0;
  io::PngOptions options;
  options.scale = 4;
  const auto image = io::render_map(values, options);
  REQUIRE(image.width == 12);
  REQUIRE(image.height == 8);
  // Cell (0, 0) (lowest value) is the bottom-left block; cell (2, 1) (highest) the top-right block.
  CHECK(image.at(0, 7) == io::viridis(0.0));
  CHECK(image.at(3, 4) == io::viridis(0.0));
  CHECK(image.at(11, 0) == io::viridis(1.0));
  CHECK(image.at(4, 0) == io::viridis(3.0 / 8.0));   // cell (1, 1)
  CHECK(image.at(4, 4) == io::viridis(2.0 / 8.0));   // cell (1, 0)
  CHECK(image.at(0, 3) == io::viridis(1.0 / 8.0));   // cell (0, 1)
  // A given range saturates values outside it.
  options.low = 1.0;
  options.high = 3.0;
  const auto ranged = io::render_map(values, options);
  CHECK(ranged.at(0, 7) == io::viridis(0.0));
  CHECK(ranged.at(4, 4) == io::viridis(0.5));
  CHECK(ranged.at(11, 0) == io::viridis(1.0));
  // A flat map is drawn at the bottom of the colormap.
  const auto flat = io::render_map(dial::Matrix::Constant(2, 2, 5.0), options = io::PngOptions{});
  CHECK(flat.at(0, 0) == io::viridis(0.0));
  // A range wider than the largest double (hi - lo = inf): still the colormap's ends and middle, no NaN.
  dial::Matrix wide(3, 1);
  wide << -1e308, 0.0, 1e308;
  options = io::PngOptions{};
  options.scale = 1;
  const auto extreme = io::render_map(wide, options);
  CHECK(extreme.at(0, 0) == io::viridis(0.0));
  CHECK(extreme.at(1, 0) == io::viridis(0.5));
  CHECK(extreme.at(2, 0) == io::viridis(1.0));
  options.low = -1.7e308;
  options.high = 1.7e308;
  CHECK(io::render_map(wide, options).at(1, 0) == io::viridis(0.5));
}

TEST_CASE("overlays fill cells and outline a region", "[io]") {
  const dial::Matrix values = dial::Matrix::Zero(4, 4);
  const dial::PrimaryDimensions axes{dial::PrimaryDimension{0, 0.0, 4.0, 4, "x"},
                                     dial::PrimaryDimension{1, 0.0, 4.0, 4, "y"}};
  io::CellOverlay outline;
  outline.mask = io::cell_mask(axes, [](double x, double y) { return x > 1.0 && x < 3.0 && y > 1.0 && y < 3.0; });
  REQUIRE(outline.mask.cast<int>().sum() == 4);  // cells (1..2, 1..2)
  outline.thickness = 2;
  io::CellOverlay fill;
  fill.mask = dial::MatrixOf<std::uint8_t>::Zero(4, 4);
  fill.mask(0, 3) = 1;  // top-left cell
  fill.style = io::CellOverlay::Style::fill;
  fill.color = Rgb{255, 255, 255};
  fill.opacity = 0.5;
  io::PngOptions options;
  options.scale = 8;
  const std::vector<io::CellOverlay> overlays{outline, fill};
  const auto image = io::render_map(values, options, overlays);
  const Rgb base = io::viridis(0.0), red{255, 0, 0};
  // The region spans pixels x, y in [8, 24): its border of width 2 is red, its inside and the outside are not.
  CHECK(image.at(8, 12) == red);
  CHECK(image.at(9, 12) == red);
  CHECK(image.at(10, 12) == base);
  CHECK(image.at(23, 20) == red);
  CHECK(image.at(16, 8) == red);
  CHECK(image.at(16, 23) == red);
  CHECK(image.at(15, 15) == base);  // no border between two marked cells
  CHECK(image.at(16, 16) == base);
  CHECK(image.at(7, 12) == base);
  CHECK(image.at(24, 12) == base);
  // Half-blended white over the top-left cell.
  CHECK(image.at(0, 0) == Rgb{static_cast<std::uint8_t>(std::lround(0.5 * 0x44 + 127.5)),
                              static_cast<std::uint8_t>(std::lround(0.5 * 0x01 + 127.5)),
                              static_cast<std::uint8_t>(std::lround(0.5 * 0x54 + 127.5))});
  CHECK(image.at(8, 0) == base);

  // A marked cell at the edge of the grid is outlined along the edge too: outside the grid counts as unmarked.
  io::CellOverlay corner;
  corner.mask = dial::MatrixOf<std::uint8_t>::Zero(2, 2);
  corner.mask(0, 0) = 1;  // the bottom-left cell: pixels x in [0, 4), y in [4, 8) at scale 4
  corner.thickness = 1;
  io::PngOptions four;
  four.scale = 4;
  const auto edged = io::render_map(dial::Matrix::Zero(2, 2), four, std::vector<io::CellOverlay>{corner});
  CHECK(edged.at(0, 5) == red);  // the grid's left edge
  CHECK(edged.at(2, 7) == red);  // the grid's bottom edge
  CHECK(edged.at(3, 5) == red);  // the border with the cell to its right
  CHECK(edged.at(2, 4) == red);  // the border with the cell above
  CHECK(edged.at(1, 5) == base);
  CHECK(edged.at(4, 5) == base);

  io::CellOverlay wrong;
  wrong.mask = dial::MatrixOf<std::uint8_t>::Zero(3, 4);
  const std::vector<io::CellOverlay> bad{wrong};
  CHECK_THROWS_AS(io::render_map(values, options, bad), dial::DimensionError);
}

TEST_CASE("write_png writes a file that decodes to the rendered pixels", "[io]") {
  dial_test::TempPath file(".png");
  dial::metrics::GridMap map;
  map.axes = {dial::PrimaryDimension{0, -1.2, 0.6, 24, "position"},
              dial::PrimaryDimension{1, -0.07, 0.07, 22, "velocity"}};
  map.values.resize(24, 22);
  for (Index i = 0; i < 24; ++i) {
    for (Index j = 0; j < 22; ++j) map.values(i, j) = std::sin(0.3 * static_cast<double>(i)) * static_cast<double>(j);
  }
  io::PngOptions options;
  options.scale = 3;
  io::write_png(file, map, options);
  const auto expected = io::render_map(map.values, options);
  int width = 0, height = 0, channels = 0;
  unsigned char* decoded = stbi_load(file.str().c_str(), &width, &height, &channels, 3);
  REQUIRE(decoded != nullptr);
  CHECK(width == 72);
  CHECK(height == 66);
  CHECK(channels == 3);
  bool identical = true;
  for (std::size_t k = 0; k < expected.pixels.size(); ++k) identical = identical && decoded[k] == expected.pixels[k];
  stbi_image_free(decoded);
  CHECK(identical);
}

TEST_CASE("render_map and write_png reject bad input naming it", "[io]") {
  dial::Matrix values = dial::Matrix::Zero(2, 3);
  values(1, 2) = NAN;
  CHECK_THROWS_WITH(io::render_map(values), Contains("cell (1, 2)") && Contains("nan"));
  CHECK_THROWS_AS(io::render_map(dial::Matrix(0, 3)), dial::InvalidArgument);
  io::PngOptions options;
  options.scale = 0;
  CHECK_THROWS_WITH(io::render_map(dial::Matrix::Zero(2, 2), options), Contains("scale") && Contains("0"));
  options = io::PngOptions{};
  options.low = 2.0;
  options.high = 1.0;
  CHECK_THROWS_WITH(io::render_map(dial::Matrix::Zero(2, 2), options), Contains("low must not exceed high"));
  CHECK_THROWS_AS(io::write_png("/nonexistent-dir-dial/map.png", dial::Matrix::Zero(2, 2)), dial::IoError);
}

TEST_CASE("hstack puts panels side by side with a gap, top-aligned on the background", "[io]") {
  io::Image a, b;
  a.width = 2;
  a.height = 3;
  a.pixels.assign(2 * 3 * 3, 10);
  b.width = 1;
  b.height = 2;
  b.pixels.assign(1 * 2 * 3, 20);
  const std::vector<io::Image> panels{a, b};
  const auto out = io::hstack(panels, 4, Rgb{1, 2, 3});
  CHECK(out.width == 2 + 4 + 1);
  CHECK(out.height == 3);
  for (int y = 0; y < 3; ++y) {
    CHECK(out.at(0, y) == Rgb{10, 10, 10});
    CHECK(out.at(1, y) == Rgb{10, 10, 10});
    for (int x = 2; x < 6; ++x) CHECK(out.at(x, y) == Rgb{1, 2, 3});
  }
  CHECK(out.at(6, 0) == Rgb{20, 20, 20});
  CHECK(out.at(6, 1) == Rgb{20, 20, 20});
  CHECK(out.at(6, 2) == Rgb{1, 2, 3});  // below the lower panel
  CHECK_THROWS_AS(io::hstack(std::span<const io::Image>{}, 1), dial::InvalidArgument);
  CHECK_THROWS_WITH(io::hstack(panels, -1), Contains("gap"));
  // A gap near INT_MAX overflowed the int sum (undefined behaviour, then a negative width passed the check).
  CHECK_THROWS_WITH(io::hstack(panels, std::numeric_limits<int>::max() - 5), Contains("is too large"));
  std::vector<io::Image> broken{a};
  broken[0].pixels.pop_back();
  CHECK_THROWS_WITH(io::hstack(broken, 0), Contains("panel 0"));
}
