#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "core/model/motion_model.h"

namespace foresight::server {

// One model of the store: the immutable model, shared by every caller, and its file.
struct StoredModel {
  std::string id;
  std::shared_ptr<const model::MotionModel> model;
  std::string path;         // <dir>/<id>.fsb
  int64_t bundle_size = 0;  // bytes of the bundle file
};

// A bundle file LoadAll left out, and why.
struct SkippedBundle {
  std::string path;
  std::string reason;
};

// What LoadAll found.
struct LoadReport {
  std::vector<std::string> loaded;     // model ids, in load order (sorted by file name)
  std::vector<SkippedBundle> skipped;  // corrupt bundles and files whose name is not an id
  std::vector<std::string> removed_temporaries;  // leftovers of interrupted writes, deleted
};

// Outcome of ModelStore::Add and ModelStore::Remove.
enum class StoreStatus {
  kOk,
  kAlreadyExists,  // Add: the id is taken (or being written by another Add)
  kNotFound,       // Remove: no model has this id
  kIoError,        // the file could not be written or removed; the store is unchanged
};

struct StoreResult {
  StoreStatus status = StoreStatus::kOk;
  std::optional<StoredModel> model;  // Add: the stored model when status == kOk
  std::string message;               // what went wrong, for kIoError and kAlreadyExists
};

// The models of one directory: every <id>.fsb bundle file in it, keyed by id (the file stem).
// New models are written atomically (temporary file + rename, model::WriteBundleFile) before they
// become visible; removing a model deletes its file. Models are handed out as
// shared_ptr<const MotionModel>, so a removed model lives on in the sessions still using it.
// Thread-safe; file writes happen outside the lock, so readers never wait for the disk.
class ModelStore {
 public:
  // Throws std::invalid_argument when `dir` is not an existing directory.
  explicit ModelStore(std::string dir);

  const std::string& dir() const { return dir_; }

  // Loads every <id>.fsb of the directory (sorted by name), replacing what the store held. A file
  // that fails model::ReadBundleFile, or whose stem is not a valid id, is skipped and reported;
  // leftover temporaries of interrupted writes (".<name>.fsb.tmp.<pid>") are deleted.
  [[nodiscard]] LoadReport LoadAll();

  // Every model, sorted by id.
  [[nodiscard]] std::vector<StoredModel> List() const;
  // The model with this id, if any.
  [[nodiscard]] std::optional<StoredModel> Find(const std::string& id) const;
  [[nodiscard]] bool Contains(const std::string& id) const;
  [[nodiscard]] size_t size() const;

  // Writes `model` to <dir>/<id>.fsb and adds it. Requires IsValidId(id).
  [[nodiscard]] StoreResult Add(const std::string& id,
                                std::shared_ptr<const model::MotionModel> model);
  // Deletes the file of `id` and removes the model.
  [[nodiscard]] StoreResult Remove(const std::string& id);

  // Whether `id` can name a model: [A-Za-z0-9][A-Za-z0-9._-]{0,63}.
  [[nodiscard]] static bool IsValidId(const std::string& id);
  // The id the server assigns to a model that was not given one: "model-" and 16 hex digits of
  // the 64-bit FNV-1a hash of its bundle bytes.
  [[nodiscard]] static std::string ContentId(const std::string& bundle_bytes);

 private:
  std::string PathOf(const std::string& id) const;

  const std::string dir_;
  mutable std::mutex mutex_;
  std::map<std::string, StoredModel> models_;
  std::set<std::string> writing_;  // ids whose file an Add is writing
};

}  // namespace foresight::server
