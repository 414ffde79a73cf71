#pragma once

#include <grpcpp/grpcpp.h>
#include <grpcpp/impl/codegen/client_unary_call.h>
#include <grpcpp/impl/codegen/rpc_method.h>
#include <grpcpp/impl/codegen/sync_stream.h>

#include <memory>
#include <string>
#include <vector>

namespace foresight::testing {

// Calls of a real method with bytes that need not be a valid message: what a broken or hostile
// client can send and the typed stubs cannot.

inline grpc::ByteBuffer Bytes(const std::string& bytes) {
  grpc::Slice slice(bytes);
  return grpc::ByteBuffer(&slice, 1);
}

template <class Message>
grpc::ByteBuffer Serialized(const Message& message) {
  return Bytes(message.SerializeAsString());
}

// One unary call of `method` ("/package.Service/Method") with `body` as the request.
inline grpc::Status RawUnaryCall(const std::shared_ptr<grpc::Channel>& channel,
                                 const std::string& method, const grpc::ByteBuffer& body,
                                 grpc::ByteBuffer* response = nullptr) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  grpc::ByteBuffer ignored;
  const grpc::internal::RpcMethod rpc(method.c_str(), grpc::internal::RpcMethod::NORMAL_RPC);
  return grpc::internal::BlockingUnaryCall<grpc::ByteBuffer, grpc::ByteBuffer>(
      channel.get(), rpc, &context, body, response ? response : &ignored);
}

// A bidirectional stream of `method` whose messages are raw bytes.
class RawStream {
 public:
  RawStream(const std::shared_ptr<grpc::Channel>& channel, const std::string& method)
      : method_(method), rpc_(method_.c_str(), grpc::internal::RpcMethod::BIDI_STREAMING) {
    context_.set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(2));
    stream_.reset(
        grpc::internal::ClientReaderWriterFactory<grpc::ByteBuffer, grpc::ByteBuffer>::Create(
            channel.get(), rpc_, &context_));
  }

  bool Write(const grpc::ByteBuffer& bytes) { return stream_->Write(bytes); }
  template <class Message>
  bool WriteMessage(const Message& message) {
    return Write(Serialized(message));
  }

  // Half-closes, reads every response (parsed as Response into `responses` when given) and
  // returns the call's status.
  template <class Response>
  grpc::Status Close(std::vector<Response>* responses = nullptr) {
    stream_->WritesDone();
    return Drain(responses);
  }
  template <class Response>
  grpc::Status Drain(std::vector<Response>* responses = nullptr) {
    grpc::ByteBuffer bytes;
    while (stream_->Read(&bytes)) {
      if (responses == nullptr) continue;
      std::vector<grpc::Slice> slices;
      (void)bytes.Dump(&slices);
      std::string flat;
      for (const grpc::Slice& s : slices) {
        flat.append(reinterpret_cast<const char*>(s.begin()), s.size());
      }
      Response r;
      r.ParseFromString(flat);
      responses->push_back(r);
    }
    return stream_->Finish();
  }

 private:
  std::string method_;
  grpc::internal::RpcMethod rpc_;
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>> stream_;
};

}  // namespace foresight::testing
