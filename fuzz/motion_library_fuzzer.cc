// Fuzz target: the motion library parsers (core/motion/library.h). The first byte picks the
// format (even: compound_<k>.csv, odd: a raw timestamped recording) and --strict; the rest is the
// file. Every input must either load or be refused with std::invalid_argument.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "core/motion/library.h"
#include "fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const uint8_t mode = data[0];
  foresight::motion::LibraryLoadOptions options;
  options.refuse_corrupt = (mode & 2) != 0;
  // Short trajectories, so that small inputs reach the per-trajectory checks.
  options.rows_per_trajectory = 2 + (mode >> 2) % 16;
  try {
    if ((mode & 1) == 0) {
      const std::string path =
          foresight::fuzz::WriteScratchFile("compound_0.csv", data + 1, size - 1);
      std::vector<foresight::motion::SkippedTrajectory> skipped;
      (void)foresight::motion::LoadCompoundFile(path, options, &skipped);
    } else {
      const std::string path = foresight::fuzz::WriteScratchFile("motion.csv", data + 1, size - 1);
      (void)foresight::motion::LoadRawFile(path, options);
    }
  } catch (const std::invalid_argument&) {
    // A refused file: the expected outcome of most inputs.
  }
  return 0;
}
