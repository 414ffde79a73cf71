#pragma once

#include <functional>
#include <ostream>
#include <string>

namespace foresight::client {

// Creates `dir` and its parents if missing. Throws std::runtime_error naming the directory when
// it cannot be created (or is a file).
void MakeOutputDirectory(const std::string& dir);

// Readies `file` to be written once a long computation ends, so that the computation is never
// lost to a bad path: creates its directory, and refuses a path that is a directory. Throws
// std::runtime_error naming the path.
void PrepareOutputFile(const std::string& file);

// Opens `path` for writing (truncating it), runs `write` on the stream and checks that every
// byte reached the file. Throws std::runtime_error naming the path.
void WriteOutputFile(const std::string& path, const std::function<void(std::ostream&)>& write);

}  // namespace foresight::client
