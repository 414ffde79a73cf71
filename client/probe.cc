// `foresight probe`: a gRPC health check (the container's HEALTHCHECK).
#include <grpcpp/grpcpp.h>

#include <chrono>
#include <iostream>
#include <memory>
#include <string>

#include "client/command.h"
#include "client/rpc_channel.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace foresight::client {
namespace {

struct ProbeOptions {
  std::string server = "127.0.0.1:50051";
  RpcChannelOptions channel;  // TLS, client certificate, bearer token
  std::string service;        // "" = the whole server
  double timeout = 2.0;       // s
};

const char* StatusName(grpc::health::v1::HealthCheckResponse::ServingStatus s) {
  switch (s) {
    case grpc::health::v1::HealthCheckResponse::SERVING:
      return "SERVING";
    case grpc::health::v1::HealthCheckResponse::NOT_SERVING:
      return "NOT_SERVING";
    case grpc::health::v1::HealthCheckResponse::SERVICE_UNKNOWN:
      return "SERVICE_UNKNOWN";
    default:
      return "UNKNOWN";
  }
}

int RunProbe(const ProbeOptions& o) {
  const std::shared_ptr<grpc::Channel> channel = OpenChannel(o.server, o.channel);
  const std::unique_ptr<grpc::health::v1::Health::Stub> stub =
      grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::microseconds(static_cast<int64_t>(o.timeout * 1e6)));
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(o.service);
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status = stub->Check(&context, request, &response);
  const std::string what = o.service.empty() ? o.server : o.server + " " + o.service;
  if (!status.ok()) {
    std::cout << what << ": "
              << (status.error_code() == grpc::StatusCode::NOT_FOUND
                      ? std::string("SERVICE_UNKNOWN")
                      : "unreachable (" + status.error_message() + ")")
              << "\n";
    return kExitFailure;
  }
  std::cout << what << ": " << StatusName(response.status()) << "\n";
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING ? kExitOk
                                                                             : kExitFailure;
}

}  // namespace

CommandRunner RegisterProbe(CLI::App& app) {
  auto o = std::make_shared<ProbeOptions>();
  CLI::App* cmd = app.add_subcommand(
      "probe",
      "Ask a server's gRPC health service (grpc.health.v1) whether it is serving; exit 0 only when "
      "it answers SERVING, 1 otherwise (NOT_SERVING, unknown service, unreachable, timeout).");
  cmd->add_option("--server", o->server, "Server address, HOST:PORT")->capture_default_str();
  AddRpcChannelOptions(cmd, &o->channel);
  cmd->add_option("--service", o->service,
                  "Service to check, e.g. foresight.v1.ModelService (default: the whole server)");
  cmd->add_option("--timeout", o->timeout, "Seconds to wait for the answer")
      ->capture_default_str()
      ->check(CLI::Range(0.01, 600.0));
  return [o] { return RunProbe(*o); };
}

}  // namespace foresight::client
