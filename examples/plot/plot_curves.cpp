// dial-plot-curves: learning curves of several runs (the programs' curve.csv files) as one SVG figure, one panel
// per --panel, one line per --curve, with reference lines for budgets and targets.
// Reference: dial/io/svg_plot.hpp; docs/io.md ("Learning-curve figures").
#include <dial/io/csv.hpp>
#include <dial/io/svg_plot.hpp>

#include "../make_directories.hpp"
#include "../parse_number.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace {

constexpr const char* kUsage =
    "usage: dial-plot-curves --out FILE.svg --curve LABEL=FILE.csv [--curve ...] --panel SPEC [--panel ...]\n"
    "                        [--x COLUMN] [--x-label TEXT] [--title TEXT] [--columns N] [--width PX] [--height PX]\n"
    "\n"
    "  --curve LABEL=FILE  a CSV file with a header (e.g. a run's il/curve.csv); one line per file and panel\n"
    "  --panel SPEC        fields separated by '|':\n"
    "                        y=COLUMN[,COLUMN...]  (required) the columns drawn: the first solid, then dashed, dotted\n"
    "                        title=TEXT, ylabel=TEXT, log (decades), ymin=V, ymax=V,\n"
    "                        hline=V[:LABEL] (repeatable) a horizontal reference line\n"
    "  --x COLUMN          the x column of every panel (default environment_steps)\n"
    "  --x-label TEXT      (default: the x column)\n"
    "  --columns N         panels per row (default 2); --width / --height: pixels per panel (440 / 300)\n"
    "\n"
    "example: dial-plot-curves --out tl.svg --curve 'seed 1=s1/tl/curve.csv' --curve 'seed 2=s2/tl/curve.csv' \\\n"
    "           --panel 'y=cost_return|title=training CR|hline=5:d = 5' --panel 'y=learned_cost,expert_cost'\n";

struct Curve {
  std::string label;
  std::string path;
  dial::io::CsvTable table;
};

struct PanelSpec {
  std::vector<std::string> columns;
  dial::io::PlotPanel panel;
  bool has_y_label = false;
};

std::vector<std::string> split(std::string_view text, char separator) {
  std::vector<std::string> parts;
  std::size_t start = 0;
  while (true) {
    const std::size_t end = text.find(separator, start);
    parts.emplace_back(text.substr(start, end == std::string_view::npos ? std::string_view::npos : end - start));
    if (end == std::string_view::npos) return parts;
    start = end + 1;
  }
}

PanelSpec parse_panel(const std::string& spec) {
  PanelSpec out;
  for (const std::string& field : split(spec, '|')) {
    if (field.empty()) continue;
    const std::size_t eq = field.find('=');
    const std::string key = field.substr(0, eq);
    const std::string value = eq == std::string::npos ? std::string() : field.substr(eq + 1);
    auto need_value = [&] {
      dial::require(eq != std::string::npos && !value.empty(), "--panel '", spec, "': ", key, " needs a value");
    };
    if (key == "y") {
      need_value();
      out.columns = split(value, ',');
      for (const auto& c : out.columns) {
        dial::require(!c.empty(), "--panel '", spec, "': an empty column name in y=", value);
      }
    } else if (key == "title") {
      out.panel.title = value;
    } else if (key == "ylabel") {
      out.panel.y_label = value;
      out.has_y_label = true;
    } else if (key == "log") {
      dial::require(eq == std::string::npos, "--panel '", spec, "': log takes no value");
      out.panel.log_y = true;
    } else if (key == "ymin" || key == "ymax") {
      need_value();
      const double bound = dial_examples::parse_number<double>(key, value);
      // PlotPanel takes a NaN bound as "from the data": nan (or inf) must not pass as a silent "automatic".
      dial::require(std::isfinite(bound), "--panel '", spec, "': ", key, " must be a finite number, got '", value,
                    "'");
      (key == "ymin" ? out.panel.y_min : out.panel.y_max) = bound;
    } else if (key == "hline") {
      need_value();
      const std::size_t colon = value.find(':');
      dial::io::ReferenceLine line;
      line.y = dial_examples::parse_number<double>("hline", value.substr(0, colon));
      dial::require(std::isfinite(line.y), "--panel '", spec, "': hline must be a finite number, got '",
                    value.substr(0, colon), "'");
      if (colon != std::string::npos) line.label = value.substr(colon + 1);
      out.panel.references.push_back(std::move(line));
    } else {
      throw dial::InvalidArgument(dial::message("--panel '", spec, "': unknown field '", key,
                                                "' (y, title, ylabel, log, ymin, ymax, hline)"));
    }
  }
  dial::require(!out.columns.empty(), "--panel '", spec, "' needs y=COLUMN");
  return out;
}

/// The column `name` of `curve`, or an InvalidArgument naming the file and its columns.
std::vector<double> column(const Curve& curve, const std::string& name) {
  try {
    const auto v = curve.table.column(name);
    return std::vector<double>(v.data(), v.data() + v.size());
  } catch (const dial::InvalidArgument& e) {
    throw dial::InvalidArgument(dial::message("--curve '", curve.label, "' (", curve.path, "): ", e.what()));
  }
}

}  // namespace

int main(int argc, char** argv) try {
  std::string out, x_column = "environment_steps", x_label;
  dial::io::PlotOptions options;
  std::vector<Curve> curves;
  std::vector<PanelSpec> specs;
  dial_examples::FlagReader flags(argc, argv, {"--curve", "--panel"});
  while (flags.next()) {
    if (flags.flag() == "--help" || flags.flag() == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (flags.is("--out")) {
      out = flags.value();
      dial_examples::require_folder_of("--out", out);  // before any CSV is read
    } else if (flags.is("--curve")) {
      const std::string value = flags.value();
      const std::size_t eq = value.find('=');
      dial::require(eq != std::string::npos && eq > 0 && eq + 1 < value.size(), "--curve '", value,
                    "' must be LABEL=FILE");
      Curve curve{value.substr(0, eq), value.substr(eq + 1), {}};
      for (const Curve& c : curves) dial::require(c.label != curve.label, "--curve label '", curve.label, "' twice");
      curves.push_back(std::move(curve));
    } else if (flags.is("--panel")) {
      specs.push_back(parse_panel(flags.value()));
    } else if (flags.is("--x")) {
      x_column = flags.value();
    } else if (flags.is("--x-label")) {
      x_label = flags.value();
    } else if (flags.is("--title")) {
      options.title = flags.value();
    } else if (flags.is("--columns")) {  // the limits of write_svg_plot (svg_plot.hpp), checked before any CSV is read
      options.columns = flags.number<int>();
      dial::require(options.columns >= 1, "--columns must be at least 1, got ", options.columns);
    } else if (flags.is("--width")) {
      options.panel_width = flags.number<int>();
      dial::require(options.panel_width >= dial::io::PlotOptions::kMinPanelWidth, "--width must be at least ",
                    dial::io::PlotOptions::kMinPanelWidth, " pixels, got ", options.panel_width);
    } else if (flags.is("--height")) {
      options.panel_height = flags.number<int>();
      dial::require(options.panel_height >= dial::io::PlotOptions::kMinPanelHeight, "--height must be at least ",
                    dial::io::PlotOptions::kMinPanelHeight, " pixels, got ", options.panel_height);
    } else {
      flags.unknown();
    }
  }
  dial::require(!out.empty(), "--out FILE.svg is needed (see --help)");
  dial::require(!curves.empty(), "at least one --curve LABEL=FILE is needed (see --help)");
  dial::require(!specs.empty(), "at least one --panel SPEC is needed (see --help)");
  for (Curve& curve : curves) curve.table = dial::io::read_csv(curve.path);

  constexpr dial::io::LineStyle kStyles[] = {dial::io::LineStyle::solid, dial::io::LineStyle::dashed,
                                             dial::io::LineStyle::dotted};
  constexpr const char* kStyleNames[] = {"solid", "dashed", "dotted"};
  std::vector<dial::io::PlotPanel> panels;
  for (PanelSpec& spec : specs) {
    dial::io::PlotPanel panel = std::move(spec.panel);
    panel.x_label = x_label.empty() ? x_column : x_label;
    if (!spec.has_y_label) {
      for (std::size_t c = 0; c < spec.columns.size(); ++c) {
        if (c > 0) panel.y_label += ", ";
        panel.y_label += spec.columns[c];
        if (spec.columns.size() > 1) panel.y_label += std::string(" (") + kStyleNames[c % 3] + ")";
      }
    }
    for (std::size_t f = 0; f < curves.size(); ++f) {
      const std::vector<double> x = column(curves[f], x_column);
      for (std::size_t c = 0; c < spec.columns.size(); ++c) {
        dial::io::PlotSeries series;
        series.label = c == 0 ? curves[f].label : std::string();  // one legend entry per file
        series.x = x;
        series.y = column(curves[f], spec.columns[c]);
        series.color = dial::io::palette_color(f);
        series.style = kStyles[c % 3];
        panel.series.push_back(std::move(series));
      }
    }
    // write_svg_plot would refuse the panel too, but by its index: name the columns and the files here.
    const bool drawable =
        !panel.references.empty() ||
        std::any_of(panel.series.begin(), panel.series.end(), [&](const dial::io::PlotSeries& series) {
          for (std::size_t i = 0; i < series.x.size(); ++i) {
            if (dial::io::detail::usable(series.x[i], series.y[i], panel.log_y)) return true;  // write_svg_plot's rule
          }
          return false;
        });
    if (!drawable) {
      std::string columns, files;
      for (const std::string& c : spec.columns) columns += (columns.empty() ? "" : ",") + c;
      for (const Curve& c : curves) files += (files.empty() ? "" : ", ") + c.path;
      throw dial::InvalidArgument(dial::message("the --panel of y=", columns, ": no finite point",
                                                panel.log_y ? " with a positive y" : "", " against '", x_column,
                                                "' in ", files, ", and no hline to draw"));
    }
    panels.push_back(std::move(panel));
  }
  dial::io::write_svg_plot(out, panels, options);
  std::printf("wrote %s (%zu panels, %zu curves)\n", out.c_str(), panels.size(), curves.size());
  return 0;
} catch (const std::exception& e) {
  std::fprintf(stderr, "dial-plot-curves: %s\n", e.what());
  return 2;
}
