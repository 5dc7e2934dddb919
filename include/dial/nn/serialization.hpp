// Parameter files: a small versioned, checksummed binary format for networks (policy, critics, any named vectors).
// Reference: docs/learning.md "Parameter files" (layout below); checksum FNV-1a 64 (Fowler, Noll, Vo).
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <ios>
#include <iterator>
#include <limits>
#include <set>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <vector>

#include "dial/core/atomic_file.hpp"
#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/nn/value_function.hpp"

namespace dial::nn {

/// One named vector of a parameter file. Values are stored as IEEE float64 whatever the network's scalar, so a
/// float network round-trips exactly and a file can be loaded into a float or a double network.
struct ParameterBlock {
  std::string name;
  std::vector<double> values;
};

/// File layout (little-endian):
///   8 bytes  magic "DIALPARM"
///   uint32   format version (kParameterFileVersion)
///   uint32   number of blocks B
///   B times: uint32 name length L, L bytes of name, uint64 value count N, N float64 values
///   uint64   FNV-1a 64 checksum of every preceding byte
inline constexpr std::uint32_t kParameterFileVersion = 1;

namespace detail {
static_assert(std::endian::native == std::endian::little, "dial parameter files assume a little-endian host");

inline std::uint64_t fnv1a(const std::string& bytes) noexcept {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}
template <class T>
void put(std::string& out, T value) {
  char buf[sizeof(T)];
  std::memcpy(buf, &value, sizeof(T));
  out.append(buf, sizeof(T));
}
struct Reader {
  const std::string& bytes;
  std::size_t pos;
  const std::string& path;
  template <class T>
  T get(const char* what) {
    if (bytes.size() - pos < sizeof(T)) {
      throw IoError(message("parameter file '", path, "' is truncated while reading ", what, " at byte ", pos));
    }
    T value;
    std::memcpy(&value, bytes.data() + pos, sizeof(T));
    pos += sizeof(T);
    return value;
  }
};
}  // namespace detail

/// Writes `blocks` to `path`, replacing it only once the whole file is written (write_file_atomically: a failed
/// write leaves the previous file as it was). Throws IoError when the file cannot be written.
inline void write_parameter_file(const std::string& path, const std::vector<ParameterBlock>& blocks) {
  {
    std::set<std::string_view> names;
    for (const auto& b : blocks) {
      require(names.insert(b.name).second, "write_parameter_file '", path, "': block name '", b.name,
              "' appears more than once (a reader would see only the first)");
    }
  }
  std::string out("DIALPARM", 8);
  detail::put<std::uint32_t>(out, kParameterFileVersion);
  detail::put<std::uint32_t>(out, static_cast<std::uint32_t>(blocks.size()));
  for (const auto& b : blocks) {
    detail::put<std::uint32_t>(out, static_cast<std::uint32_t>(b.name.size()));
    out += b.name;
    detail::put<std::uint64_t>(out, b.values.size());
    for (double v : b.values) detail::put<double>(out, v);
  }
  detail::put<std::uint64_t>(out, detail::fnv1a(out));
  write_file_atomically(path, out, "parameter file");
}

/// Reads every block of `path`. Throws IoError when the file is missing, truncated, of another format or
/// version, when its checksum does not match its contents, or when two blocks share a name.
inline std::vector<ParameterBlock> read_parameter_file(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    throw IoError(message("cannot read parameter file '", path, "': it is a directory"));
  }
  std::ifstream file(path, std::ios::binary);
  if (!file) throw IoError(message("cannot open parameter file '", path, "'"));
  std::string bytes;
  try {
    bytes.assign(std::istreambuf_iterator<char>(file), std::istreambuf_iterator<char>());
  } catch (const std::ios_base::failure& e) {  // libstdc++'s filebuf throws on a read error (EISDIR, EIO)
    throw IoError(message("cannot read parameter file '", path, "': ", e.what()));
  }
  if (file.bad()) throw IoError(message("cannot read parameter file '", path, "' (read error)"));
  if (bytes.size() < 8 + 4 + 4 + 8 || bytes.compare(0, 8, "DIALPARM") != 0) {
    throw IoError(message("'", path, "' is not a dial parameter file (bad magic or too short: ", bytes.size(),
                          " bytes)"));
  }
  std::uint64_t stored = 0;
  std::memcpy(&stored, bytes.data() + bytes.size() - 8, 8);
  const std::uint64_t actual = detail::fnv1a(bytes.substr(0, bytes.size() - 8));
  if (stored != actual) {
    throw IoError(message("parameter file '", path, "' is corrupt: checksum ", actual, " does not match the stored ",
                          stored));
  }
  const std::string body = bytes.substr(0, bytes.size() - 8);
  detail::Reader r{body, 8, path};
  const auto version = r.get<std::uint32_t>("the version");
  if (version != kParameterFileVersion) {
    throw IoError(message("parameter file '", path, "' has format version ", version, ", this build reads version ",
                          kParameterFileVersion));
  }
  const auto count = r.get<std::uint32_t>("the block count");
  std::vector<ParameterBlock> blocks;
  std::set<std::string> names;
  for (std::uint32_t b = 0; b < count; ++b) {
    const auto length = r.get<std::uint32_t>("a block name length");
    if (body.size() - r.pos < length) throw IoError(message("parameter file '", path, "' is truncated in block ", b));
    ParameterBlock block{body.substr(r.pos, length), {}};
    r.pos += length;
    if (!names.insert(block.name).second) {
      throw IoError(message("parameter file '", path, "' holds block '", block.name, "' twice (block ", b,
                            " repeats an earlier name)"));
    }
    const auto n = r.get<std::uint64_t>("a block size");
    if ((body.size() - r.pos) / 8 < n) {
      throw IoError(message("parameter file '", path, "' block '", block.name, "' claims ", n,
                            " values, more than the file holds"));
    }
    block.values.resize(static_cast<std::size_t>(n));
    if (n > 0) std::memcpy(block.values.data(), body.data() + r.pos, static_cast<std::size_t>(n) * 8);
    r.pos += static_cast<std::size_t>(n) * 8;
    blocks.push_back(std::move(block));
  }
  if (r.pos != body.size()) {
    throw IoError(message("parameter file '", path, "' has ", body.size() - r.pos, " unexpected trailing bytes"));
  }
  return blocks;
}

namespace detail {

inline std::vector<double> layout_block(const MlpLayout& layout) {
  std::vector<double> v;
  for (Index w : layout.widths()) v.push_back(static_cast<double>(w));
  for (Activation a : layout.activations()) v.push_back(static_cast<double>(static_cast<int>(a)));
  return v;
}
template <class Derived>
std::vector<double> to_block(const Eigen::DenseBase<Derived>& x) {
  std::vector<double> v(static_cast<std::size_t>(x.size()));
  for (Index i = 0; i < x.size(); ++i) v[static_cast<std::size_t>(i)] = static_cast<double>(x.derived()(i));
  return v;
}
inline const ParameterBlock& find_block(const std::vector<ParameterBlock>& blocks, const std::string& name,
                                        const std::string& path) {
  for (const auto& b : blocks) {
    if (b.name == name) return b;
  }
  throw IoError(message("parameter file '", path, "' has no block '", name, "'"));
}
/// Throws IoError unless `parameters` holds exactly the parameter count of an MLP with the widths of `layout`, a
/// layout block (L + 1 widths, then L activations) whose widths the caller has checked: whole numbers in [1, 1e9).
/// The count is computed without allocating and with overflow checked, so a loader refuses a huge layout with a
/// small parameter block before it builds (allocates and initialises) a network of that layout.
inline void check_parameter_count(const ParameterBlock& parameters, const std::vector<double>& layout,
                                  const std::string& path) {
  const std::size_t widths = (layout.size() + 1) / 2;
  Index expected = 0;
  bool overflow = false;
  for (std::size_t l = 1; l < widths && !overflow; ++l) {
    overflow = !MlpLayout::add_layer_parameters(expected, static_cast<Index>(layout[l - 1]),
                                                static_cast<Index>(layout[l]));
  }
  if (overflow || static_cast<Index>(parameters.values.size()) != expected) {
    throw IoError(message("parameter file '", path, "' block '", parameters.name, "' has ", parameters.values.size(),
                          " values, its layout needs ",
                          overflow ? std::string("more than 2^63") : std::to_string(expected)));
  }
}
/// Copies a block into `out`; IoError naming the entry when its size differs, an entry is not finite or does
/// not fit the network's scalar type, or (with `positive`) an entry is not > 0 once converted.
template <class Derived>
void from_block(const ParameterBlock& block, const Eigen::DenseBase<Derived>& out_, const std::string& path,
                bool positive = false) {
  using Scalar = typename Derived::Scalar;
  auto& out = const_cast<Eigen::DenseBase<Derived>&>(out_).derived();
  if (static_cast<Index>(block.values.size()) != out.size()) {
    throw IoError(message("parameter file '", path, "' block '", block.name, "' has ", block.values.size(),
                          " values, the network expects ", out.size()));
  }
  constexpr double scalar_max = static_cast<double>(std::numeric_limits<Scalar>::max());
  for (Index i = 0; i < out.size(); ++i) {
    const double v = block.values[static_cast<std::size_t>(i)];
    if (!std::isfinite(v)) {
      throw IoError(message("parameter file '", path, "' block '", block.name, "' entry ", i, " is ", v));
    }
    if (std::abs(v) > scalar_max) {
      throw IoError(message("parameter file '", path, "' block '", block.name, "' entry ", i, " is ", v,
                            ", outside the range of the network's scalar type (max ", scalar_max, ")"));
    }
    const Scalar s = static_cast<Scalar>(v);
    if (positive && !(s > Scalar(0))) {
      throw IoError(message("parameter file '", path, "' block '", block.name, "' entry ", i, " is ", v,
                            ", it must be positive", v > 0.0 ? " (it rounds to 0 in the network's scalar type)" : ""));
    }
    out(i) = s;
  }
}
inline void check_block_equals(const ParameterBlock& block, const std::vector<double>& expected,
                               const std::string& path, const char* what) {
  if (block.values != expected) {
    throw IoError(message("parameter file '", path, "' holds a ", what, " that differs from the network's"));
  }
}

/// The action box of a file against `policy`'s. The file stores the box as the saving policy's scalar type
/// computes it (mid -+ half in that type), and a file may be loaded into a policy of the other precision, so:
/// - a file saved by a policy of the same scalar type and box matches exactly (compared exactly);
/// - a double policy recomputes exactly what a float policy of its box stores (float(mid) -+ float(half) in
///   float) and compares that exactly too;
/// - a float policy cannot recompute a double policy's box (it only holds mid and half rounded to float), so a
///   double file is compared with a tolerance of 2 epsilons of Scalar times max(|low|, |high|) per entry (plus
///   2 denorm_min): rounding mid and half to float and the float sum move each bound by at most about one
///   epsilon of that, and a box closer than that is the same box to a float policy. This replaces the former
///   blanket 1e-6 relative tolerance, which let any double box within 1e-6 pass for another.
template <class Scalar>
void check_action_box(const ParameterBlock& stored, const GaussianPolicy<Scalar>& policy, const std::string& path) {
  const Vector low = policy.action_low(), high = policy.action_high();
  const Index d = low.size();
  require<IoError>(static_cast<Index>(stored.values.size()) == 2 * d, "parameter file '", path,
                   "' holds an action box of another dimension (", stored.values.size(), " values, expected ", 2 * d,
                   ")");
  for (Index i = 0; i < 2 * d; ++i) {
    const Index j = i % d;
    const bool is_low = i < d;
    const double v = stored.values[static_cast<std::size_t>(i)], own = is_low ? low(j) : high(j);
    bool ok = v == own;
    if (!ok) {
      if constexpr (std::is_same_v<Scalar, double>) {  // what a float policy of this box stores
        const float mid = static_cast<float>(policy.action_mid()(j));
        const float half = static_cast<float>(policy.action_half()(j));
        ok = v == static_cast<double>(is_low ? mid - half : mid + half);
      } else {
        const double epsilon = static_cast<double>(std::numeric_limits<Scalar>::epsilon());
        const double tiny = static_cast<double>(std::numeric_limits<Scalar>::denorm_min());
        ok = std::abs(v - own) <= 2.0 * epsilon * std::max(std::abs(low(j)), std::abs(high(j))) + 2.0 * tiny;
      }
    }
    require<IoError>(ok, "parameter file '", path, "' holds another action box (", is_low ? "low" : "high",
                     " entry ", j, ": ", v, " vs ", own, ")");
  }
}

}  // namespace detail

/// Saves a Gaussian policy: blocks "policy.layout", "policy.action_box", "policy.parameters",
/// "policy.input_shift", "policy.input_inv_scale".
template <class Scalar>
void save_parameters(const std::string& path, const GaussianPolicy<Scalar>& policy) {
  std::vector<double> box = detail::to_block(policy.action_low());
  const auto high = detail::to_block(policy.action_high());
  box.insert(box.end(), high.begin(), high.end());
  write_parameter_file(path, {{"policy.layout", detail::layout_block(policy.layout())},
                              {"policy.action_box", box},
                              {"policy.parameters", detail::to_block(policy.parameters())},
                              {"policy.input_shift", detail::to_block(policy.input_normalization().shift)},
                              {"policy.input_inv_scale", detail::to_block(policy.input_normalization().inv_scale)}});
}

/// Loads parameters saved by save_parameters into a policy of the same architecture and action box; throws
/// IoError otherwise (and leaves `policy` unchanged).
template <class Scalar>
void load_parameters(const std::string& path, GaussianPolicy<Scalar>& policy) {
  const auto blocks = read_parameter_file(path);
  detail::check_block_equals(detail::find_block(blocks, "policy.layout", path), detail::layout_block(policy.layout()),
                             path, "policy layout");
  detail::check_action_box(detail::find_block(blocks, "policy.action_box", path), policy, path);
  GaussianPolicy<Scalar> copy = policy;
  detail::from_block(detail::find_block(blocks, "policy.parameters", path), copy.parameters(), path);
  detail::from_block(detail::find_block(blocks, "policy.input_shift", path), copy.input_normalization().shift, path);
  detail::from_block(detail::find_block(blocks, "policy.input_inv_scale", path), copy.input_normalization().inv_scale,
                     path, true);
  policy = std::move(copy);
}

/// Saves a value function: blocks "value.layout", "value.parameters", "value.input_shift", "value.input_inv_scale".
template <class Scalar>
void save_parameters(const std::string& path, const ValueFunction<Scalar>& value) {
  write_parameter_file(path, {{"value.layout", detail::layout_block(value.layout())},
                              {"value.parameters", detail::to_block(value.parameters())},
                              {"value.input_shift", detail::to_block(value.input_normalization().shift)},
                              {"value.input_inv_scale", detail::to_block(value.input_normalization().inv_scale)}});
}

/// Loads a value function saved by save_parameters (same architecture required; IoError otherwise).
template <class Scalar>
void load_parameters(const std::string& path, ValueFunction<Scalar>& value) {
  const auto blocks = read_parameter_file(path);
  detail::check_block_equals(detail::find_block(blocks, "value.layout", path), detail::layout_block(value.layout()),
                             path, "value layout");
  ValueFunction<Scalar> copy = value;
  detail::from_block(detail::find_block(blocks, "value.parameters", path), copy.parameters(), path);
  detail::from_block(detail::find_block(blocks, "value.input_shift", path), copy.input_normalization().shift, path);
  detail::from_block(detail::find_block(blocks, "value.input_inv_scale", path), copy.input_normalization().inv_scale,
                     path, true);
  value = std::move(copy);
}

}  // namespace dial::nn
