// libFuzzer harness of load_demonstrations on mutated HDF5 files; the seed corpus holds a file save_demonstrations
// wrote. Only load_demonstrations is called: load_demonstration_info also reads HDF5's global heap, which has no
// checksum, and libhdf5 1.10.8 can crash or hang on a corrupt one (docs/io.md, "Corrupt files"). Mutations that
// keep the checksums valid are rare, so a finding here is most likely a bug of the reader or of libhdf5's checks.
#include <cstddef>
#include <cstdint>

#include "dial/core/error.hpp"
#include "dial/io/demonstrations.hpp"
#include "fuzz_file.hpp"

// libhdf5 1.10.8 does not free everything after some corrupt files; only stacks through it are suppressed.
extern "C" const char* __lsan_default_suppressions() { return "leak:libhdf5\n"; }

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const dial_fuzz::InputFile file("demonstrations");
  const std::string& path = file.write(dial_fuzz::as_text(data, size));
  try {
    (void)dial::io::load_demonstrations(path);
  } catch (const dial::Error&) {
  }
  return 0;
}
