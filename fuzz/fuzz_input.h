#pragma once

// Helpers shared by the fuzz targets (fuzz/*_fuzzer.cc).
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

namespace foresight::fuzz {

// Writes `size` bytes to a file of this process named <name> in a scratch directory (tmpfs when
// there is one) and returns its path: for the parsers that read files. The same path is reused
// by every run of the process.
inline std::string WriteScratchFile(const std::string& name, const uint8_t* data, size_t size) {
  static const std::string dir = [] {
    std::error_code ec;
    const std::filesystem::path base = std::filesystem::is_directory("/dev/shm", ec)
                                           ? "/dev/shm"
                                           : std::filesystem::temp_directory_path();
    const std::filesystem::path d = base / ("foresight-fuzz-" + std::to_string(getpid()));
    std::filesystem::create_directories(d, ec);
    return d.string();
  }();
  const std::string path = dir + "/" + name;
  std::ofstream(path, std::ios::binary | std::ios::trunc)
      .write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

}  // namespace foresight::fuzz
