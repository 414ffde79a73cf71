#include "client/output.h"

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <system_error>

namespace foresight::client {

void MakeOutputDirectory(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec || !std::filesystem::is_directory(dir)) {
    throw std::runtime_error(dir + ": cannot create the output directory" +
                             (ec ? ": " + ec.message() : std::string()));
  }
}

void PrepareOutputFile(const std::string& file) {
  const std::filesystem::path path(file);
  if (!path.parent_path().empty()) MakeOutputDirectory(path.parent_path().string());
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    throw std::runtime_error(file + ": is a directory, not a file to write");
  }
}

void WriteOutputFile(const std::string& path, const std::function<void(std::ostream&)>& write) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(path + ": cannot open for writing");
  write(out);
  out.close();
  if (!out) throw std::runtime_error(path + ": write failed");
}

}  // namespace foresight::client
