#include "server/model_store.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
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
  LoadReport report;
  std::vector<fs::path> files;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir_)) {
    const std::string name = entry.path().filename().string();
    if (IsBundleTemporary(name)) {
      std::error_code ec;
      fs::remove(entry.path(), ec);
      if (!ec) report.removed_temporaries.push_back(entry.path().string());
      continue;
    }
    if (entry.path().extension() == kExtension && entry.is_regular_file())
      files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());

  std::map<std::string, StoredModel> loaded;
  for (const fs::path& file : files) {
    const std::string id = file.stem().string();
    if (!IsValidId(id)) {
      report.skipped.push_back({file.string(), "file name '" + id + "' is not a valid model id"});
      continue;
    }
    try {
      StoredModel m;
      m.id = id;
      m.model = model::ReadBundleFile(file.string());
      m.path = file.string();
      m.bundle_size = static_cast<int64_t>(fs::file_size(file));
      loaded.emplace(id, std::move(m));
      report.loaded.push_back(id);
    } catch (const std::exception& e) {
      report.skipped.push_back({file.string(), e.what()});
    }
  }
  std::lock_guard<std::mutex> lock(mutex_);
  models_ = std::move(loaded);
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
    std::error_code ec;
    if (fs::exists(path, ec)) {
      // A file the store did not load (e.g. a corrupt bundle that was skipped): never overwrite it.
      return {StoreStatus::kAlreadyExists, std::nullopt,
              "model '" + id + "': file " + path + " already exists"};
    }
    writing_.insert(id);
  }
  StoreResult result;
  try {
    model::WriteBundleFile(*model, path);
    StoredModel stored;
    stored.id = id;
    stored.model = std::move(model);
    stored.path = path;
    stored.bundle_size = static_cast<int64_t>(fs::file_size(path));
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
  fs::remove(it->second.path, ec);
  if (ec) {
    return {StoreStatus::kIoError, std::nullopt,
            "cannot delete " + it->second.path + ": " + ec.message()};
  }
  models_.erase(it);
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
