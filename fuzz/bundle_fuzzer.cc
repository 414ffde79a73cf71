// Fuzz target: the model bundle reader (model::ParseBundle), as UploadModel and the store's load
// call it. The first byte picks how the rest is used: even, as a CBOR payload that gets a valid
// header (magic, version, length, CRC-32) so that the field checks are reached; odd, as the whole
// file, header included. Every input must parse or be refused with std::invalid_argument.
#include <zlib.h>

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "core/model/bundle.h"

namespace {

void PutLE(std::string* out, uint64_t value, int bytes) {
  for (int i = 0; i < bytes; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xff));
}

std::string WithHeader(const uint8_t* payload, size_t size) {
  std::string bytes = "FSBUNDLE";
  PutLE(&bytes, foresight::model::kBundleFormatVersion, 4);
  PutLE(&bytes, size, 8);
  const uLong crc = crc32(crc32(0L, Z_NULL, 0), payload, static_cast<uInt>(size));
  PutLE(&bytes, crc, 4);
  bytes.append(reinterpret_cast<const char*>(payload), size);
  return bytes;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string bytes = (data[0] & 1) == 0
                                ? WithHeader(data + 1, size - 1)
                                : std::string(reinterpret_cast<const char*>(data + 1), size - 1);
  try {
    (void)foresight::model::ParseBundle(bytes, "fuzz");
  } catch (const std::invalid_argument&) {
    // Refused: the expected outcome of most inputs.
  }
  return 0;
}
