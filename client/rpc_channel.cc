#include "client/rpc_channel.h"

#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/common/address.h"

namespace foresight::client {
namespace {

std::string ReadFile(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(what + " " + path + ": cannot open the file");
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// The token: the file's first line without surrounding blanks.
std::string ReadToken(const std::string& path) {
  const std::string text = ReadFile(path, "--token-file");
  std::string line = text.substr(0, text.find('\n'));
  const size_t first = line.find_first_not_of(" \t\r");
  const size_t last = line.find_last_not_of(" \t\r");
  if (first == std::string::npos) {
    throw std::invalid_argument("--token-file " + path + ": the first line holds no token");
  }
  return line.substr(first, last - first + 1);
}

}  // namespace

void AddRpcChannelOptions(CLI::App* cmd, RpcChannelOptions* o) {
  const std::string group = "Connection security";
  cmd->add_flag("--tls", o->tls,
                "Connect with TLS, verifying the server's certificate against the system's CAs "
                "(or --tls-ca)")
      ->group(group);
  cmd->add_option("--tls-ca", o->tls_ca, "PEM CA bundle that signed the server's certificate")
      ->check(CLI::ExistingFile)
      ->group(group);
  cmd->add_option("--tls-cert", o->tls_cert,
                  "PEM client certificate for mutual TLS (with --tls-key)")
      ->check(CLI::ExistingFile)
      ->group(group);
  cmd->add_option("--tls-key", o->tls_key, "PEM private key of --tls-cert")
      ->check(CLI::ExistingFile)
      ->group(group);
  cmd->add_option("--tls-server-name", o->tls_server_name,
                  "Name to check the server's certificate against (default: the host of --server)")
      ->group(group);
  cmd->add_option("--token-file", o->token_file,
                  "File whose first line is a bearer token (sent on every call; needs TLS unless "
                  "the server is on loopback)")
      ->check(CLI::ExistingFile)
      ->group(group);
}

std::shared_ptr<grpc::Channel> OpenChannel(const std::string& server, const RpcChannelOptions& o,
                                           const grpc::ChannelArguments& args) {
  const bool tls = o.tls || !o.tls_ca.empty() || !o.tls_cert.empty() || !o.tls_key.empty() ||
                   !o.tls_server_name.empty();
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    throw std::invalid_argument("--tls-cert and --tls-key go together");
  }
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  grpc::ChannelArguments channel_args = args;
  if (tls) {
    grpc::SslCredentialsOptions ssl;
    if (!o.tls_ca.empty()) ssl.pem_root_certs = ReadFile(o.tls_ca, "--tls-ca");
    if (!o.tls_cert.empty()) {
      ssl.pem_cert_chain = ReadFile(o.tls_cert, "--tls-cert");
      ssl.pem_private_key = ReadFile(o.tls_key, "--tls-key");
    }
    credentials = grpc::SslCredentials(ssl);
    if (!o.tls_server_name.empty()) channel_args.SetSslTargetNameOverride(o.tls_server_name);
  } else if (!o.token_file.empty()) {
    if (!IsLoopbackAddress(server)) {
      throw std::invalid_argument("--token-file to " + server +
                                  " needs --tls: the token would cross the network in clear");
    }
    // Local credentials: still plaintext, but gRPC then allows call credentials on the channel.
    credentials =
        grpc::experimental::LocalCredentials(server.rfind("unix:", 0) == 0 ? UDS : LOCAL_TCP);
  } else {
    credentials = grpc::InsecureChannelCredentials();
  }
  if (!o.token_file.empty()) {
    credentials = grpc::CompositeChannelCredentials(
        credentials, grpc::AccessTokenCredentials(ReadToken(o.token_file)));
  }
  return grpc::CreateCustomChannel(server, credentials, channel_args);
}

}  // namespace foresight::client
