#include "server/model_store.h"

#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <utility>

#include "core/common/demand.h"
#include "core/model/bundle.h"

namespace foresight::server {
namespace fs = std::filesystem;
namespace {

constexpr const char* kExtension = ".fsb";

bool IsIdChar(char c, bool first) {
  const bool alnum = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9');
  return first ? alnum : (alnum || c == '.' || c == '_' || c == '-');
}

// ".<name>.fsb.tmp.<pid>", what model::WriteBundleFile leaves behind if it is interrupted.
bool IsBundleTemporary(const std::string& name) {
  return name.size() > 1 && name[0] == '.' &&
         name.find(std::string(kExtension) + ".tmp.") != std::string::npos;
}

// The version of the file at `path`; nullopt when it does not exist (or cannot be stat'ed).
std::optional<FileVersion> VersionOf(const std::string& path) {
  struct stat st {};
  if (stat(path.c_str(), &st) != 0) return std::nullopt;
  FileVersion v;
  v.inode = static_cast<uint64_t>(st.st_ino);
  v.size = static_cast<int64_t>(st.st_size);
  v.mtime_ns = static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
  return v;
}

// The bytes of the file at `path`. Throws std::invalid_argument when it cannot be read.
std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open file");
  std::ostringstream bytes;
  bytes << in.rdbuf();
  if (in.bad()) throw std::invalid_argument(path + ": read error");
  return bytes.str();
}

// Seconds since the file's last modification (negative for a clock skewed into the future).
double AgeSeconds(const FileVersion& v) {
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  return (std::chrono::duration_cast<std::chrono::nanoseconds>(now).count() - v.mtime_ns) * 1e-9;
}

}  // namespace

ModelStore::ModelStore(std::string dir) : dir_(std::move(dir)) {
  std::error_code ec;
  if (!fs::is_directory(dir_, ec)) {
    throw std::invalid_argument("models directory '" + dir_ + "' is not an existing directory");
  }
}

std::string ModelStore::PathOf(const std::string& id) const {
  return (fs::path(dir_) / (id + kExtension)).string();
}

LoadReport ModelStore::LoadAll() {
  {
    std::lock_guard<std::mutex> scan(refresh_mutex_);
    failed_.clear();
    std::lock_guard<std::mutex> lock(mutex_);
    models_.clear();
  }
  return Scan(/*settle=*/false);
}

LoadReport ModelStore::Refresh() { return Scan(/*settle=*/true); }

LoadReport ModelStore::Scan(bool settle) {
  std::lock_guard<std::mutex> scan(refresh_mutex_);
  LoadReport report;
  // 1. List the directory: bundle files with their versions; delete stale temporaries.
  std::map<std::string, std::pair<std::string, FileVersion>> files;  // id -> path, version
  std::set<std::string> listed_paths;
  try {
    for (const fs::directory_entry& entry : fs::directory_iterator(dir_)) {
      const std::string name = entry.path().filename().string();
      const std::string path = entry.path().string();
      if (IsBundleTemporary(name)) {
        const std::optional<FileVersion> v = VersionOf(path);
        if (v && AgeSeconds(*v) > static_cast<double>(kStaleTemporaryAge.count())) {
          std::error_code ec;
          fs::remove(entry.path(), ec);
          if (!ec) report.removed_temporaries.push_back(path);
        }
        continue;
      }
      std::error_code ec;
      if (entry.path().extension() != kExtension || !entry.is_regular_file(ec)) continue;
      listed_paths.insert(path);
      const std::string id = entry.path().stem().string();
      const std::optional<FileVersion> v = VersionOf(path);
      if (!v) continue;  // deleted since it was listed
      if (!IsValidId(id)) {
        const auto f = failed_.find(path);
        if (f == failed_.end() || !(f->second == *v)) {
          report.skipped.push_back({path, "file name '" + id + "' is not a valid model id"});
          failed_[path] = *v;
        }
        continue;
      }
      files.emplace(id, std::make_pair(path, *v));
    }
  } catch (const fs::filesystem_error& e) {
    throw std::runtime_error("cannot list the models directory " + dir_ + ": " +
                             e.code().message());
  }
  for (auto it = failed_.begin(); it != failed_.end();) {
    it = listed_paths.count(it->first) > 0 ? std::next(it) : failed_.erase(it);
  }

  // 2. Read the files that are new or changed, outside the lock.
  std::map<std::string, StoredModel> held;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    held = models_;
  }
  std::vector<StoredModel> fresh;
  for (const auto& [id, file] : files) {
    const auto& [path, version] = file;
    const auto h = held.find(id);
    if (h != held.end() && h->second.version == version) continue;
    const auto f = failed_.find(path);
    if (f != failed_.end() && f->second == version) continue;
    try {
      StoredModel m;
      m.id = id;
      const std::string bytes = ReadBytes(path);
      m.model = model::ParseBundle(bytes, path);
      m.digest = ContentId(bytes);
      m.path = path;
      m.bundle_size = version.size;
      m.version = version;
      fresh.push_back(std::move(m));
    } catch (const std::exception& e) {
      // A file still being copied in fails its checksum: give it a moment before reporting it.
      if (settle && AgeSeconds(version) < static_cast<double>(kSettleTime.count())) continue;
      failed_[path] = version;
      report.skipped.push_back({path, e.what()});
    }
  }

  // 3. Apply, checking each change against the directory as it is now: an Add or Remove of this
  //    process may have run since the listing.
  std::lock_guard<std::mutex> lock(mutex_);
  for (StoredModel& m : fresh) {
    const std::optional<FileVersion> now = VersionOf(m.path);
    if (!now || !(*now == m.version)) continue;  // deleted or replaced meanwhile: next scan
    report.loaded.push_back(m.id);
    models_[m.id] = std::move(m);
  }
  for (auto it = models_.begin(); it != models_.end();) {
    if (files.count(it->first) == 0 && writing_.count(it->first) == 0 &&
        !VersionOf(it->second.path)) {
      report.removed.push_back(it->first);
      it = models_.erase(it);
    } else {
      ++it;
    }
  }
  return report;
}

std::vector<StoredModel> ModelStore::List() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<StoredModel> out;
  out.reserve(models_.size());
  for (const auto& [id, m] : models_) out.push_back(m);
  return out;
}

std::optional<StoredModel> ModelStore::Find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = models_.find(id);
  if (it == models_.end()) return std::nullopt;
  return it->second;
}

bool ModelStore::Contains(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return models_.count(id) > 0 || writing_.count(id) > 0;
}

size_t ModelStore::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return models_.size();
}

StoreResult ModelStore::Add(const std::string& id,
                            std::shared_ptr<const model::MotionModel> model) {
  FORESIGHT_DEMAND(IsValidId(id) && model != nullptr);
  const std::string path = PathOf(id);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (models_.count(id) > 0 || writing_.count(id) > 0) {
      return {StoreStatus::kAlreadyExists, std::nullopt, "model '" + id + "' already exists"};
    }
    writing_.insert(id);
  }
  const auto taken = [&] {
    // A file the store did not load (a corrupt bundle that was skipped, or one another process
    // has just written): never overwritten.
    return StoreResult{StoreStatus::kAlreadyExists, std::nullopt,
                       "model '" + id + "' already exists (file " + path + ")"};
  };
  StoreResult result;
  try {
    if (VersionOf(path)) {
      std::lock_guard<std::mutex> lock(mutex_);
      writing_.erase(id);
      return taken();
    }
    const std::string bytes = model::SerializeBundle(*model);
    if (model::WriteNewBundleBytes(bytes, path) == model::NewFileOutcome::kExists) {
      std::lock_guard<std::mutex> lock(mutex_);
      writing_.erase(id);
      return taken();
    }
    StoredModel stored;
    stored.id = id;
    stored.model = std::move(model);
    stored.path = path;
    stored.digest = ContentId(bytes);
    const std::optional<FileVersion> version = VersionOf(path);
    if (version) stored.version = *version;
    stored.bundle_size = stored.version.size;
    result.model = stored;
    std::lock_guard<std::mutex> lock(mutex_);
    writing_.erase(id);
    models_.emplace(id, std::move(stored));
  } catch (const std::exception& e) {
    std::lock_guard<std::mutex> lock(mutex_);
    writing_.erase(id);
    return {StoreStatus::kIoError, std::nullopt, e.what()};
  }
  return result;
}

StoreResult ModelStore::Remove(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = models_.find(id);
  if (it == models_.end())
    return {StoreStatus::kNotFound, std::nullopt, "model '" + id + "' not found"};
  std::error_code ec;
  const bool existed = fs::remove(it->second.path, ec);
  if (ec) {
    return {StoreStatus::kIoError, std::nullopt,
            "cannot delete " + it->second.path + ": " + ec.message()};
  }
  models_.erase(it);
  if (!existed) {
    // Another process sharing the directory deleted it first; this one had not seen it yet.
    return {StoreStatus::kNotFound, std::nullopt, "model '" + id + "' not found (already deleted)"};
  }
  return {};
}

bool ModelStore::IsValidId(const std::string& id) {
  if (id.empty() || id.size() > 64) return false;
  for (size_t i = 0; i < id.size(); ++i) {
    if (!IsIdChar(id[i], i == 0)) return false;
  }
  return true;
}

std::string ModelStore::ContentId(const std::string& bundle_bytes) {
  uint64_t h = 14695981039346656037ull;  // FNV-1a 64-bit offset basis
  for (const char c : bundle_bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;  // FNV prime
  }
  char hex[17];
  std::snprintf(hex, sizeof(hex), "%016llx", static_cast<unsigned long long>(h));
  return std::string("model-") + hex;
}

}  // namespace foresight::server
