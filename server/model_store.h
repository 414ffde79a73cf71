#pragma once

#include <chrono>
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

// Which version of a file the store read: a file replaced or rewritten in place differs in one of
// these.
struct FileVersion {
  uint64_t inode = 0;
  int64_t size = 0;
  int64_t mtime_ns = 0;
  bool operator==(const FileVersion& o) const {
    return inode == o.inode && size == o.size && mtime_ns == o.mtime_ns;
  }
};

// One model of the store: the immutable model, shared by every caller, and its file.
struct StoredModel {
  std::string id;
  std::shared_ptr<const model::MotionModel> model;
  std::string path;         // <dir>/<id>.fsb
  int64_t bundle_size = 0;  // bytes of the bundle file
  FileVersion version;      // of the file the model was read from (or written to)
  std::string digest;       // ContentId of the bundle bytes: names the model's content
};

// A bundle file a scan left out, and why.
struct SkippedBundle {
  std::string path;
  std::string reason;
};

// What LoadAll or Refresh changed.
struct LoadReport {
  std::vector<std::string> loaded;     // model ids read from new or changed files, sorted
  std::vector<std::string> removed;    // model ids whose file is gone (Refresh only)
  std::vector<SkippedBundle> skipped;  // corrupt bundles and files whose name is not an id; a
                                       // file is reported once per version of it
  std::vector<std::string> removed_temporaries;  // stale leftovers of interrupted writes, deleted
};

// Outcome of ModelStore::Add and ModelStore::Remove.
enum class StoreStatus {
  kOk,
  kAlreadyExists,  // Add: the id is taken (here, by another process sharing the directory, or
                   // being written by another Add)
  kNotFound,       // Remove: no model has this id (or another process deleted it first)
  kIoError,        // the file could not be written or removed; the store is unchanged
};

struct StoreResult {
  StoreStatus status = StoreStatus::kOk;
  std::optional<StoredModel> model;  // Add: the stored model when status == kOk
  std::string message;               // what went wrong, for kIoError and kAlreadyExists
};

// The models of one directory: every <id>.fsb bundle file in it, keyed by id (the file stem).
// Several processes may share the directory (replicas on one volume): new models are written
// atomically and never over an existing file (model::WriteNewBundleFile), so of two processes
// adding one id exactly one succeeds; Refresh picks up what the others (or a person) added,
// replaced or deleted. Models are handed out as shared_ptr<const MotionModel>, so a removed model
// lives on in the sessions still using it. Thread-safe; files are read and written outside the
// lock, so readers never wait for the disk.
class ModelStore {
 public:
  // A temporary file older than this is a leftover of a write that died; younger ones may belong
  // to another process writing right now and are left alone (5 min: a bundle write takes
  // seconds even on a slow network volume).
  static constexpr std::chrono::seconds kStaleTemporaryAge{300};
  // A file that fails to load while younger than this may still be being copied in: it is
  // retried on the next scan before it is reported (2 s: a copy in progress updates the mtime).
  static constexpr std::chrono::seconds kSettleTime{2};

  // Throws std::invalid_argument when `dir` is not an existing directory.
  explicit ModelStore(std::string dir);

  const std::string& dir() const { return dir_; }

  // Forgets every model and reads the directory anew (Refresh from an empty store; a file that
  // fails to load is reported at once, however young). Throws
  // std::runtime_error, leaving the store empty, when the directory cannot be listed.
  [[nodiscard]] LoadReport LoadAll();

  // Brings the store in line with the directory: reads <id>.fsb files that are new or changed
  // since the last scan, drops models whose file is gone, deletes stale temporaries. A file that
  // fails model::ReadBundleFile, or whose stem is not a valid id, is skipped (the model its
  // previous version held, if any, stays). Throws std::runtime_error, changing nothing, when the
  // directory cannot be listed (the models held stay served).
  [[nodiscard]] LoadReport Refresh();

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
  // Refresh; `settle`: a young file that fails to load is retried later instead of reported.
  LoadReport Scan(bool settle);

  const std::string dir_;
  std::mutex refresh_mutex_;  // one scan at a time
  mutable std::mutex mutex_;
  std::map<std::string, StoredModel> models_;
  std::set<std::string> writing_;  // ids whose file an Add is writing
  // Scan memory (refresh_mutex_): files that failed to load, by path, and the version that failed.
  std::map<std::string, FileVersion> failed_;
};

}  // namespace foresight::server
