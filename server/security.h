#pragma once

#include <grpcpp/security/auth_metadata_processor.h>
#include <grpcpp/security/server_credentials.h>

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace foresight::server {

// What a bearer token may do. kAdmin includes everything kPlan may do.
enum class Role {
  kNone,   // health checks only: no token needed
  kPlan,   // planning sessions, occupancy, listing and reading models, reflection
  kAdmin,  // also uploading, training and deleting models
};

// "plan", "admin" (kNone: "none").
[[nodiscard]] const char* RoleName(Role role);

// The role a call of `method` (a gRPC path such as "/foresight.v1.ModelService/DeleteModel")
// needs. Methods this server does not know need kAdmin, so a method added later is closed until
// it is listed here.
[[nodiscard]] Role RequiredRole(std::string_view method);

// The bearer tokens of a token file. Each line that is not empty or a comment (#) reads
// "ROLE NAME TOKEN": ROLE is plan or admin, NAME (letters, digits, . _ -; at most 64) names the
// holder in logs, TOKEN is 16..4096 characters of RFC 6750's b64token set
// ([A-Za-z0-9-._~+/]+ then = padding). Names are unique. Only SHA-256 digests of the tokens are
// kept, and a presented token is compared with every digest in constant time.
class TokenTable {
 public:
  struct Match {
    Role role = Role::kNone;  // kNone: no token matched
    std::string name;         // the matching line's NAME
  };

  // Parses the text of a token file; `source` names it in errors. Throws std::invalid_argument
  // naming the line (never quoting a token) for a malformed line, a duplicate name or no token.
  static TokenTable Parse(std::string_view text, const std::string& source);
  // Reads and parses `path`. Throws std::invalid_argument when it cannot be read or parsed.
  static TokenTable FromFile(const std::string& path);

  // The line whose token equals `token`. Takes the same time whichever line matches or none.
  [[nodiscard]] Match Find(std::string_view token) const;
  [[nodiscard]] size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::array<unsigned char, 32> digest;  // SHA-256 of the token
    Role role;
    std::string name;
  };
  std::vector<Entry> entries_;
};

// Checks every call's "authorization: Bearer TOKEN" metadata against a TokenTable before any
// handler runs: UNAUTHENTICATED for a missing, malformed or unknown token, PERMISSION_DENIED for a
// token whose role does not cover the method (RequiredRole). The granted role and the token's
// name are added to the call's AuthContext (kRoleProperty, kNameProperty). Denials are logged with
// the method, the peer and the reason; tokens never are.
class TokenAuthProcessor : public grpc::AuthMetadataProcessor {
 public:
  static constexpr const char* kRoleProperty = "foresight.role";
  static constexpr const char* kNameProperty = "foresight.token_name";

  explicit TokenAuthProcessor(TokenTable tokens) : tokens_(std::move(tokens)) {}

  bool IsBlocking() const override { return false; }
  grpc::Status Process(const InputMetadata& auth_metadata, grpc::AuthContext* context,
                       OutputMetadata* consumed_auth_metadata,
                       OutputMetadata* response_metadata) override;

 private:
  const TokenTable tokens_;
};

// Transport security and authentication of foresight-server (flags --tls-cert, --tls-key,
// --tls-client-ca, --token-file, --insecure).
struct SecurityOptions {
  std::string tls_cert;       // PEM certificate chain of the server ("" = no TLS)
  std::string tls_key;        // PEM private key of tls_cert
  std::string tls_client_ca;  // PEM CA bundle: clients must present a certificate it signed
  std::string token_file;     // bearer tokens with roles (TokenTable); "" = no token check
  bool insecure = false;      // allow plaintext on a non-loopback address

  // Throws std::invalid_argument for an incomplete combination (a key without a certificate,
  // a client CA without TLS, plaintext on a non-loopback `listen` without `insecure`, tokens in
  // clear over a non-loopback address).
  void Validate(const std::string& listen) const;
};

// The credentials to listen with: TLS (mutual with a client CA) when a certificate is given, else
// plaintext (gRPC's local credentials when tokens must be checked on loopback: its token check
// needs a security handshake, and local credentials refuse remote peers). With a token file the
// TokenAuthProcessor is installed. Reads and checks every file first: throws std::invalid_argument
// naming the file for an unreadable file, a PEM that does not parse, or a key that does not match
// the certificate.
[[nodiscard]] std::shared_ptr<grpc::ServerCredentials> MakeServerCredentials(
    const SecurityOptions& options, const std::string& listen);

// Reads a whole file; throws std::invalid_argument naming `what` and the path when it cannot.
[[nodiscard]] std::string ReadSecretFile(const std::string& path, const std::string& what);

}  // namespace foresight::server
