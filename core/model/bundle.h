#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "core/model/motion_model.h"

namespace foresight::model {

// The model bundle: one file holding everything a trained MotionModel needs (fit settings,
// per-class GMMs, regressed motions, swept volumes, human model parameters, the grid).
//
// Layout: an 8-byte magic "FSBUNDLE", a little-endian uint32 format version, a uint64 payload
// length, a uint32 CRC-32 of the payload, then the payload (CBOR). Loading checks every one of
// these and every field, so a truncated or corrupted file is refused with a clear message.
// Version 2: the classifier's whole ClassifierConfig and its calibration are required fields.
inline constexpr uint32_t kBundleFormatVersion = 2;

// Serialises `model` to the bundle byte format.
[[nodiscard]] std::string SerializeBundle(const MotionModel& model);

// Parses bundle bytes. Throws std::invalid_argument saying what is wrong (not a bundle, other
// format version, truncated, checksum mismatch, missing or malformed field). `what` names the
// source in messages (a file path).
[[nodiscard]] std::shared_ptr<const MotionModel> ParseBundle(const std::string& bytes,
                                                             const std::string& what = "bundle");

// Writes the bundle atomically: to a temporary file in the same directory (".<name>.tmp.<pid>."
// and a unique suffix), flushed, then renamed over `path`. Throws std::runtime_error on I/O
// failure (the previous file, if any, is untouched).
void WriteBundleFile(const MotionModel& model, const std::string& path);

// What WriteNewBundleFile did.
enum class NewFileOutcome {
  kWritten,  // `path` now holds the whole bundle
  kExists,   // `path` already existed (possibly written a moment ago by another process): untouched
};

// As WriteBundleFile, but never replaces an existing file, also against other processes writing
// the same directory (a shared volume): the temporary file is moved into place with
// renameat2(RENAME_NOREPLACE), or link(2) where the file system lacks it; both fail when `path`
// exists. The directory is fsync'ed afterwards. Throws std::runtime_error on I/O failure.
[[nodiscard]] NewFileOutcome WriteNewBundleFile(const MotionModel& model, const std::string& path);
// The same for bundle bytes already serialized (SerializeBundle).
[[nodiscard]] NewFileOutcome WriteNewBundleBytes(const std::string& bytes, const std::string& path);

// Reads and validates a bundle file. Throws std::invalid_argument (as ParseBundle, prefixed with
// the path) or when the file cannot be read.
[[nodiscard]] std::shared_ptr<const MotionModel> ReadBundleFile(const std::string& path);

}  // namespace foresight::model
