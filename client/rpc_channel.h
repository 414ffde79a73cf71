#pragma once

#include <grpcpp/grpcpp.h>

#include <CLI/CLI.hpp>
#include <memory>
#include <string>

namespace foresight::client {

// How an RPC command reaches the server: plaintext, TLS (verifying the server's certificate),
// mutual TLS (also presenting one) and a bearer token (sent as "authorization: Bearer TOKEN" on
// every call). The same options on every RPC command (`--tls`, `--tls-ca`, ...).
struct RpcChannelOptions {
  bool tls = false;             // speak TLS (implied by every other --tls-* option)
  std::string tls_ca;           // PEM CA bundle that signed the server's certificate ("": system's)
  std::string tls_cert;         // PEM client certificate chain (mutual TLS), with tls_key
  std::string tls_key;          // PEM private key of tls_cert
  std::string tls_server_name;  // name to check the certificate against ("": the address's host)
  std::string token_file;       // file whose first line is the bearer token ("": none)
};

// Adds the options above to `cmd`.
void AddRpcChannelOptions(CLI::App* cmd, RpcChannelOptions* options);

// A channel to `server` (HOST:PORT) as `options` say, with `args` (message sizes etc.). Throws
// std::invalid_argument for an unreadable file, a key without a certificate, or a token that
// would cross the network in clear (no TLS to a non-loopback server).
[[nodiscard]] std::shared_ptr<grpc::Channel> OpenChannel(
    const std::string& server, const RpcChannelOptions& options,
    const grpc::ChannelArguments& args = grpc::ChannelArguments());

}  // namespace foresight::client
