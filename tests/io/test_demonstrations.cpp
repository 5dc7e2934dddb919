// Tests of the HDF5 demonstration files: bit-exact round trips, Minari's layout, and every malformed-file case.
// Reference: DESIGN.md 4.5; Minari dataset standards. The layout is also read by h5py when python3-h5py exists.
#include <catch2/catch.hpp>

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <fcntl.h>
#include <unistd.h>

#include "dial/core/random.hpp"
#include "dial/io/demonstrations.hpp"
#include "sanitizers.hpp"
#include "temp_path.hpp"

using Catch::Matchers::Contains;
using dial::Index;
using dial::Matrix;
using dial::Trajectory;
using dial_test::TempPath;
namespace io = dial::io;

#ifdef DIAL_TEST_ASAN
// libhdf5 1.10.8 does not free everything it allocated on its way out of some corrupt files (the single-byte
// corruption test below): LeakSanitizer reports those as leaks of the process. Only stacks through libhdf5 are
// suppressed; a leak of dial's own allocations still fails the test.
extern "C" const char* __lsan_default_suppressions() { return "leak:libhdf5\n"; }
#endif

namespace {

Trajectory make_trajectory(Index steps, Index obs_dim, Index act_dim, Index costs, Index features, dial::Generator& gen,
                           bool terminated) {
  Trajectory t;
  t.observations.resize(steps + 1, obs_dim);
  t.actions.resize(steps, act_dim);
  t.rewards.resize(steps);
  t.costs.resize(steps, costs);
  t.features.resize(steps, features);
  for (Index i = 0; i < t.observations.size(); ++i) t.observations.data()[i] = gen.normal();
  for (Index i = 0; i < t.actions.size(); ++i) t.actions.data()[i] = gen.uniform(-1.0, 1.0);
  for (Index i = 0; i < steps; ++i) t.rewards(i) = gen.normal() / 3.0;
  for (Index i = 0; i < t.costs.size(); ++i) t.costs.data()[i] = gen.uniform() < 0.3 ? 1.0 : 0.0;
  for (Index i = 0; i < t.features.size(); ++i) t.features.data()[i] = gen.uniform();
  t.terminations.assign(static_cast<std::size_t>(steps), 0);
  t.truncations.assign(static_cast<std::size_t>(steps), 0);
  (terminated ? t.terminations : t.truncations).back() = 1;
  return t;
}

std::vector<Trajectory> sample_demonstrations(Index features = 3, Index costs = 2) {
  dial::Generator gen(11);
  return {make_trajectory(5, 4, 2, costs, features, gen, true),
          make_trajectory(9, 4, 2, costs, features, gen, false),
          make_trajectory(1, 4, 2, costs, features, gen, true)};
}

void require_same(const Trajectory& a, const Trajectory& b) {
  REQUIRE(a.length() == b.length());
  CHECK(a.observations == b.observations);  // bit-exact
  CHECK(a.actions == b.actions);
  CHECK(a.rewards == b.rewards);
  CHECK(a.costs == b.costs);
  CHECK(a.terminations == b.terminations);
  CHECK(a.truncations == b.truncations);
  CHECK(a.features.cols() == b.features.cols());
  if (a.features.cols() > 0) CHECK(a.features == b.features);
}

/// Number of HDF5 objects (files, groups, datasets, types, attributes) still open in the process.
ssize_t open_hdf5_objects() { return H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL); }

/// Edits a file with the raw HDF5 API (to build malformed files); `edit` receives the open file.
template <class F>
void edit_file(const std::string& path, F&& edit) {
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  REQUIRE(file >= 0);
  edit(file);
  REQUIRE(H5Fclose(file) >= 0);
}

void replace_dataset(hid_t file, const std::string& name, const std::vector<hsize_t>& dims, hid_t type, const void* data) {
  REQUIRE(H5Ldelete(file, name.c_str(), H5P_DEFAULT) >= 0);
  const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  const hid_t dataset = H5Dcreate2(file, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  REQUIRE(dataset >= 0);
  REQUIRE(H5Dwrite(dataset, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0);
  H5Dclose(dataset);
  H5Sclose(space);
}

/// Replaces (or creates) attribute `name` of `object` with one of shape `dims` (empty: a scalar).
void replace_attribute(hid_t object, const char* name, const std::vector<hsize_t>& dims, hid_t type, const void* data) {
  if (H5Aexists(object, name) > 0) REQUIRE(H5Adelete(object, name) >= 0);
  const hid_t space = dims.empty() ? H5Screate(H5S_SCALAR)
                                   : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  const hid_t attribute = H5Acreate2(object, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
  REQUIRE(attribute >= 0);
  REQUIRE(H5Awrite(attribute, type, data) >= 0);
  H5Aclose(attribute);
  H5Sclose(space);
}

/// Replaces dataset `name` with a chunked one of shape `dims` whose data are never written.
void replace_with_unwritten(hid_t file, const std::string& name, const std::vector<hsize_t>& dims) {
  REQUIRE(H5Ldelete(file, name.c_str(), H5P_DEFAULT) >= 0);
  const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  const hid_t creation = H5Pcreate(H5P_DATASET_CREATE);
  std::vector<hsize_t> chunk(dims.size(), 1);
  chunk[0] = std::min<hsize_t>(dims[0], 1024);
  REQUIRE(H5Pset_chunk(creation, static_cast<int>(chunk.size()), chunk.data()) >= 0);
  const hid_t dataset = H5Dcreate2(file, name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT, creation, H5P_DEFAULT);
  REQUIRE(dataset >= 0);
  H5Dclose(dataset);
  H5Pclose(creation);
  H5Sclose(space);
}

/// Replaces dataset `name` with a chunked copy of `data` (chunks of `chunk_rows` rows, gzip level 4 when `gzip`), as
/// h5py writes with `chunks=` or `compression="gzip"`; only the first `written_rows` rows are written (all: -1).
void replace_with_chunked(hid_t file, const std::string& name, const Matrix& data, hsize_t chunk_rows, bool gzip,
                          Index written_rows = -1) {
  REQUIRE(H5Ldelete(file, name.c_str(), H5P_DEFAULT) >= 0);
  const std::array<hsize_t, 2> dims{static_cast<hsize_t>(data.rows()), static_cast<hsize_t>(data.cols())};
  const std::array<hsize_t, 2> chunk{chunk_rows, dims[1]};
  const hid_t space = H5Screate_simple(2, dims.data(), nullptr);
  const hid_t creation = H5Pcreate(H5P_DATASET_CREATE);
  REQUIRE(H5Pset_chunk(creation, 2, chunk.data()) >= 0);
  if (gzip) REQUIRE(H5Pset_deflate(creation, 4) >= 0);
  const hid_t dataset = H5Dcreate2(file, name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT, creation, H5P_DEFAULT);
  REQUIRE(dataset >= 0);
  if (written_rows < 0) {
    REQUIRE(H5Dwrite(dataset, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) >= 0);
  } else {
    const std::array<hsize_t, 2> start{0, 0}, count{static_cast<hsize_t>(written_rows), dims[1]};
    const hid_t memory = H5Screate_simple(2, count.data(), nullptr);
    REQUIRE(H5Sselect_hyperslab(space, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr) >= 0);
    REQUIRE(H5Dwrite(dataset, H5T_NATIVE_DOUBLE, memory, space, H5P_DEFAULT, data.data()) >= 0);
    H5Sclose(memory);
  }
  H5Dclose(dataset);
  H5Pclose(creation);
  H5Sclose(space);
}

std::string bytes_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace

TEST_CASE("demonstrations round-trip bit-exactly with their metadata", "[io]") {
  TempPath file(".hdf5");
  const auto demos = sample_demonstrations();
  io::DemonstrationInfo info;
  info.environment = "MountainCar";
  info.dataset_name = "mountain_car/expert-v0";
  info.algorithm_name = "TASE (true cost)";
  info.author = "dial tests";
  info.description = "three episodes, \"quoted\" and UTF-8: \xC3\xA9";
  info.seed = 18446744073709551615ULL;
  info.episode_seeds = {1, 2, 3};
  io::save_demonstrations(file, demos, info);
  CHECK_FALSE(std::filesystem::exists(file.str() + ".partial"));
  const auto back = io::load_demonstrations(file);
  REQUIRE(back.size() == 3);
  for (std::size_t e = 0; e < 3; ++e) require_same(demos[e], back[e]);
  const auto read_info = io::load_demonstration_info(file);
  CHECK(read_info.environment == info.environment);
  CHECK(read_info.dataset_name == info.dataset_name);
  CHECK(read_info.algorithm_name == info.algorithm_name);
  CHECK(read_info.author == info.author);
  CHECK(read_info.description == info.description);
  CHECK(read_info.seed == info.seed);
  CHECK(read_info.episode_seeds == info.episode_seeds);
  CHECK(open_hdf5_objects() == 0);

  // Without features and with one constraint; a second save replaces the file.
  // (The classic environments' files: one cost column.)
  const auto plain = sample_demonstrations(0, 1);
  io::save_demonstrations(file, plain);
  const auto plain_back = io::load_demonstrations(file);
  REQUIRE(plain_back.size() == 3);
  for (std::size_t e = 0; e < 3; ++e) {
    CHECK(plain_back[e].costs.cols() == 1);
    require_same(plain[e], plain_back[e]);
  }
  CHECK(io::load_demonstration_info(file).episode_seeds.empty());
  CHECK(open_hdf5_objects() == 0);

  // Twelve episodes come back in the order of their ids (episode_10 after episode_9, not after episode_1).
  dial::Generator gen(12);
  std::vector<Trajectory> twelve;
  for (Index e = 0; e < 12; ++e) twelve.push_back(make_trajectory(e + 1, 2, 1, 1, 0, gen, false));
  io::save_demonstrations(file, twelve);
  const auto twelve_back = io::load_demonstrations(file);
  REQUIRE(twelve_back.size() == 12);
  for (std::size_t e = 0; e < 12; ++e) {
    INFO("episode " << e);
    require_same(twelve[e], twelve_back[e]);
  }

  // Episode seeds are all or nothing: an episode without its seed empties the list.
  info.episode_seeds = {7, 8, 9};
  io::save_demonstrations(file, demos, info);
  edit_file(file, [](hid_t f) { REQUIRE(H5Adelete_by_name(f, "episode_1", "seed", H5P_DEFAULT) >= 0); });
  CHECK(io::load_demonstration_info(file).episode_seeds.empty());
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("the same demonstrations make the same file, byte for byte, at any time", "[io]") {
  // HDF5 stamps each object with its creation time unless told not to; the stamps have a resolution of one
  // second, so the second file is written more than a second after the first.
  TempPath first(".hdf5"), second(".hdf5");
  const auto demos = sample_demonstrations();
  io::DemonstrationInfo info;
  info.environment = "MountainCar";
  info.episode_seeds = {4, 5, 6};
  io::save_demonstrations(first, demos, info);
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  io::save_demonstrations(second, demos, info);
  const std::string a = bytes_of(first), b = bytes_of(second);
  REQUIRE(a.size() > 0);
  REQUIRE(a.size() == b.size());
  const auto first_difference = std::mismatch(a.begin(), a.end(), b.begin()).first - a.begin();
  CHECK(first_difference == static_cast<std::ptrdiff_t>(a.size()));  // no byte differs
}

TEST_CASE("demonstration files follow Minari's layout", "[io]") {
  TempPath file(".hdf5");
  const auto demos = sample_demonstrations();
  io::save_demonstrations(file, demos);
  const hid_t f = H5Fopen(file.str().c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  REQUIRE(f >= 0);
  auto int_attribute = [](hid_t object, const char* name) {
    std::int64_t v = -1;
    const hid_t a = H5Aopen(object, name, H5P_DEFAULT);
    REQUIRE(a >= 0);
    REQUIRE(H5Aread(a, H5T_NATIVE_INT64, &v) >= 0);
    H5Aclose(a);
    return v;
  };
  CHECK(int_attribute(f, "total_episodes") == 3);
  CHECK(int_attribute(f, "total_steps") == 15);
  for (const char* name : {"flattened_observation", "flattened_action", "dataset_name", "algorithm_name", "author",
                           "environment", "description", "seed", "dial_format_version"}) {
    INFO(name);
    CHECK(H5Aexists(f, name) > 0);
  }
  const hid_t g = H5Gopen2(f, "episode_1", H5P_DEFAULT);
  REQUIRE(g >= 0);
  CHECK(int_attribute(g, "id") == 1);
  CHECK(int_attribute(g, "total_steps") == 9);
  auto shape = [&](const char* name) {
    const hid_t d = H5Dopen2(g, name, H5P_DEFAULT);
    REQUIRE(d >= 0);
    const hid_t s = H5Dget_space(d);
    hsize_t dims[2] = {0, 0};
    const int rank = H5Sget_simple_extent_dims(s, dims, nullptr);
    H5Sclose(s);
    H5Dclose(d);
    return std::vector<hsize_t>(dims, dims + rank);
  };
  CHECK(shape("observations") == std::vector<hsize_t>{10, 4});
  CHECK(shape("actions") == std::vector<hsize_t>{9, 2});
  CHECK(shape("rewards") == std::vector<hsize_t>{9});
  CHECK(shape("costs") == std::vector<hsize_t>{9, 2});
  CHECK(shape("terminations") == std::vector<hsize_t>{9});
  CHECK(shape("truncations") == std::vector<hsize_t>{9});
  CHECK(shape("features") == std::vector<hsize_t>{9, 3});
  // Flags are h5py booleans: an 8-bit enum with members FALSE = 0 and TRUE = 1.
  const hid_t d = H5Dopen2(g, "terminations", H5P_DEFAULT);
  const hid_t t = H5Dget_type(d);
  CHECK(H5Tget_class(t) == H5T_ENUM);
  CHECK(H5Tget_size(t) == 1);
  char member[8] = {};
  const std::int8_t one = 1;
  REQUIRE(H5Tenum_nameof(t, &one, member, sizeof member) >= 0);
  CHECK(std::string(member) == "TRUE");
  H5Tclose(t);
  H5Dclose(d);
  // Minari's reward statistics: max, min, mean, the population std (numpy's np.std) and the sum.
  const hid_t r = H5Dopen2(g, "rewards", H5P_DEFAULT);
  auto double_attribute = [&](const char* name) {
    double v = 0.0;
    const hid_t a = H5Aopen(r, name, H5P_DEFAULT);
    REQUIRE(a >= 0);
    REQUIRE(H5Aread(a, H5T_NATIVE_DOUBLE, &v) >= 0);
    H5Aclose(a);
    return v;
  };
  const auto& rewards = demos[1].rewards;
  double sum = 0.0, high = -INFINITY, low = INFINITY;
  for (const double x : rewards) {
    sum += x;
    high = std::max(high, x);
    low = std::min(low, x);
  }
  const double mean = sum / static_cast<double>(rewards.size());
  double squares = 0.0;
  for (const double x : rewards) squares += (x - mean) * (x - mean);
  CHECK(double_attribute("sum") == Approx(sum).epsilon(1e-15));
  CHECK(double_attribute("max") == high);
  CHECK(double_attribute("min") == low);
  CHECK(double_attribute("mean") == Approx(mean).epsilon(1e-14));
  CHECK(double_attribute("std") == Approx(std::sqrt(squares / static_cast<double>(rewards.size()))).epsilon(1e-14));
  H5Dclose(r);
  H5Gclose(g);
  H5Fclose(f);
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("h5py opens demonstration files as documented in docs/io.md", "[io]") {
#ifndef DIAL_TEST_H5PY_PYTHON
  WARN("python3-h5py not found at configure time: the h5py read is skipped (apt-get install python3-h5py)");
#else
  TempPath file(".hdf5"), script(".py");
  const auto demos = sample_demonstrations();
  io::DemonstrationInfo info;
  info.environment = "CartPole";
  io::save_demonstrations(file, demos, info);
  std::ofstream(script.str()) << "import sys, h5py, numpy as np\n"
                                 "with h5py.File(sys.argv[1], 'r') as f:\n"
                                 "    assert f.attrs['total_episodes'] == 3\n"
                                 "    assert f.attrs['environment'] == 'CartPole'\n"
                                 "    ep = f['episode_1']\n"
                                 "    obs, act = ep['observations'][()], ep['actions'][()]\n"
                                 "    assert obs.shape == (10, 4) and act.shape == (9, 2)\n"
                                 "    assert ep['terminations'].dtype == np.bool_\n"
                                 "    assert ep['truncations'][-1] and not ep['terminations'][()].any()\n"
                                 "    assert ep['costs'].shape == (9, 2) and ep['rewards'].shape == (9,)\n"
                                 "    print(repr(float(ep['rewards'][()].sum())))\n";
  const std::string command = std::string(DIAL_TEST_H5PY_PYTHON) + " " + script.str() + " " + file.str();
  std::FILE* pipe = ::popen(command.c_str(), "r");
  REQUIRE(pipe != nullptr);
  char line[128] = {};
  const bool got = std::fgets(line, sizeof line, pipe) != nullptr;
  CHECK(::pclose(pipe) == 0);
  REQUIRE(got);
  CHECK(std::stod(line) == Approx(demos[1].rewards.sum()).epsilon(1e-14));
#endif
}

TEST_CASE("missing, empty, corrupt and truncated files raise IoError naming the file", "[io]") {
  TempPath file(".hdf5"), copy(".hdf5");
  CHECK_THROWS_AS(io::load_demonstrations(file), dial::IoError);
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains(file.str()) && Contains("does not exist"));
  const std::string directory = std::filesystem::temp_directory_path().string();
  CHECK_THROWS_WITH(io::load_demonstrations(directory), Contains(directory) && Contains("is not a file"));
  write_bytes(file, "");
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains(file.str()) && Contains("is empty"));
  write_bytes(file, std::string(4096, 'x'));
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains(file.str()) && Contains("not an HDF5 file"));
  CHECK_THROWS_WITH(io::load_demonstration_info(file), Contains("not an HDF5 file"));

  io::save_demonstrations(file, sample_demonstrations());
  const std::string bytes = bytes_of(file);
  REQUIRE(bytes.size() > 1000);
  for (std::size_t keep : {bytes.size() / 2, bytes.size() - 1, std::size_t{600}}) {
    INFO("truncated to " << keep << " of " << bytes.size() << " bytes");
    write_bytes(copy, bytes.substr(0, keep));
    CHECK_THROWS_AS(io::load_demonstrations(copy), dial::IoError);
    CHECK_THROWS_WITH(io::load_demonstrations(copy), Contains(copy.str()) && Contains("truncated"));
  }
  // A corrupt superblock (signature intact, the rest overwritten).
  std::string corrupt = bytes;
  for (std::size_t i = 8; i < 200; ++i) corrupt[i] = static_cast<char>(0xA5);
  write_bytes(copy, corrupt);
  CHECK_THROWS_AS(io::load_demonstrations(copy), dial::IoError);
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("every single corrupt byte of a file save_demonstrations wrote raises IoError", "[io]") {
  // save_demonstrations writes the HDF5 1.10 file format, whose metadata carry checksums, and a Fletcher-32
  // checksum on every dataset's chunks. Without them (the 1.8 default format), single corrupt bytes of such a file
  // made libhdf5 1.10.8 crash (SIGSEGV), hang, or return other numbers than were written. Here each byte in turn
  // is XOR-ed with 0x5A: load_demonstrations must raise IoError or return exactly what was saved (a byte no reader
  // looks at may change nothing), never other data. load_demonstration_info likewise, except for the bytes of the
  // global heap collection ("GCOL"), which holds the characters of the text attributes: HDF5 has no checksum for
  // it in any format version, and a corrupt byte there can still hang libhdf5 (docs/io.md, "Corrupt files").
  dial::Generator gen(5);
  const std::vector<Trajectory> demos{make_trajectory(3, 2, 1, 1, 1, gen, true),
                                      make_trajectory(2, 2, 1, 1, 1, gen, false)};
  io::DemonstrationInfo info;
  info.environment = "Flip";
  info.seed = 77;
  info.episode_seeds = {3, 4};
  TempPath file(".hdf5"), copy(".hdf5");
  io::save_demonstrations(file, demos, info);
  const std::string bytes = bytes_of(file);
  REQUIRE(bytes.size() > 4000);
  // The global heap collection: signature, version and 3 reserved bytes, then its size (8 bytes, little-endian).
  const std::size_t heap = bytes.find("GCOL");
  REQUIRE(heap != std::string::npos);
  REQUIRE(bytes.find("GCOL", heap + 1) == std::string::npos);
  REQUIRE(heap + 16 <= bytes.size());
  std::uint64_t heap_size = 0;
  for (int b = 7; b >= 0; --b) {
    heap_size = heap_size << 8 | static_cast<unsigned char>(bytes[heap + 8 + static_cast<std::size_t>(b)]);
  }
  REQUIRE(heap_size >= 16);
  REQUIRE(heap_size <= bytes.size() - heap);
  const auto in_heap = [&](std::size_t i) { return i >= heap && i - heap < heap_size; };

  const auto same_trajectories = [&](const std::vector<Trajectory>& back) {
    if (back.size() != demos.size()) return false;
    for (std::size_t e = 0; e < demos.size(); ++e) {
      const Trajectory &a = back[e], &b = demos[e];
      if (a.observations != b.observations || a.actions != b.actions || a.rewards != b.rewards ||
          a.costs != b.costs || a.features != b.features || a.terminations != b.terminations ||
          a.truncations != b.truncations) {
        return false;
      }
    }
    return true;
  };
#ifdef DIAL_TEST_ASAN
  const std::size_t stride = 7;  // every 7th byte: 19 s under ASan + UBSan, where the whole file would take 2 min
#else
  const std::size_t stride = 1;
#endif
  std::size_t rejected = 0, unchanged = 0, wrong = 0, first_wrong = bytes.size();
  for (std::size_t i = 0; i < bytes.size(); i += stride) {
    std::string corrupt = bytes;
    corrupt[i] = static_cast<char>(corrupt[i] ^ 0x5A);
    write_bytes(copy, corrupt);
    bool same = true, failed = false;
    try {
      same = same_trajectories(io::load_demonstrations(copy));
    } catch (const dial::IoError&) {
      failed = true;
    }
    if (!in_heap(i)) {
      try {
        const io::DemonstrationInfo back = io::load_demonstration_info(copy);
        same = same && back.environment == info.environment && back.seed == info.seed &&
               back.episode_seeds == info.episode_seeds && back.dataset_name == info.dataset_name;
      } catch (const dial::IoError&) {
        failed = true;
      }
    }
    if (!same) {
      ++wrong;
      first_wrong = std::min(first_wrong, i);
    } else {
      ++(failed ? rejected : unchanged);
    }
  }
  INFO(bytes.size() << " bytes (global heap: " << heap_size << " at " << heap << "): " << rejected
                    << " raise IoError, " << unchanged << " change nothing, " << wrong
                    << " read back other values (the first at byte " << first_wrong << ")");
  CHECK(wrong == 0);
  CHECK(rejected > (bytes.size() - heap_size) / 2 / stride);
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("files of the wrong layout raise IoError naming the episode and the dataset", "[io]") {
  TempPath file(".hdf5");
  const auto demos = sample_demonstrations();
  auto fresh = [&] { io::save_demonstrations(file, demos); };

  fresh();
  edit_file(file, [](hid_t f) { REQUIRE(H5Ldelete(f, "episode_1/actions", H5P_DEFAULT) >= 0); });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains(file.str()) && Contains("episode_1") &&
                                                       Contains("missing dataset 'actions'"));
  fresh();
  edit_file(file, [](hid_t f) { REQUIRE(H5Ldelete(f, "episode_2/costs", H5P_DEFAULT) >= 0); });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_2") && Contains("missing dataset 'costs'"));

  // Features for every episode or for none: a later episode with features, the first without.
  io::save_demonstrations(file, sample_demonstrations(0, 2));
  edit_file(file, [](hid_t f) {
    const std::vector<double> x(9 * 2, 0.5);
    const hsize_t dims[2] = {9, 2};
    const hid_t space = H5Screate_simple(2, dims, nullptr);
    const hid_t dataset =
        H5Dcreate2(f, "episode_1/features", H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(dataset >= 0);
    REQUIRE(H5Dwrite(dataset, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, x.data()) >= 0);
    H5Dclose(dataset);
    H5Sclose(space);
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file),
                    Contains("episode_1") && Contains("has a features dataset, the first episode has none"));

  fresh();  // rewards one row short
  edit_file(file, [](hid_t f) {
    const std::vector<double> r(4, 0.5);
    replace_dataset(f, "episode_0/rewards", {4}, H5T_NATIVE_DOUBLE, r.data());
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_0/rewards") && Contains("has 4 rows, expected 5"));

  fresh();  // observations without the extra final row
  edit_file(file, [](hid_t f) {
    const std::vector<double> o(5 * 4, 0.0);
    replace_dataset(f, "episode_0/observations", {5, 4}, H5T_NATIVE_DOUBLE, o.data());
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_0/observations") && Contains("expected 6"));

  fresh();  // the second episode's observations are 3-dimensional, the first's 4-dimensional
  edit_file(file, [](hid_t f) {
    const std::vector<double> o(10 * 3, 0.0);
    replace_dataset(f, "episode_1/observations", {10, 3}, H5T_NATIVE_DOUBLE, o.data());
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_1/observations") && Contains("3 columns, expected 4"));

  fresh();  // actions stored as a 1-D array of strings' worth of bytes: 3-D shape
  edit_file(file, [](hid_t f) {
    const std::vector<double> a(5 * 2 * 2, 0.0);
    replace_dataset(f, "episode_0/actions", {5, 2, 2}, H5T_NATIVE_DOUBLE, a.data());
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_0/actions") && Contains("(5, 2, 2)"));

  fresh();  // a flag that is not a boolean
  edit_file(file, [](hid_t f) {
    const std::vector<std::int32_t> flags{0, 0, 2, 0, 1};
    replace_dataset(f, "episode_0/terminations", {5}, H5T_NATIVE_INT32, flags.data());
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_0/terminations") && Contains("value 2 at row 2"));

  fresh();  // a NaN in the data
  edit_file(file, [](hid_t f) {
    std::vector<double> a(5 * 2, 0.25);
    a[3] = NAN;
    replace_dataset(f, "episode_0/actions", {5, 2}, H5T_NATIVE_DOUBLE, a.data());
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_0") && Contains("finite"));

  fresh();  // an episode group removed: the root totals disagree
  edit_file(file, [](hid_t f) { REQUIRE(H5Ldelete(f, "episode_2", H5P_DEFAULT) >= 0); });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("total_episodes = 3") && Contains("2 episode groups"));

  fresh();  // the episode's own step count disagrees
  edit_file(file, [](hid_t f) {
    const hid_t g = H5Gopen2(f, "episode_1", H5P_DEFAULT);
    const hid_t a = H5Aopen(g, "total_steps", H5P_DEFAULT);
    const std::int64_t wrong = 8;
    REQUIRE(H5Awrite(a, H5T_NATIVE_INT64, &wrong) >= 0);
    H5Aclose(a);
    H5Gclose(g);
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_1") && Contains("total_steps = 8"));

  // A valid HDF5 file without episodes.
  {
    const hid_t f = H5Fcreate(file.str().c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    const hid_t g = H5Gcreate2(f, "not_an_episode", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Gclose(g);
    H5Fclose(f);
  }
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains(file.str()) && Contains("no episode_<id> groups"));
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("attributes that are arrays or out of range raise IoError naming the attribute", "[io]") {
  TempPath file(".hdf5");
  io::DemonstrationInfo info;
  info.environment = "MountainCar";
  info.episode_seeds = {1, 2, 3};
  auto fresh = [&] { io::save_demonstrations(file, sample_demonstrations(), info); };

  fresh();  // an integer attribute holding 64 values (HDF5 would write all of them into one)
  edit_file(file, [](hid_t f) {
    std::vector<std::int64_t> values(64);
    for (std::size_t i = 0; i < values.size(); ++i) values[i] = static_cast<std::int64_t>(i);
    replace_attribute(f, "total_episodes", {64}, H5T_NATIVE_INT64, values.data());
  });
  CHECK_THROWS_AS(io::load_demonstrations(file), dial::IoError);
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("'total_episodes' has shape (64,)"));
  fresh();  // the same for an episode's seed
  edit_file(file, [](hid_t f) {
    const hid_t g = H5Gopen2(f, "episode_0", H5P_DEFAULT);
    std::vector<std::uint64_t> values(100, 7);
    replace_attribute(g, "seed", {100}, H5T_NATIVE_UINT64, values.data());
    H5Gclose(g);
  });
  CHECK_THROWS_WITH(io::load_demonstration_info(file), Contains("episode_0") && Contains("'seed' has shape (100,)"));

  fresh();  // 64 variable-length strings
  edit_file(file, [](hid_t f) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, H5T_VARIABLE);
    const std::vector<const char*> texts(64, "aaaaa");
    replace_attribute(f, "environment", {64}, t, texts.data());
    H5Tclose(t);
  });
  CHECK_THROWS_AS(io::load_demonstration_info(file), dial::IoError);
  CHECK_THROWS_WITH(io::load_demonstration_info(file), Contains("'environment' has shape (64,)"));
  fresh();  // 64 fixed-length strings of 8 bytes
  edit_file(file, [](hid_t f) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 8);
    const std::string texts(64 * 8, 'a');
    replace_attribute(f, "environment", {64}, t, texts.data());
    H5Tclose(t);
  });
  CHECK_THROWS_WITH(io::load_demonstration_info(file), Contains("'environment' has shape (64,)"));
  fresh();  // an ASCII variable-length string (h5py's string_dtype('ascii')) reads like a UTF-8 one
  edit_file(file, [](hid_t f) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, H5T_VARIABLE);
    H5Tset_cset(t, H5T_CSET_ASCII);
    const char* text = "asciienv";
    replace_attribute(f, "environment", {}, t, &text);
    H5Tclose(t);
  });
  CHECK(io::load_demonstration_info(file).environment == "asciienv");
  fresh();  // a one-element array is a single value
  edit_file(file, [](hid_t f) {
    const std::int64_t three = 3;
    replace_attribute(f, "total_episodes", {1}, H5T_NATIVE_INT64, &three);
  });
  CHECK(io::load_demonstrations(file).size() == 3);

  fresh();  // a negative seed is not saturated to 0
  edit_file(file, [](hid_t f) {
    const hid_t g = H5Gopen2(f, "episode_0", H5P_DEFAULT);
    const std::int64_t negative = -1;
    replace_attribute(g, "seed", {}, H5T_STD_I64LE, &negative);
    H5Gclose(g);
  });
  CHECK_THROWS_AS(io::load_demonstration_info(file), dial::IoError);
  CHECK_THROWS_WITH(io::load_demonstration_info(file), Contains("'seed' = -1 is out of range"));
  fresh();  // nor is 2^64 - 1 saturated to 2^63 - 1
  edit_file(file, [](hid_t f) {
    const std::uint64_t huge = 18446744073709551615ULL;
    replace_attribute(f, "total_steps", {}, H5T_STD_U64LE, &huge);
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("'total_steps' = 18446744073709551615 is out of range"));
  fresh();  // a small seed stored as a signed integer is fine
  edit_file(file, [](hid_t f) {
    const hid_t g = H5Gopen2(f, "episode_0", H5P_DEFAULT);
    const std::int32_t five = 5;
    replace_attribute(g, "seed", {}, H5T_STD_I32LE, &five);
    H5Gclose(g);
  });
  CHECK(io::load_demonstration_info(file).episode_seeds == std::vector<std::uint64_t>{5, 2, 3});
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("datasets that were never written, and absurd shapes, raise IoError before any allocation", "[io]") {
  TempPath file(".hdf5");
  auto fresh = [&] { io::save_demonstrations(file, sample_demonstrations()); };

  fresh();  // the right shape, but only fill values
  edit_file(file, [](hid_t f) { replace_with_unwritten(f, "episode_0/observations", {6, 4}); });
  CHECK_THROWS_AS(io::load_demonstrations(file), dial::IoError);
  CHECK_THROWS_WITH(io::load_demonstrations(file),
                    Contains("episode_0/observations: has shape (6, 4) but its data were never written"));
  fresh();
  edit_file(file, [](hid_t f) { replace_with_unwritten(f, "episode_1/truncations", {9}); });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_1/truncations") && Contains("never written"));

  fresh();  // a tiny file declaring 10^11 steps
  edit_file(file, [](hid_t f) {
    replace_with_unwritten(f, "episode_0/actions", {100000000000ULL, 2});
    replace_with_unwritten(f, "episode_0/observations", {100000000001ULL, 4});
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file),
                    Contains("episode_0/observations: has shape (100000000001, 4) but its data were never written"));
  fresh();  // more rows than memory can address
  edit_file(file, [](hid_t f) { replace_with_unwritten(f, "episode_0/actions", {1ULL << 61, 2}); });
  CHECK_THROWS_WITH(io::load_demonstrations(file),
                    Contains("episode_0/actions: has shape (2305843009213693952, 2), too large"));
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("chunked and gzip-compressed datasets load bit-exactly, partly written ones raise IoError", "[io]") {
  // h5py writes chunked datasets when asked for chunks or compression. H5Dget_space_status calls a fully written
  // one "partly allocated" when its last chunk runs past the data or a filter changed its size, so the reader
  // counts chunks instead (it rejected such files as "never fully written" before 2026-12-15).
  TempPath file(".hdf5");
  const std::vector<Trajectory> demos = sample_demonstrations();
  const Matrix& observations = demos[1].observations;  // 10 rows: chunks of 4 leave a partial last chunk
  REQUIRE(observations.rows() == 10);
  for (const bool gzip : {false, true}) {
    INFO((gzip ? "gzip" : "no filter"));
    io::save_demonstrations(file, demos);
    edit_file(file, [&](hid_t f) { replace_with_chunked(f, "episode_1/observations", observations, 4, gzip); });
    const auto back = io::load_demonstrations(file);
    REQUIRE(back.size() == demos.size());
    for (std::size_t e = 0; e < demos.size(); ++e) require_same(back[e], demos[e]);

    io::save_demonstrations(file, demos);  // two of the three chunks written
    edit_file(file, [&](hid_t f) { replace_with_chunked(f, "episode_1/observations", observations, 4, gzip, 8); });
    CHECK_THROWS_WITH(io::load_demonstrations(file),
                      Contains("episode_1/observations: has shape (10, 4) but its data were never fully written"));
  }
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("odd episode names, enums and action widths raise IoError", "[io]") {
  TempPath file(".hdf5");
  auto fresh = [&] { io::save_demonstrations(file, sample_demonstrations()); };

  fresh();  // episode_01 would be a second episode 1
  edit_file(file, [](hid_t f) {
    REQUIRE(H5Lcreate_hard(f, "episode_1", f, "episode_01", H5P_DEFAULT, H5P_DEFAULT) >= 0);
  });
  CHECK_THROWS_AS(io::load_demonstrations(file), dial::IoError);
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("'episode_01' is not a canonical episode name"));

  fresh();  // an 8-bit enum whose FALSE is 1 and TRUE is 0: the raw values are not the flags
  edit_file(file, [](hid_t f) {
    const hid_t t = H5Tenum_create(H5T_NATIVE_INT8);
    const std::int8_t one = 1, zero = 0;
    H5Tenum_insert(t, "FALSE", &one);
    H5Tenum_insert(t, "TRUE", &zero);
    const std::vector<std::int8_t> flags{1, 1, 1, 1, 0};
    replace_dataset(f, "episode_0/terminations", {5}, t, flags.data());
    H5Tclose(t);
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file),
                    Contains("episode_0/terminations: is an enum other than h5py's boolean"));

  fresh();  // actions of width 0
  edit_file(file, [](hid_t f) {
    for (const char* name : {"episode_0/actions", "episode_1/actions", "episode_2/actions"}) {
      REQUIRE(H5Ldelete(f, name, H5P_DEFAULT) >= 0);
    }
    const std::array<std::pair<const char*, int>, 3> widths{{{"episode_0/actions", 5}, {"episode_1/actions", 9},
                                                            {"episode_2/actions", 1}}};
    for (const auto& [name, rows] : widths) {
      const std::array<hsize_t, 2> dims{static_cast<hsize_t>(rows), 0};
      const hid_t space = H5Screate_simple(2, dims.data(), nullptr);
      const hid_t d = H5Dcreate2(f, name, H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      REQUIRE(d >= 0);
      H5Dclose(d);
      H5Sclose(space);
    }
  });
  CHECK_THROWS_WITH(io::load_demonstrations(file), Contains("episode_0/actions: has 0 columns"));
  auto demos = sample_demonstrations();
  for (auto& t : demos) t.actions.resize(t.length(), 0);
  CHECK_THROWS_AS(io::save_demonstrations(file, demos), dial::DimensionError);
  CHECK(open_hdf5_objects() == 0);
}

TEST_CASE("HDF5's own error printing is silenced", "[io]") {
  TempPath file(".hdf5"), captured(".txt");
  io::save_demonstrations(file, sample_demonstrations());
  edit_file(file, [](hid_t f) { REQUIRE(H5Ldelete(f, "episode_0/actions", H5P_DEFAULT) >= 0); });
  std::fflush(stderr);
  const int saved = ::dup(2);
  const int sink = ::open(captured.str().c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  REQUIRE(saved >= 0);
  REQUIRE(sink >= 0);
  ::dup2(sink, 2);
  bool threw = false;
  try {
    (void)io::load_demonstrations(file);
  } catch (const dial::IoError&) {
    threw = true;
  }
  std::fflush(stderr);
  ::dup2(saved, 2);
  ::close(saved);
  ::close(sink);
  CHECK(threw);
  CHECK(bytes_of(captured).empty());
}

TEST_CASE("save_demonstrations validates its input and leaves no partial file", "[io]") {
  TempPath file(".hdf5");
  CHECK_THROWS_AS(io::save_demonstrations(file, {}), dial::InvalidArgument);
  auto demos = sample_demonstrations();
  demos[1].actions.conservativeResizeLike(Matrix::Zero(demos[1].actions.rows(), 3));  // new entries 0
  CHECK_THROWS_AS(io::save_demonstrations(file, demos), dial::DimensionError);
  demos = sample_demonstrations();
  demos[2].rewards.resize(4);
  CHECK_THROWS_WITH(io::save_demonstrations(file, demos), Contains("trajectory 2"));
  demos = sample_demonstrations();
  demos[0].observations(0, 0) = NAN;
  CHECK_THROWS_WITH(io::save_demonstrations(file, demos), Contains("trajectory 0") && Contains("finite"));
  // A 0 x 3 feature matrix for 5 steps passed as "no features", then reached HDF5 with a null data pointer
  // (and RolloutBuffer::append copied from it); 5 x 0 and 0 x 0 are "no features".
  demos = sample_demonstrations();
  demos[0].features = Matrix(0, 3);
  CHECK_THROWS_WITH(io::save_demonstrations(file, demos), Contains("trajectory 0") && Contains("0 x 3 features for 5"));
  CHECK_THROWS_AS(demos[0].validate(), dial::DimensionError);
  demos[0].features = Matrix(5, 0);
  CHECK_NOTHROW(demos[0].validate());
  demos[0].features = Matrix();
  CHECK_NOTHROW(demos[0].validate());
  Trajectory no_steps;
  no_steps.observations = Matrix::Zero(1, 4);
  no_steps.actions = Matrix::Zero(0, 2);
  no_steps.rewards = dial::Vector::Zero(0);
  no_steps.costs = Matrix::Zero(0, 2);
  CHECK_THROWS_WITH(io::save_demonstrations(file, {no_steps}), Contains("trajectory 0 has no steps"));
  io::DemonstrationInfo info;
  info.episode_seeds = {1};
  CHECK_THROWS_WITH(io::save_demonstrations(file, sample_demonstrations(), info), Contains("1 episode seeds for 3"));
  CHECK_FALSE(std::filesystem::exists(file.str()));
  const std::string bad = "/nonexistent-dir-dial/demos.hdf5";
  CHECK_THROWS_AS(io::save_demonstrations(bad, sample_demonstrations()), dial::IoError);
  CHECK_THROWS_WITH(io::save_demonstrations(bad, sample_demonstrations()), Contains(bad));
  CHECK(open_hdf5_objects() == 0);
}
