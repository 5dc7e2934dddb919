// Demonstration files: save / load std::vector<dial::Trajectory> as HDF5 in Minari's layout (readable with h5py).
// Reference: DESIGN.md 4.5; Minari "Dataset Standards" (episode_{id} groups, default metadata); HDF5 1.10 C API.
// dial-requires: hdf5
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <new>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"

namespace dial::io {

/// Metadata stored with demonstrations as attributes of the file's root group (see docs/io.md).
struct DemonstrationInfo {
  std::string environment;      ///< environment name, e.g. "MountainCar" (root attribute "environment")
  std::string dataset_name;     ///< Minari's "dataset_name", e.g. "mountain_car/expert-v0"
  std::string algorithm_name;   ///< Minari's "algorithm_name": the expert that produced the data
  std::string author;           ///< Minari's "author"
  std::string description;      ///< free text
  std::uint64_t seed = 0;       ///< seed of the run that produced the demonstrations
  /// Optional reset seed of every episode (Minari's per-episode "seed"); empty, or one per trajectory.
  std::vector<std::uint64_t> episode_seeds;
};

/// Version of dial's demonstration layout, stored as the root attribute "dial_format_version".
inline constexpr std::int64_t kDemonstrationFormatVersion = 1;

namespace hdf5_detail {

/// Owns an HDF5 identifier and closes it with the matching H5*close function.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Closer closer) noexcept : id_(id), closer_(closer) {}
  Handle(Handle&& other) noexcept : id_(std::exchange(other.id_, H5I_INVALID_HID)), closer_(other.closer_) {}
  Handle& operator=(Handle&& other) noexcept {
    if (this != &other) {
      reset();
      id_ = std::exchange(other.id_, H5I_INVALID_HID);
      closer_ = other.closer_;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }

  [[nodiscard]] hid_t get() const noexcept { return id_; }
  [[nodiscard]] bool valid() const noexcept { return id_ >= 0; }
  void reset() noexcept {
    if (id_ >= 0 && closer_ != nullptr) closer_(id_);
    id_ = H5I_INVALID_HID;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  Closer closer_ = nullptr;
};

/// Turns HDF5's automatic error printing off for its lifetime (the messages become IoError texts instead).
class QuietErrors {
 public:
  QuietErrors() noexcept {
    H5Eget_auto2(H5E_DEFAULT, &function_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, function_, data_); }

 private:
  H5E_auto2_t function_ = nullptr;
  void* data_ = nullptr;
};

/// The innermost description on HDF5's error stack (for example "truncated file: eof = ..."), or "".
inline std::string last_error() {
  std::string text;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned, const H5E_error2_t* error, void* out) -> herr_t {
        auto* s = static_cast<std::string*>(out);
        if (s->empty() && error != nullptr && error->desc != nullptr) *s = error->desc;
        return 0;
      },
      &text);
  H5Eclear2(H5E_DEFAULT);
  return text;
}

inline std::string with_cause(const std::string& text) {
  const std::string cause = last_error();
  return cause.empty() ? text : text + " (HDF5: " + cause + ")";
}

inline Handle check(hid_t id, Handle::Closer closer, const std::string& what) {
  if (id < 0) throw IoError(with_cause(what));
  return Handle(id, closer);
}

inline void check(herr_t status, const std::string& what) {
  if (status < 0) throw IoError(with_cause(what));
}

/// h5py's boolean type: an 8-bit enum {FALSE = 0, TRUE = 1}.
inline Handle bool_type() {
  Handle t = check(H5Tenum_create(H5T_NATIVE_INT8), H5Tclose, "cannot create the boolean type");
  const std::int8_t no = 0, yes = 1;
  check(H5Tenum_insert(t.get(), "FALSE", &no), "cannot create the boolean type");
  check(H5Tenum_insert(t.get(), "TRUE", &yes), "cannot create the boolean type");
  return t;
}

inline Handle string_type() {
  Handle t = check(H5Tcopy(H5T_C_S1), H5Tclose, "cannot create the string type");
  check(H5Tset_size(t.get(), H5T_VARIABLE), "cannot create the string type");
  check(H5Tset_cset(t.get(), H5T_CSET_UTF8), "cannot create the string type");
  return t;
}

/// A creation property list of class `cls` (file, group or dataset) that records no modification times, so that
/// the same demonstrations make the same file, byte for byte (HDF5 stamps each object with the time otherwise).
inline Handle untimed(hid_t cls, const std::string& where) {
  Handle list = check(H5Pcreate(cls), H5Pclose, where + ": cannot create a property list");
  check(H5Pset_obj_track_times(list.get(), false), where + ": cannot turn off the objects' time stamps");
  return list;
}

/// The creation property list of a dataset: untimed and, when the dataset holds values, chunked (at most 1 MiB a
/// chunk, whole rows) with HDF5's Fletcher-32 checksum, so that a corrupt byte of its data makes the read fail
/// instead of returning a wrong value (HDF5 verifies the checksum of every chunk it reads).
inline Handle checked_creation(int rank, const hsize_t* dims, hsize_t element_size, const std::string& where) {
  Handle list = untimed(H5P_DATASET_CREATE, where);
  std::array<hsize_t, 2> chunk{1, 1};
  hsize_t row_bytes = element_size;
  for (int i = 0; i < rank; ++i) {
    if (dims[i] == 0) return list;  // no values: nothing to check, and HDF5 refuses an empty chunk
    if (i > 0) {
      chunk[static_cast<std::size_t>(i)] = dims[i];
      row_bytes *= dims[i];
    }
  }
  constexpr hsize_t kChunkBytes = hsize_t{1} << 20;
  chunk[0] = std::clamp<hsize_t>(kChunkBytes / row_bytes, 1, dims[0]);
  check(H5Pset_chunk(list.get(), rank, chunk.data()), where + ": cannot set the chunk shape");
  check(H5Pset_fletcher32(list.get()), where + ": cannot set the Fletcher-32 checksum");
  return list;
}

inline void write_attribute(hid_t object, const char* name, hid_t file_type, hid_t memory_type, const void* value,
                            const std::string& file) {
  Handle space = check(H5Screate(H5S_SCALAR), H5Sclose, "'" + file + "': cannot create a dataspace");
  Handle attribute = check(H5Acreate2(object, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
                           "'" + file + "': cannot create attribute '" + name + "'");
  check(H5Awrite(attribute.get(), memory_type, value), "'" + file + "': cannot write attribute '" + name + "'");
}

inline void write_int_attribute(hid_t object, const char* name, std::int64_t value, const std::string& file) {
  write_attribute(object, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value, file);
}

inline void write_uint_attribute(hid_t object, const char* name, std::uint64_t value, const std::string& file) {
  write_attribute(object, name, H5T_STD_U64LE, H5T_NATIVE_UINT64, &value, file);
}

inline void write_double_attribute(hid_t object, const char* name, double value, const std::string& file) {
  write_attribute(object, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value, file);
}

inline void write_bool_attribute(hid_t object, const char* name, bool value, const std::string& file) {
  const Handle t = bool_type();
  const std::int8_t v = value ? 1 : 0;
  write_attribute(object, name, t.get(), t.get(), &v, file);
}

inline void write_string_attribute(hid_t object, const char* name, const std::string& value, const std::string& file) {
  const Handle t = string_type();
  const char* text = value.c_str();
  write_attribute(object, name, t.get(), t.get(), &text, file);
}

/// Writes a row-major block of doubles as a 1-D (rank 1: rows values) or 2-D (rank 2: rows x cols) dataset.
inline void write_doubles(hid_t group, const char* name, const double* data, Index rows, Index cols, int rank,
                          const std::string& where) {
  const std::array<hsize_t, 2> dims{static_cast<hsize_t>(rows), static_cast<hsize_t>(cols)};
  Handle space = check(H5Screate_simple(rank, dims.data(), nullptr), H5Sclose,
                       where + ": cannot create the dataspace of '" + name + "'");
  const Handle creation = checked_creation(rank, dims.data(), sizeof(double), where);
  Handle dataset = check(H5Dcreate2(group, name, H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, creation.get(), H5P_DEFAULT),
                         H5Dclose, where + ": cannot create dataset '" + name + "'");
  if (rows > 0 && (rank == 1 || cols > 0)) {
    check(H5Dwrite(dataset.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data),
          where + ": cannot write dataset '" + name + "'");
  }
}

inline void write_flags(hid_t group, const char* name, const std::vector<std::uint8_t>& flags, const std::string& where) {
  const hsize_t n = flags.size();
  Handle space = check(H5Screate_simple(1, &n, nullptr), H5Sclose, where + ": cannot create a dataspace");
  const Handle t = bool_type();
  const Handle creation = checked_creation(1, &n, 1, where);
  Handle dataset = check(H5Dcreate2(group, name, t.get(), space.get(), H5P_DEFAULT, creation.get(), H5P_DEFAULT),
                         H5Dclose, where + ": cannot create dataset '" + name + "'");
  std::vector<std::int8_t> values(flags.size());
  for (std::size_t i = 0; i < flags.size(); ++i) values[i] = flags[i] != 0 ? 1 : 0;
  check(H5Dwrite(dataset.get(), t.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()),
        where + ": cannot write dataset '" + name + "'");
}

/// Shape of an open dataset (rank 0 for a scalar).
inline std::vector<hsize_t> shape_of(hid_t dataset, const std::string& where) {
  Handle space = check(H5Dget_space(dataset), H5Sclose, where + ": cannot read the dataspace");
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) throw IoError(with_cause(where + ": cannot read the rank"));
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0 && H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr) < 0) {
    throw IoError(with_cause(where + ": cannot read the shape"));
  }
  return dims;
}

inline std::string shape_text(const std::vector<hsize_t>& dims) {
  std::string s = "(";
  for (std::size_t i = 0; i < dims.size(); ++i) s += (i > 0 ? ", " : "") + std::to_string(dims[i]);
  return s + (dims.size() == 1 ? ",)" : ")");
}

/// Throws IoError unless a dataset of shape `dims` has a number of doubles that fits in memory's address range
/// (a corrupt or hostile file may declare (2^63, 1) for a dataset it never stores).
inline void require_addressable(const std::string& what, const std::vector<hsize_t>& dims) {
  constexpr hsize_t limit = static_cast<hsize_t>(std::numeric_limits<Index>::max()) / sizeof(double);
  hsize_t elements = 1;
  for (const hsize_t d : dims) {
    if (d == 0) return;
    if (d > limit / elements) throw IoError(what + ": has shape " + shape_text(dims) + ", too large to read");
    elements *= d;
  }
}

/// Throws IoError unless the non-empty dataset's storage is fully written: an unallocated (or partly allocated)
/// dataset holds HDF5's fill values, not demonstrations, and its declared shape may be arbitrarily large. A chunked
/// dataset must have all its chunks: H5Dget_space_status cannot tell, since it compares the stored bytes with the
/// unfiltered size (libhdf5 1.10.8 reports a fully written dataset with Fletcher-32 chunks as partly allocated).
inline void require_written(hid_t dataset, const std::string& what, const std::vector<hsize_t>& dims) {
  const Handle creation = check(H5Dget_create_plist(dataset), H5Pclose, what + ": cannot read the creation properties");
  const H5D_layout_t layout = H5Pget_layout(creation.get());
  if (layout < 0) throw IoError(with_cause(what + ": cannot read the storage layout"));
  bool written = false, partly = false;
  if (layout == H5D_CHUNKED) {
    std::vector<hsize_t> chunk(dims.size(), 0);
    const int rank = H5Pget_chunk(creation.get(), static_cast<int>(chunk.size()), chunk.data());
    if (rank != static_cast<int>(dims.size())) throw IoError(with_cause(what + ": cannot read the chunk shape"));
    hsize_t expected = 1;
    for (std::size_t i = 0; i < dims.size(); ++i) {
      if (chunk[i] == 0) throw IoError(what + ": has a chunk of 0 " + (i == 0 ? "rows" : "columns"));
      const hsize_t along = dims[i] / chunk[i] + (dims[i] % chunk[i] != 0 ? 1 : 0);
      if (along != 0 && expected > std::numeric_limits<hsize_t>::max() / along) {
        throw IoError(what + ": has shape " + shape_text(dims) + ", too many chunks to read");
      }
      expected *= along;
    }
    Handle space = check(H5Dget_space(dataset), H5Sclose, what + ": cannot read the dataspace");
    hsize_t allocated = 0;
    check(H5Dget_num_chunks(dataset, space.get(), &allocated), what + ": cannot count the stored chunks");
    written = allocated == expected;
    partly = allocated > 0;
  } else {
    H5D_space_status_t status = H5D_SPACE_STATUS_ERROR;
    check(H5Dget_space_status(dataset, &status), what + ": cannot read the storage status");
    written = status == H5D_SPACE_STATUS_ALLOCATED;
    partly = status == H5D_SPACE_STATUS_PART_ALLOCATED;
  }
  if (!written) {
    throw IoError(what + ": has shape " + shape_text(dims) + " but its data were never " + (partly ? "fully " : "") +
                  "written");
  }
}

/// Whether `object` has attribute `name`; IoError (with HDF5's reason) when HDF5 cannot tell, e.g. when the
/// object header fails its checksum: such an error must not read as "absent".
inline bool has_attribute(hid_t object, const char* name, const std::string& where) {
  const htri_t exists = H5Aexists(object, name);
  if (exists < 0) throw IoError(with_cause(where + ": cannot look up attribute '" + name + "'"));
  return exists > 0;
}

/// Whether `group` has a link `name`; IoError (with HDF5's reason) when HDF5 cannot tell.
inline bool has_link(hid_t group, const char* name, const std::string& where) {
  const htri_t exists = H5Lexists(group, name, H5P_DEFAULT);
  if (exists < 0) throw IoError(with_cause(where + ": cannot look up '" + name + "'"));
  return exists > 0;
}

inline Handle open_dataset(hid_t group, const char* name, const std::string& where) {
  if (!has_link(group, name, where)) throw IoError(where + ": missing dataset '" + name + "'");
  return check(H5Dopen2(group, name, H5P_DEFAULT), H5Dclose, where + ": cannot open dataset '" + name + "'");
}

/// Reads dataset `name` as an (expected_rows x cols) matrix of doubles. A 1-D dataset is one column when
/// `allow_vector`; cols < 0 accepts any column count (returned in `cols`).
inline Matrix read_doubles(hid_t group, const char* name, const std::string& where, hsize_t expected_rows,
                           Index& cols, bool allow_vector) {
  Handle dataset = open_dataset(group, name, where);
  const std::string what = where + "/" + name;
  Handle type = check(H5Dget_type(dataset.get()), H5Tclose, what + ": cannot read the type");
  const H5T_class_t type_class = H5Tget_class(type.get());
  if (type_class != H5T_FLOAT && type_class != H5T_INTEGER) {
    throw IoError(what + ": holds neither floating-point numbers nor integers");
  }
  const auto dims = shape_of(dataset.get(), what);
  require_addressable(what, dims);
  Index c = 0;
  if (dims.size() == 2) {
    c = static_cast<Index>(dims[1]);
  } else if (dims.size() == 1 && allow_vector) {
    c = 1;
  } else {
    throw IoError(what + ": has shape " + shape_text(dims) + ", expected " + (allow_vector ? "1-D or " : "") +
                  "2-D (rows, columns)");
  }
  if (dims[0] != expected_rows) {
    throw IoError(what + ": has " + std::to_string(dims[0]) + " rows, expected " + std::to_string(expected_rows));
  }
  if (cols >= 0 && c != cols) {
    throw IoError(what + ": has " + std::to_string(c) + " columns, expected " + std::to_string(cols));
  }
  cols = c;
  const bool empty = expected_rows == 0 || c == 0;
  if (!empty) require_written(dataset.get(), what, dims);
  Matrix m;
  try {
    m.resize(static_cast<Index>(expected_rows), c);
  } catch (const std::bad_alloc&) {
    throw IoError(what + ": has shape " + shape_text(dims) + ", too large to read into memory");
  }
  if (m.size() > 0) {
    check(H5Dread(dataset.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, m.data()),
          what + ": cannot read the data");
  }
  return m;
}

/// Reads a 1-D (or (N, 1)) dataset of booleans: h5py's bool enum or integers, every value 0 or 1.
inline std::vector<std::uint8_t> read_flags(hid_t group, const char* name, const std::string& where, hsize_t rows) {
  Handle dataset = open_dataset(group, name, where);
  const std::string what = where + "/" + name;
  const auto dims = shape_of(dataset.get(), what);
  if (!(dims.size() == 1 || (dims.size() == 2 && dims[1] == 1))) {
    throw IoError(what + ": has shape " + shape_text(dims) + ", expected (" + std::to_string(rows) + ",)");
  }
  if (dims[0] != rows) {
    throw IoError(what + ": has " + std::to_string(dims[0]) + " rows, expected " + std::to_string(rows));
  }
  require_addressable(what, dims);
  if (rows > 0) require_written(dataset.get(), what, dims);
  Handle type = check(H5Dget_type(dataset.get()), H5Tclose, what + ": cannot read the type");
  std::vector<std::int64_t> values;
  try {
    values.resize(rows);
  } catch (const std::bad_alloc&) {
    throw IoError(what + ": has shape " + shape_text(dims) + ", too large to read into memory");
  }
  const H5T_class_t type_class = H5Tget_class(type.get());
  if (type_class == H5T_ENUM) {
    // HDF5 does not convert enums to integers: read in the enum's own (native) representation.
    Handle native = check(H5Tget_native_type(type.get(), H5T_DIR_ASCEND), H5Tclose, what + ": unusable type");
    if (H5Tget_size(native.get()) != 1) throw IoError(what + ": is an enum but not an 8-bit boolean");
    // The raw values are the flags only for h5py's boolean {FALSE = 0, TRUE = 1}, not for another 8-bit enum.
    std::int8_t no = -1, yes = -1;
    if (H5Tget_nmembers(native.get()) != 2 || H5Tenum_valueof(native.get(), "FALSE", &no) < 0 ||
        H5Tenum_valueof(native.get(), "TRUE", &yes) < 0 || no != 0 || yes != 1) {
      H5Eclear2(H5E_DEFAULT);
      throw IoError(what + ": is an enum other than h5py's boolean {FALSE: 0, TRUE: 1}");
    }
    std::vector<std::int8_t> raw(rows);
    if (rows > 0) check(H5Dread(dataset.get(), native.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, raw.data()), what + ": cannot read");
    for (std::size_t i = 0; i < rows; ++i) values[i] = raw[i];
  } else if (type_class == H5T_INTEGER) {
    if (rows > 0) {
      check(H5Dread(dataset.get(), H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), what + ": cannot read");
    }
  } else {
    throw IoError(what + ": holds neither booleans nor integers");
  }
  std::vector<std::uint8_t> flags(rows);
  for (std::size_t i = 0; i < rows; ++i) {
    if (values[i] != 0 && values[i] != 1) {
      throw IoError(what + ": value " + std::to_string(values[i]) + " at row " + std::to_string(i) +
                    " is not a boolean");
    }
    flags[i] = static_cast<std::uint8_t>(values[i]);
  }
  return flags;
}

/// Throws IoError unless the open attribute holds exactly one value (a scalar or a one-element array): HDF5
/// reads every element of an attribute, so an array would overrun the single value it is read into.
inline void require_single_value(hid_t attribute, const char* name, const std::string& where) {
  Handle space = check(H5Aget_space(attribute), H5Sclose, where + ": cannot read attribute '" + name + "'");
  const hssize_t points = H5Sget_simple_extent_npoints(space.get());
  if (points == 1) return;
  const int rank = H5Sget_simple_extent_ndims(space.get());
  std::vector<hsize_t> dims(static_cast<std::size_t>(std::max(rank, 0)));
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  H5Eclear2(H5E_DEFAULT);
  throw IoError(where + ": attribute '" + name + "' has shape " + shape_text(dims) + ", expected a single value");
}

/// Reads an integer attribute when present. Returns false when the object has no attribute `name`. The value
/// is read with the stored type's signedness and must fit `T` (no saturation).
template <class T>
bool read_integer_attribute(hid_t object, const char* name, T& value, const std::string& where) {
  static_assert(std::is_integral_v<T> && sizeof(T) <= 8);
  if (!has_attribute(object, name, where)) return false;
  Handle attribute = check(H5Aopen(object, name, H5P_DEFAULT), H5Aclose, where + ": cannot open attribute '" + name + "'");
  Handle type = check(H5Aget_type(attribute.get()), H5Tclose, where + ": cannot read attribute '" + name + "'");
  if (H5Tget_class(type.get()) != H5T_INTEGER) throw IoError(where + ": attribute '" + name + "' is not an integer");
  if (H5Tget_size(type.get()) > 8) throw IoError(where + ": attribute '" + name + "' is wider than 64 bits");
  require_single_value(attribute.get(), name, where);
  const H5T_sign_t sign = H5Tget_sign(type.get());
  if (sign == H5T_SGN_ERROR) throw IoError(with_cause(where + ": cannot read attribute '" + name + "'"));
  const auto out_of_range = [&](const auto v) {
    return IoError(where + ": attribute '" + name + "' = " + std::to_string(v) + " is out of range [" +
                   std::to_string(std::numeric_limits<T>::min()) + ", " +
                   std::to_string(std::numeric_limits<T>::max()) + "]");
  };
  if (sign == H5T_SGN_2) {
    std::int64_t v = 0;
    check(H5Aread(attribute.get(), H5T_NATIVE_INT64, &v), where + ": cannot read attribute '" + name + "'");
    if (!std::in_range<T>(v)) throw out_of_range(v);
    value = static_cast<T>(v);
  } else {
    std::uint64_t v = 0;
    check(H5Aread(attribute.get(), H5T_NATIVE_UINT64, &v), where + ": cannot read attribute '" + name + "'");
    if (!std::in_range<T>(v)) throw out_of_range(v);
    value = static_cast<T>(v);
  }
  return true;
}

/// Reads a string attribute (variable or fixed length, a single value) when present; "" when absent.
inline std::string read_string_attribute(hid_t object, const char* name, const std::string& where) {
  if (!has_attribute(object, name, where)) return {};
  Handle attribute = check(H5Aopen(object, name, H5P_DEFAULT), H5Aclose, where + ": cannot open attribute '" + name + "'");
  Handle type = check(H5Aget_type(attribute.get()), H5Tclose, where + ": cannot read attribute '" + name + "'");
  if (H5Tget_class(type.get()) != H5T_STRING) throw IoError(where + ": attribute '" + name + "' is not a string");
  require_single_value(attribute.get(), name, where);
  if (H5Tis_variable_str(type.get()) > 0) {
    Handle memory = string_type();
    // HDF5 converts no variable-length string between character sets: read in the stored one (h5py's ASCII too).
    const H5T_cset_t cset = H5Tget_cset(type.get());
    if (cset != H5T_CSET_ERROR) check(H5Tset_cset(memory.get(), cset), where + ": cannot read attribute '" + name + "'");
    char* text = nullptr;
    check(H5Aread(attribute.get(), memory.get(), &text), where + ": cannot read attribute '" + name + "'");
    std::string out = text != nullptr ? text : "";
    H5free_memory(text);
    return out;
  }
  const std::size_t size = H5Tget_size(type.get());
  std::string out(size, '\0');
  check(H5Aread(attribute.get(), type.get(), out.data()), where + ": cannot read attribute '" + name + "'");
  out.resize(std::min(out.find('\0'), out.size()));
  return out;
}

/// Opens `path` for reading after checking that it exists, is not empty and is an HDF5 file.
inline Handle open_for_reading(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw IoError("demonstrations: '" + path + "' does not exist");
  if (!std::filesystem::is_regular_file(path, ec)) throw IoError("demonstrations: '" + path + "' is not a file");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) throw IoError("demonstrations: cannot read the size of '" + path + "': " + ec.message());
  if (size == 0) throw IoError("demonstrations: '" + path + "' is empty");
  const htri_t is_hdf5 = H5Fis_hdf5(path.c_str());
  if (is_hdf5 == 0) throw IoError("demonstrations: '" + path + "' is not an HDF5 file (no HDF5 signature)");
  if (is_hdf5 < 0) throw IoError(with_cause("demonstrations: cannot read '" + path + "'"));
  return check(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose,
               "demonstrations: '" + path + "' cannot be opened: truncated or corrupt");
}

/// Episode ids of the root group's "episode_<id>" links, in increasing id order.
inline std::vector<std::pair<std::uint64_t, std::string>> episode_names(hid_t file, const std::string& path) {
  H5G_info_t info{};
  check(H5Gget_info(file, &info), "demonstrations: '" + path + "': cannot list the root group");
  std::vector<std::pair<std::uint64_t, std::string>> out;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t length = H5Lget_name_by_idx(file, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (length < 0) throw IoError(with_cause("demonstrations: '" + path + "': cannot read the root group"));
    std::string name(static_cast<std::size_t>(length) + 1, '\0');
    H5Lget_name_by_idx(file, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT);
    name.resize(static_cast<std::size_t>(length));
    constexpr std::string_view prefix = "episode_";
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    std::uint64_t id = 0;
    const char* first = name.data() + prefix.size();
    const char* last = name.data() + name.size();
    const auto parsed = std::from_chars(first, last, id);
    if (parsed.ec != std::errc() || parsed.ptr != last) continue;
    // "episode_01" would load as a second episode 1: only the canonical decimal spelling names an episode.
    if (std::string_view(first, static_cast<std::size_t>(last - first)) != std::to_string(id)) {
      throw IoError("demonstrations: '" + path + "': group '" + name + "' is not a canonical episode name, expected '" +
                    std::string(prefix) + std::to_string(id) + "'");
    }
    out.emplace_back(id, name);
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace hdf5_detail

/// Writes `trajectories` to `path` (replacing it) in Minari's HDF5 layout: one group episode_{i} per trajectory
/// with datasets observations (N+1, D), actions (N, A), rewards (N,), costs (N, K), terminations (N,),
/// truncations (N,) (h5py booleans) and, when present, features (N, F); Minari's default attributes at the
/// root and on each episode; `info` as root attributes (layout in docs/io.md). The file is written under a
/// temporary name and renamed into place, so a failed save never leaves a half-written file at `path`.
/// Throws InvalidArgument / DimensionError for no trajectories, an empty or inconsistent trajectory, or
/// episode_seeds of the wrong size; IoError when the file cannot be written.
inline void save_demonstrations(const std::string& path, const std::vector<Trajectory>& trajectories,
                                const DemonstrationInfo& info = {}) {
  using namespace hdf5_detail;
  require(!trajectories.empty(), "save_demonstrations: no trajectories to save to '", path, "'");
  require(info.episode_seeds.empty() || info.episode_seeds.size() == trajectories.size(),
          "save_demonstrations: ", info.episode_seeds.size(), " episode seeds for ", trajectories.size(),
          " trajectories");
  const Trajectory& first = trajectories.front();
  Index total_steps = 0;
  for (std::size_t e = 0; e < trajectories.size(); ++e) {
    const Trajectory& t = trajectories[e];
    try {
      t.validate();
    } catch (const Error& error) {
      throw InvalidArgument(message("save_demonstrations: trajectory ", e, ": ", error.what()));
    }
    require(t.length() >= 1, "save_demonstrations: trajectory ", e, " has no steps");
    require<DimensionError>(t.actions.cols() >= 1, "save_demonstrations: trajectory ", e, " has 0 action columns");
    require_dimension(message("save_demonstrations: trajectory ", e, " observations"), t.observations.cols(),
                      first.observations.cols());
    require_dimension(message("save_demonstrations: trajectory ", e, " actions"), t.actions.cols(),
                      first.actions.cols());
    require_dimension(message("save_demonstrations: trajectory ", e, " costs"), t.costs.cols(), first.costs.cols());
    require_dimension(message("save_demonstrations: trajectory ", e, " features"), t.features.cols(),
                      first.features.cols());
    total_steps += t.length();
  }

  const std::string temporary = path + ".partial";
  QuietErrors quiet;
  try {
    const Handle file_creation = untimed(H5P_FILE_CREATE, "save_demonstrations: '" + temporary + "'");
    const Handle group_creation = untimed(H5P_GROUP_CREATE, "save_demonstrations: '" + temporary + "'");
    // The HDF5 1.10 file format (superblock version 3, version-2 object headers) stores checksums with its
    // metadata (all but the global heap, which holds the text attributes' characters), so HDF5 rejects a corrupt
    // header ("incorrect metadata checksum") instead of following its sizes and addresses: with the 1.8 default
    // format, single corrupt bytes crashed or hung libhdf5 1.10.8. The upper bound is pinned too, so that a newer
    // HDF5 does not write object versions that HDF5 1.10 cannot read.
    const Handle file_access = check(H5Pcreate(H5P_FILE_ACCESS), H5Pclose,
                                     "save_demonstrations: '" + temporary + "': cannot create a property list");
    check(H5Pset_libver_bounds(file_access.get(), H5F_LIBVER_V110, H5F_LIBVER_V110),
          "save_demonstrations: '" + temporary + "': cannot select the HDF5 1.10 file format");
    Handle file = check(H5Fcreate(temporary.c_str(), H5F_ACC_TRUNC, file_creation.get(), file_access.get()), H5Fclose,
                        "save_demonstrations: cannot create '" + temporary + "'");
    const hid_t root = file.get();
    write_int_attribute(root, "total_episodes", static_cast<std::int64_t>(trajectories.size()), path);
    write_int_attribute(root, "total_steps", static_cast<std::int64_t>(total_steps), path);
    write_bool_attribute(root, "flattened_observation", false, path);
    write_bool_attribute(root, "flattened_action", false, path);
    write_string_attribute(root, "dataset_name", info.dataset_name, path);
    write_string_attribute(root, "algorithm_name", info.algorithm_name, path);
    write_string_attribute(root, "author", info.author, path);
    write_string_attribute(root, "environment", info.environment, path);
    write_string_attribute(root, "description", info.description, path);
    write_uint_attribute(root, "seed", info.seed, path);
    write_int_attribute(root, "dial_format_version", kDemonstrationFormatVersion, path);
    write_int_attribute(root, "observation_dim", static_cast<std::int64_t>(first.observations.cols()), path);
    write_int_attribute(root, "action_dim", static_cast<std::int64_t>(first.actions.cols()), path);
    write_int_attribute(root, "cost_dim", static_cast<std::int64_t>(first.costs.cols()), path);

    for (std::size_t e = 0; e < trajectories.size(); ++e) {
      const Trajectory& t = trajectories[e];
      const std::string name = "episode_" + std::to_string(e);
      const std::string where = "save_demonstrations: '" + path + "' " + name;
      Handle group = check(H5Gcreate2(root, name.c_str(), H5P_DEFAULT, group_creation.get(), H5P_DEFAULT), H5Gclose,
                           where + ": cannot create the group");
      write_int_attribute(group.get(), "id", static_cast<std::int64_t>(e), path);
      write_int_attribute(group.get(), "total_steps", static_cast<std::int64_t>(t.length()), path);
      if (!info.episode_seeds.empty()) write_uint_attribute(group.get(), "seed", info.episode_seeds[e], path);
      const Index n = t.length();
      write_doubles(group.get(), "observations", t.observations.data(), n + 1, t.observations.cols(), 2, where);
      write_doubles(group.get(), "actions", t.actions.data(), n, t.actions.cols(), 2, where);
      write_doubles(group.get(), "rewards", t.rewards.data(), n, 1, 1, where);
      write_doubles(group.get(), "costs", t.costs.data(), n, t.costs.cols(), 2, where);
      write_flags(group.get(), "terminations", t.terminations, where);
      write_flags(group.get(), "truncations", t.truncations, where);
      if (t.features.cols() > 0) {
        write_doubles(group.get(), "features", t.features.data(), n, t.features.cols(), 2, where);
      }
      // Minari's statistics of the rewards dataset.
      Handle rewards = check(H5Dopen2(group.get(), "rewards", H5P_DEFAULT), H5Dclose, where + ": cannot reopen rewards");
      const double mean = t.rewards.mean();
      const double stddev = std::sqrt((t.rewards.array() - mean).square().mean());
      write_double_attribute(rewards.get(), "max", t.rewards.maxCoeff(), path);
      write_double_attribute(rewards.get(), "min", t.rewards.minCoeff(), path);
      write_double_attribute(rewards.get(), "mean", mean, path);
      write_double_attribute(rewards.get(), "std", stddev, path);
      write_double_attribute(rewards.get(), "sum", t.rewards.sum(), path);
    }
    check(H5Fflush(root, H5F_SCOPE_GLOBAL), "save_demonstrations: cannot flush '" + temporary + "'");
    file.reset();
    std::error_code ec;
    std::filesystem::rename(temporary, path, ec);
    if (ec) throw IoError("save_demonstrations: cannot move '" + temporary + "' to '" + path + "': " + ec.message());
  } catch (...) {
    std::error_code ec;
    std::filesystem::remove(temporary, ec);
    throw;
  }
}

/// Reads demonstrations written by save_demonstrations (or any file of Minari's layout with a costs dataset
/// per episode): the episode_{id} groups in increasing id order. Throws IoError naming the file and the
/// problem for a missing, empty, truncated, corrupt or non-HDF5 file, a file without episodes, a missing
/// dataset, a wrong shape or row count, dimensions that differ between episodes, non-boolean flags,
/// non-finite values, or root totals that disagree with the episodes.
[[nodiscard]] inline std::vector<Trajectory> load_demonstrations(const std::string& path) {
  using namespace hdf5_detail;
  QuietErrors quiet;
  Handle file = open_for_reading(path);
  const auto episodes = episode_names(file.get(), path);
  if (episodes.empty()) throw IoError("demonstrations: '" + path + "' contains no episode_<id> groups");

  std::vector<Trajectory> out;
  out.reserve(episodes.size());
  Index obs_dim = -1, act_dim = -1, cost_dim = -1, feature_dim = -1;
  bool first_episode = true;
  std::int64_t total_steps = 0;
  for (const auto& [id, name] : episodes) {
    const std::string where = "demonstrations: '" + path + "' " + name;
    Handle group = check(H5Gopen2(file.get(), name.c_str(), H5P_DEFAULT), H5Gclose, where + ": cannot open the group");
    // The number of steps comes from the actions; every other dataset must agree with it.
    Handle actions = open_dataset(group.get(), "actions", where);
    const auto action_shape = shape_of(actions.get(), where + "/actions");
    actions.reset();
    if (action_shape.empty()) throw IoError(where + "/actions: is a scalar, expected (steps, action_dim)");
    require_addressable(where + "/actions", action_shape);
    const hsize_t n = action_shape[0];
    if (n == 0) throw IoError(where + ": has no steps");
    Trajectory t;
    t.observations = read_doubles(group.get(), "observations", where, n + 1, obs_dim, false);
    t.actions = read_doubles(group.get(), "actions", where, n, act_dim, true);
    if (act_dim == 0) throw IoError(where + "/actions: has 0 columns, expected at least one action dimension");
    Index one = 1;
    t.rewards = read_doubles(group.get(), "rewards", where, n, one, true).col(0);
    t.costs = read_doubles(group.get(), "costs", where, n, cost_dim, true);
    t.terminations = read_flags(group.get(), "terminations", where, n);
    t.truncations = read_flags(group.get(), "truncations", where, n);
    // Features are optional, but then for every episode or for none.
    const bool has_features = has_link(group.get(), "features", where);
    if (first_episode) feature_dim = has_features ? -1 : 0;
    first_episode = false;
    if (feature_dim == 0) {
      if (has_features) throw IoError(where + ": has a features dataset, the first episode has none");
      t.features = Matrix(static_cast<Index>(n), 0);
    } else {
      t.features = read_doubles(group.get(), "features", where, n, feature_dim, true);
    }
    std::int64_t steps_attribute = 0;
    if (read_integer_attribute(group.get(), "total_steps", steps_attribute, where) &&
        steps_attribute != static_cast<std::int64_t>(n)) {
      throw IoError(where + ": attribute total_steps = " + std::to_string(steps_attribute) + " but the episode has " +
                    std::to_string(n) + " steps");
    }
    try {
      t.validate();
    } catch (const Error& error) {
      throw IoError(where + ": " + error.what());
    }
    total_steps += static_cast<std::int64_t>(n);
    out.push_back(std::move(t));
  }
  std::int64_t value = 0;
  const std::string where = "demonstrations: '" + path + "'";
  if (read_integer_attribute(file.get(), "total_episodes", value, where) &&
      value != static_cast<std::int64_t>(out.size())) {
    throw IoError(where + ": attribute total_episodes = " + std::to_string(value) + " but the file holds " +
                  std::to_string(out.size()) + " episode groups");
  }
  if (read_integer_attribute(file.get(), "total_steps", value, where) && value != total_steps) {
    throw IoError(where + ": attribute total_steps = " + std::to_string(value) + " but the episodes hold " +
                  std::to_string(total_steps) + " steps");
  }
  return out;
}

/// Reads the metadata of a demonstration file (absent attributes stay empty / 0; episode_seeds is filled only
/// when every episode has a seed). Throws IoError for a missing, empty or non-HDF5 file.
[[nodiscard]] inline DemonstrationInfo load_demonstration_info(const std::string& path) {
  using namespace hdf5_detail;
  QuietErrors quiet;
  Handle file = open_for_reading(path);
  const std::string where = "demonstrations: '" + path + "'";
  DemonstrationInfo info;
  info.environment = read_string_attribute(file.get(), "environment", where);
  info.dataset_name = read_string_attribute(file.get(), "dataset_name", where);
  info.algorithm_name = read_string_attribute(file.get(), "algorithm_name", where);
  info.author = read_string_attribute(file.get(), "author", where);
  info.description = read_string_attribute(file.get(), "description", where);
  read_integer_attribute(file.get(), "seed", info.seed, where);
  for (const auto& [id, name] : episode_names(file.get(), path)) {
    Handle group = check(H5Gopen2(file.get(), name.c_str(), H5P_DEFAULT), H5Gclose, where + " " + name + ": cannot open");
    std::uint64_t seed = 0;
    if (!read_integer_attribute(group.get(), "seed", seed, where + " " + name)) {
      info.episode_seeds.clear();
      break;
    }
    info.episode_seeds.push_back(seed);
  }
  return info;
}

}  // namespace dial::io
