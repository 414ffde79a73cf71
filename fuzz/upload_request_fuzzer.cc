// Fuzz target: an UploadModel request as the service checks it before storing: the bytes are one
// foresight.v1.UploadModelRequest; its id is checked (ModelStore::IsValidId), its bundle parsed
// (model::ParseBundle) and its content id computed. Nothing may crash; a bad bundle is refused
// with std::invalid_argument.
#include <cstddef>
#include <cstdint>
#include <stdexcept>

#include "core/model/bundle.h"
#include "foresight/v1/model_service.pb.h"
#include "server/model_store.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  foresight::v1::UploadModelRequest request;
  if (!request.ParseFromArray(data, static_cast<int>(size))) return 0;
  if (!request.model_id().empty())
    (void)foresight::server::ModelStore::IsValidId(request.model_id());
  try {
    (void)foresight::model::ParseBundle(request.bundle(), "bundle");
  } catch (const std::invalid_argument&) {
    return 0;
  }
  (void)foresight::server::ModelStore::ContentId(request.bundle());
  return 0;
}
