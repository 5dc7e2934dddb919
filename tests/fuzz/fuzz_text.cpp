// libFuzzer harness of the text readers: the first byte picks the reader, the rest is its input. Every reader must
// return or raise dial::Error; any other exception, a crash or a sanitizer report is a finding.
#include <cstddef>
#include <cstdint>
#include <string>

#include "dial/core/error.hpp"
#include "dial/io/csv.hpp"
#include "dial/io/number_format.hpp"
#include "fuzz_file.hpp"
#include "json_reader.hpp"  // examples/reproduce

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::string_view text = dial_fuzz::as_text(data + 1, size - 1);
  static const dial_fuzz::InputFile file("text");
  try {
    switch (data[0] % 4) {
      case 0:
        (void)dial_reproduce::parse_json(text);
        break;
      case 1:
        (void)dial::io::read_csv(file.write(text));
        break;
      case 2:
        (void)dial::io::read_map_csv(file.write(text));
        break;
      default: {
        double value = 0.0;
        (void)dial::io::parse_number(text, value);
      }
    }
  } catch (const dial::Error&) {
  }
  return 0;
}
