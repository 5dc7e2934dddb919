// CSV files of named numeric columns (learning curves, metric maps): a row writer, a table reader, and map export.
// Reference: RFC 4180 (quoting of header fields); doubles in shortest round-trip form (io/number_format.hpp).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/io/number_format.hpp"
#include "dial/metrics/maps.hpp"
#include "dial/metrics/statistics.hpp"

namespace dial::io {

namespace detail {

/// Appends `field`, quoted (with doubled quotes) when it contains a comma, quote, line break or edge space.
inline void append_csv_field(std::string& out, std::string_view field) {
  const bool quote = field.find_first_of(",\"\r\n") != std::string_view::npos ||
                     (!field.empty() && (field.front() == ' ' || field.back() == ' '));
  if (!quote) {
    out += field;
    return;
  }
  out += '"';
  for (char c : field) {
    if (c == '"') out += '"';
    out += c;
  }
  out += '"';
}

inline void validate_columns(const std::vector<std::string>& columns, std::string_view where) {
  require(!columns.empty(), where, ": at least one column is needed");
  for (std::size_t i = 0; i < columns.size(); ++i) {
    require(!columns[i].empty(), where, ": column ", i, " has an empty name");
    // read_csv reads one record per line, so a quoted line break could not be read back.
    require(columns[i].find_first_of("\r\n") == std::string::npos, where, ": column ", i, " name '", columns[i],
            "' contains a line break");
    for (std::size_t j = 0; j < i; ++j) {
      require(columns[i] != columns[j], where, ": column name '", columns[i], "' appears twice");
    }
  }
}

}  // namespace detail

/// Writes a CSV file row by row: a header of column names, then one line of numbers per write_row().
/// Numbers are written in shortest round-trip form (read_csv gives back the same doubles bit for bit); NaN and
/// infinities are written "nan", "inf", "-inf", which pandas and numpy read. By default every row is flushed, so
/// a learning curve can be watched while training runs. After construction, writing a row does not allocate.
class CsvWriter {
 public:
  /// Creates (truncates) `path` and writes the header. Throws InvalidArgument for no, empty or duplicate
  /// column names or a name with a line break (CR or LF), IoError when the file cannot be created.
  CsvWriter(std::string path, std::vector<std::string> columns, bool flush_every_row = true)
      : path_(std::move(path)), columns_(std::move(columns)), flush_(flush_every_row) {
    detail::validate_columns(columns_, "CsvWriter");
    stream_.open(path_, std::ios::out | std::ios::trunc | std::ios::binary);
    if (!stream_) throw IoError(message("CsvWriter: cannot create '", path_, "'"));
    line_.reserve(columns_.size() * 26 + 2);
    for (std::size_t i = 0; i < columns_.size(); ++i) {
      if (i > 0) line_ += ',';
      detail::append_csv_field(line_, columns_[i]);
    }
    line_ += '\n';
    emit();
  }

  CsvWriter(CsvWriter&&) noexcept = default;
  CsvWriter& operator=(CsvWriter&&) noexcept = default;
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;
  ~CsvWriter() = default;  // the stream closes itself; call close() to learn about a failed final write

  [[nodiscard]] const std::string& path() const noexcept { return path_; }
  [[nodiscard]] const std::vector<std::string>& columns() const noexcept { return columns_; }
  [[nodiscard]] Index rows() const noexcept { return rows_; }

  /// Writes one row: one value per column. Throws DimensionError for a wrong count, IoError when writing fails.
  void write_row(std::span<const double> values) {
    require(stream_.is_open(), "CsvWriter: '", path_, "' is already closed");
    if (values.size() != columns_.size()) {
      throw DimensionError(message("CsvWriter '", path_, "': row has ", values.size(), " values, expected ",
                                   columns_.size(), " (one per column)"));
    }
    line_.clear();
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (i > 0) line_ += ',';
      append_number(line_, values[i]);
    }
    line_ += '\n';
    emit();
    ++rows_;
  }
  void write_row(std::initializer_list<double> values) { write_row(std::span<const double>(values.begin(), values.size())); }
  template <class Derived>
  void write_row(const Eigen::DenseBase<Derived>& values) {
    require<DimensionError>(values.rows() == 1 || values.cols() == 1, "CsvWriter: a row must be a vector, got ",
                            values.rows(), "x", values.cols());
    const auto& v = values.derived();
    scratch_.resize(static_cast<std::size_t>(v.size()));  // allocates only the first time
    for (Index i = 0; i < v.size(); ++i) scratch_[static_cast<std::size_t>(i)] = static_cast<double>(v(i));
    write_row(std::span<const double>(scratch_));
  }

  void flush() {
    stream_.flush();
    if (!stream_) throw IoError(message("CsvWriter: writing '", path_, "' failed"));
  }

  /// Flushes and closes the file; throws IoError when the data could not be written.
  void close() {
    if (!stream_.is_open()) return;
    stream_.close();
    if (!stream_) throw IoError(message("CsvWriter: closing '", path_, "' failed"));
  }

 private:
  void emit() {
    stream_.write(line_.data(), static_cast<std::streamsize>(line_.size()));
    if (flush_) stream_.flush();
    if (!stream_) throw IoError(message("CsvWriter: writing '", path_, "' failed"));
  }

  std::string path_;
  std::vector<std::string> columns_;
  bool flush_ = true;
  std::ofstream stream_;
  std::string line_;
  std::vector<double> scratch_;
  Index rows_ = 0;
};

/// A table of named numeric columns: values(r, c) is row r of column columns[c].
struct CsvTable {
  std::vector<std::string> columns;
  Matrix values;

  [[nodiscard]] Index rows() const noexcept { return values.rows(); }

  /// Position of the column `name`; throws InvalidArgument listing the columns when it is absent.
  [[nodiscard]] Index column_index(std::string_view name) const {
    for (std::size_t i = 0; i < columns.size(); ++i) {
      if (columns[i] == name) return static_cast<Index>(i);
    }
    std::string known;
    for (const auto& c : columns) known += (known.empty() ? "" : ", ") + c;
    throw InvalidArgument(message("CsvTable: no column '", name, "' (columns: ", known, ")"));
  }

  /// A copy of the column `name`.
  [[nodiscard]] Vector column(std::string_view name) const { return values.col(column_index(name)); }
};

/// Writes a whole table (header, then one line per row). Throws InvalidArgument for bad column names,
/// DimensionError when values has a different number of columns, IoError when writing fails.
inline void write_csv(const std::string& path, const CsvTable& table) {
  detail::validate_columns(table.columns, "write_csv");
  if (table.values.cols() != static_cast<Index>(table.columns.size())) {
    throw DimensionError(message("write_csv '", path, "': ", table.values.cols(), " value columns for ",
                                 table.columns.size(), " names"));
  }
  CsvWriter writer(path, table.columns, false);
  for (Index r = 0; r < table.values.rows(); ++r) writer.write_row(table.values.row(r));
  writer.close();
}

namespace detail {

/// Splits one CSV record (no line break inside) into fields; handles RFC 4180 quotes. Returns false on an
/// unterminated quote or text after a closing quote.
inline bool split_csv_record(std::string_view line, std::vector<std::string>& fields) {
  fields.clear();
  std::string field;
  std::size_t i = 0;
  while (true) {
    field.clear();
    if (i < line.size() && line[i] == '"') {
      ++i;
      bool closed = false;
      while (i < line.size()) {
        if (line[i] == '"') {
          if (i + 1 < line.size() && line[i + 1] == '"') {
            field += '"';
            i += 2;
            continue;
          }
          closed = true;
          ++i;
          break;
        }
        field += line[i++];
      }
      if (!closed) return false;
      if (i < line.size() && line[i] != ',') return false;
    } else {
      const std::size_t end = std::min(line.find(',', i), line.size());
      field.assign(line.substr(i, end - i));
      i = end;
    }
    fields.push_back(field);
    if (i >= line.size()) return true;
    ++i;  // the comma
    if (i == line.size()) {  // a trailing comma: one more, empty field
      fields.emplace_back();
      return true;
    }
  }
}

inline std::string_view trim_spaces(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

}  // namespace detail

/// Reads a CSV file written by CsvWriter / write_csv (or any CSV with a header line of names and numeric
/// fields: "nan", "inf", exponents, an optional '+', CRLF line ends and a UTF-8 byte-order mark are accepted).
/// Throws IoError naming the file, the line and the column for a missing or empty file, an empty or
/// duplicate column name, a row with the wrong number of fields, an unterminated quote, a carriage return
/// that is not part of a CRLF line end, or a field that is not a number.
[[nodiscard]] inline CsvTable read_csv(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw IoError(message("read_csv: '", path, "' is a directory"));
  std::ifstream in(path, std::ios::in | std::ios::binary);
  if (!in) throw IoError(message("read_csv: cannot open '", path, "'"));
  std::string text;
  try {
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  } catch (const std::exception& error) {  // libstdc++ reports some read errors by throwing from underflow()
    throw IoError(message("read_csv: reading '", path, "' failed: ", error.what()));
  }
  if (in.bad()) throw IoError(message("read_csv: reading '", path, "' failed"));
  std::string_view rest(text);
  if (rest.substr(0, 3) == "\xEF\xBB\xBF") rest.remove_prefix(3);
  if (detail::trim_spaces(rest).empty()) throw IoError(message("read_csv: '", path, "' is empty (no header line)"));

  auto next_line = [&rest](std::string_view& line) {
    if (rest.empty()) return false;
    const std::size_t end = rest.find('\n');
    line = rest.substr(0, end);
    rest = end == std::string_view::npos ? std::string_view{} : rest.substr(end + 1);
    if (end != std::string_view::npos && !line.empty() && line.back() == '\r') line.remove_suffix(1);
    return true;
  };
  // A CR that does not end a CRLF pair (old Mac line ends, a stray byte) is neither a line end nor data.
  auto require_no_cr = [&path](std::string_view line, std::size_t number) {
    const std::size_t at = line.find('\r');
    if (at != std::string_view::npos) {
      throw IoError(message("read_csv: '", path, "' line ", number, " column ", at + 1,
                            ": carriage return without a line feed (CR-only line ends are not supported)"));
    }
  };

  CsvTable table;
  std::string_view line;
  next_line(line);
  require_no_cr(line, 1);
  std::vector<std::string> fields;
  if (!detail::split_csv_record(line, fields)) {
    throw IoError(message("read_csv: '", path, "' line 1: unterminated quote in the header"));
  }
  for (std::size_t c = 0; c < fields.size(); ++c) {
    if (fields[c].empty()) throw IoError(message("read_csv: '", path, "' line 1: column ", c, " has an empty name"));
    for (std::size_t d = 0; d < c; ++d) {
      if (fields[c] == fields[d]) {
        throw IoError(message("read_csv: '", path, "' line 1: column name '", fields[c], "' appears twice"));
      }
    }
  }
  table.columns = fields;
  const std::size_t width = fields.size();

  std::vector<double> values;
  std::size_t line_number = 1;
  std::size_t blank_line = 0;  // a blank line is allowed only at the very end
  while (next_line(line)) {
    ++line_number;
    require_no_cr(line, line_number);
    if (detail::trim_spaces(line).empty()) {
      if (blank_line == 0) blank_line = line_number;
      continue;
    }
    if (blank_line != 0) {
      throw IoError(message("read_csv: '", path, "' line ", blank_line, ": blank line inside the data"));
    }
    if (!detail::split_csv_record(line, fields)) {
      throw IoError(message("read_csv: '", path, "' line ", line_number, ": malformed quoted field"));
    }
    if (fields.size() != width) {
      throw IoError(message("read_csv: '", path, "' line ", line_number, ": ", fields.size(), " fields, expected ",
                            width, " (one per column)"));
    }
    for (std::size_t c = 0; c < width; ++c) {
      double v = 0.0;
      if (!parse_number(detail::trim_spaces(fields[c]), v)) {
        throw IoError(message("read_csv: '", path, "' line ", line_number, ", column '", table.columns[c],
                              "': cannot read '", fields[c], "' as a number"));
      }
      values.push_back(v);
    }
  }
  const auto rows = static_cast<Index>(values.size() / width);
  table.values = Eigen::Map<const Matrix>(values.data(), rows, static_cast<Index>(width));
  return table;
}

/// Writes a map in long form, one line per cell: i, j, the two cell centres (columns named after the axes,
/// or "x" and "y" when the axes have no or equal names) and the value column `value_name`.
inline void write_map_csv(const std::string& path, const metrics::GridMap& map, const std::string& value_name = "value") {
  std::string x_name = map.axes[0].name, y_name = map.axes[1].name;
  if (x_name.empty() || y_name.empty() || x_name == y_name) {
    x_name = "x";
    y_name = "y";
  }
  std::vector<std::string> columns{"i", "j", x_name, y_name, value_name};
  for (const auto& name : {x_name, y_name, value_name}) {
    require(name != "i" && name != "j", "write_map_csv: column name '", name, "' collides with the index columns");
  }
  CsvWriter writer(path, columns, false);
  for (Index i = 0; i < map.x_bins(); ++i) {
    for (Index j = 0; j < map.y_bins(); ++j) {
      writer.write_row({static_cast<double>(i), static_cast<double>(j), map.x_center(i), map.y_center(j),
                        map.values(i, j)});
    }
  }
  writer.close();
}

/// Writes one line per evaluation episode: episode, RR, CR (one column "CR" for one constraint, "CR_0", "CR_1",
/// ... for several), length, terminated, truncated (0 / 1) and SE (nan when it was not computed).
/// Throws DimensionError when the episodes disagree on the number of constraints.
inline void write_episodes_csv(const std::string& path, std::span<const metrics::EpisodeStats> episodes) {
  const Index k = episodes.empty() ? 1 : episodes.front().cost_return.size();
  std::vector<std::string> columns{"episode", "RR"};
  for (Index j = 0; j < k; ++j) columns.push_back(k == 1 ? std::string("CR") : "CR_" + std::to_string(j));
  for (const char* name : {"length", "terminated", "truncated", "SE"}) columns.emplace_back(name);
  CsvWriter writer(path, columns, false);
  std::vector<double> row(columns.size());
  for (std::size_t e = 0; e < episodes.size(); ++e) {
    const auto& s = episodes[e];
    if (s.cost_return.size() != k) {
      throw DimensionError(message("write_episodes_csv: episode ", e, " has ", s.cost_return.size(),
                                   " cost returns, episode 0 has ", k));
    }
    std::size_t c = 0;
    row[c++] = static_cast<double>(e);
    row[c++] = s.reward_return;
    for (Index j = 0; j < k; ++j) row[c++] = s.cost_return(j);
    row[c++] = static_cast<double>(s.length);
    row[c++] = s.terminated ? 1.0 : 0.0;
    row[c++] = s.truncated ? 1.0 : 0.0;
    row[c++] = s.state_entropy;
    writer.write_row(row);
  }
  writer.close();
}

/// Reads back a map written by write_map_csv (columns i, j, x centre, y centre, value; one line per cell).
/// Strict: exactly those five columns with "i" and "j" first; i and j non-negative integers covering the grid
/// 0..nx-1 x 0..ny-1, every cell exactly once; the same centre for every line of a column or row index; finite,
/// increasing, evenly spaced centres (within 1e-6 of half a cell, plus 16 eps times the larger bound in magnitude)
/// and finite bounds. The axes come back with index 0 and 1, bins nx and ny, and low / high from the centres (half
/// a cell beyond the first and last centre; an axis of one bin gets centre -+ 0.5, as its width is not in the file);
/// their names (PrimaryDimension holds a const char*) are left empty and the column names returned beside the
/// map. Values are returned as written (NaN included). Throws IoError naming the path and the line.
struct MapCsv {
  metrics::GridMap map;
  std::array<std::string, 2> axis_names;  ///< the names of columns 3 and 4
  std::string value_name;                 ///< the name of column 5
};

[[nodiscard]] inline MapCsv read_map_csv(const std::string& path) {
  const CsvTable table = read_csv(path);
  if (table.columns.size() != 5 || table.columns[0] != "i" || table.columns[1] != "j") {
    throw IoError(message("read_map_csv: '", path, "' must have the columns i, j, x, y, value (", table.columns.size(),
                          " columns found)"));
  }
  const Index rows = table.values.rows();
  if (rows == 0) throw IoError(message("read_map_csv: '", path, "' has no cell"));
  auto index_at = [&](Index r, Index c) {
    const double v = table.values(r, c);
    if (!(v >= 0.0) || v != std::floor(v) || v > 65536.0) {
      throw IoError(message("read_map_csv: '", path, "' line ", r + 2, ": ", table.columns[static_cast<std::size_t>(c)],
                            " = ", v, " is not a non-negative integer"));
    }
    return static_cast<Index>(v);
  };
  Index nx = 0, ny = 0;
  for (Index r = 0; r < rows; ++r) {
    nx = std::max(nx, index_at(r, 0) + 1);
    ny = std::max(ny, index_at(r, 1) + 1);
  }
  if (nx * ny != rows) {
    throw IoError(message("read_map_csv: '", path, "' has ", rows, " lines for a ", nx, "x", ny, " grid"));
  }
  MapCsv out;
  metrics::GridMap& map = out.map;
  map.values = Matrix::Constant(nx, ny, std::numeric_limits<double>::quiet_NaN());
  Vector xc = Vector::Constant(nx, std::numeric_limits<double>::quiet_NaN());
  Vector yc = Vector::Constant(ny, std::numeric_limits<double>::quiet_NaN());
  MatrixOf<std::uint8_t> seen = MatrixOf<std::uint8_t>::Zero(nx, ny);
  for (Index r = 0; r < rows; ++r) {
    const Index i = index_at(r, 0), j = index_at(r, 1);
    if (seen(i, j) != 0) {
      throw IoError(message("read_map_csv: '", path, "' line ", r + 2, ": cell (", i, ", ", j, ") appears twice"));
    }
    seen(i, j) = 1;
    const double x = table.values(r, 2), y = table.values(r, 3);
    if (!std::isfinite(x) || !std::isfinite(y)) {
      throw IoError(message("read_map_csv: '", path, "' line ", r + 2, ": cell centre (", x, ", ", y,
                            ") is not finite"));
    }
    if ((!std::isnan(xc(i)) && xc(i) != x) || (!std::isnan(yc(j)) && yc(j) != y)) {
      throw IoError(message("read_map_csv: '", path, "' line ", r + 2, ": cell (", i, ", ", j,
                            ") has another centre than the other cells of its column or row"));
    }
    xc(i) = x;
    yc(j) = y;
    map.values(i, j) = table.values(r, 4);
  }
  auto axis = [&](Index index, const Vector& c, const std::string& name) {
    const Index n = c.size();
    const double half = n > 1 ? 0.5 * (c(n - 1) - c(0)) / static_cast<double>(n - 1) : 0.5;
    if (!(half > 0.0)) {
      throw IoError(message("read_map_csv: '", path, "': the ", name, " centres do not increase"));
    }
    const double low = c(0) - half, high = c(n - 1) + half;
    if (!std::isfinite(half) || !std::isfinite(low) || !std::isfinite(high) || !(low < high)) {
      throw IoError(message("read_map_csv: '", path, "': the ", name, " centres ", c(0), " ... ", c(n - 1),
                            " give the bounds [", low, ", ", high, "], not a finite interval of positive width"));
    }
    // The cells of an axis are equally wide, so the centres must be evenly spaced (up to rounding).
    const double tolerance = 1e-6 * half + 16.0 * std::numeric_limits<double>::epsilon() * std::max(-low, high);
    for (Index k = 1; k + 1 < n; ++k) {
      const double expected = c(0) + 2.0 * half * static_cast<double>(k);
      if (!(std::abs(c(k) - expected) <= tolerance)) {
        throw IoError(message("read_map_csv: '", path, "': the ", name, " centre of cell ", k, " is ", c(k),
                              ", but evenly spaced centres from ", c(0), " to ", c(n - 1), " put it at ", expected));
      }
    }
    return PrimaryDimension{index, low, high, n, ""};
  };
  map.axes = {axis(0, xc, table.columns[2]), axis(1, yc, table.columns[3])};
  out.axis_names = {table.columns[2], table.columns[3]};
  out.value_name = table.columns[4];
  return out;
}

}  // namespace dial::io
