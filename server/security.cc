#include "server/security.h"

#include <openssl/bio.h>
#include <openssl/crypto.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/sha.h>
#include <openssl/x509.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>

#include <atomic>
#include <cctype>
#include <chrono>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "core/common/address.h"
#include "server/log.h"

namespace foresight::server {
namespace {

constexpr size_t kMinTokenChars = 16;
constexpr size_t kMaxTokenChars = 4096;
constexpr size_t kMaxNameChars = 64;
// A token file or PEM bundle larger than this is a mistake (a wrong path), not a secret.
constexpr std::streamoff kMaxSecretFileBytes = 1 << 20;

std::array<unsigned char, 32> Sha256(std::string_view text) {
  std::array<unsigned char, 32> digest{};
  SHA256(reinterpret_cast<const unsigned char*>(text.data()), text.size(), digest.data());
  return digest;
}

// RFC 6750 b64token: 1*( ALPHA / DIGIT / "-" / "." / "_" / "~" / "+" / "/" ) *"=".
bool IsB64Token(std::string_view token) {
  size_t i = 0;
  while (i < token.size()) {
    const unsigned char c = static_cast<unsigned char>(token[i]);
    if (std::isalnum(c) == 0 && c != '-' && c != '.' && c != '_' && c != '~' && c != '+' &&
        c != '/') {
      break;
    }
    ++i;
  }
  if (i == 0) return false;
  while (i < token.size() && token[i] == '=') ++i;
  return i == token.size();
}

bool IsName(std::string_view name) {
  if (name.empty() || name.size() > kMaxNameChars) return false;
  for (const char ch : name) {
    const unsigned char c = static_cast<unsigned char>(ch);
    if (std::isalnum(c) == 0 && c != '.' && c != '_' && c != '-') return false;
  }
  return true;
}

std::vector<std::string_view> SplitWords(std::string_view line) {
  std::vector<std::string_view> words;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    const size_t start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    if (i > start) words.push_back(line.substr(start, i - start));
  }
  return words;
}

bool StartsWith(std::string_view s, std::string_view prefix) {
  return s.size() >= prefix.size() && s.substr(0, prefix.size()) == prefix;
}

// Case-insensitive "Bearer " prefix (RFC 7235 auth schemes are case-insensitive).
bool HasBearerScheme(std::string_view value) {
  static constexpr std::string_view kScheme = "bearer ";
  if (value.size() < kScheme.size()) return false;
  for (size_t i = 0; i < kScheme.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(value[i])) != kScheme[i]) return false;
  }
  return true;
}

// Logs a denied call, at most a few lines per second: a client hammering the server with bad
// tokens must not flood the log. The lines dropped are counted in the next one.
void LogDenied(std::string_view method, std::string_view reason, std::string_view name) {
  using Clock = std::chrono::steady_clock;
  static std::atomic<int64_t> window_start{0};
  static std::atomic<int> in_window{0};
  static std::atomic<int64_t> dropped{0};
  constexpr int kLinesPerSecond = 5;
  const int64_t now_s =
      std::chrono::duration_cast<std::chrono::seconds>(Clock::now().time_since_epoch()).count();
  int64_t start = window_start.load();
  if (now_s != start && window_start.compare_exchange_strong(start, now_s)) in_window = 0;
  if (in_window.fetch_add(1) >= kLinesPerSecond) {
    dropped.fetch_add(1);
    return;
  }
  spdlog::warn("event=auth_denied method={} reason={} token_name={} suppressed_before={}",
               LogValue(method), LogValue(reason), LogValue(name), dropped.exchange(0));
}

std::string OpenSslError() {
  const unsigned long code = ERR_get_error();  // NOLINT(google-runtime-int): OpenSSL's type
  ERR_clear_error();
  if (code == 0) return "no PEM block found";
  char buffer[256];
  ERR_error_string_n(code, buffer, sizeof buffer);
  return buffer;
}

using BioPtr = std::unique_ptr<BIO, decltype(&BIO_free)>;
using X509Ptr = std::unique_ptr<X509, decltype(&X509_free)>;
using KeyPtr = std::unique_ptr<EVP_PKEY, decltype(&EVP_PKEY_free)>;

BioPtr MemoryBio(const std::string& pem) {
  return BioPtr(BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size())), &BIO_free);
}

// The first certificate of a PEM bundle; throws naming `what` and `path` when there is none.
X509Ptr FirstCertificate(const std::string& pem, const std::string& what, const std::string& path) {
  BioPtr bio = MemoryBio(pem);
  X509Ptr cert(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr), &X509_free);
  if (!cert) {
    throw std::invalid_argument(what + " " + path +
                                " holds no PEM certificate (CERTIFICATE block): " + OpenSslError());
  }
  return cert;
}

// Checks that the PEM key parses and belongs to the PEM certificate, so that a wrong pair is a
// clear startup error rather than failed handshakes later.
void CheckKeyPair(const std::string& cert_pem, const std::string& key_pem,
                  const SecurityOptions& o) {
  const X509Ptr cert = FirstCertificate(cert_pem, "--tls-cert", o.tls_cert);
  BioPtr bio = MemoryBio(key_pem);
  KeyPtr key(PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr), &EVP_PKEY_free);
  if (!key) {
    throw std::invalid_argument("--tls-key " + o.tls_key +
                                " holds no unencrypted PEM private key: " + OpenSslError());
  }
  if (X509_check_private_key(cert.get(), key.get()) != 1) {
    ERR_clear_error();
    throw std::invalid_argument("--tls-key " + o.tls_key + " is not the key of --tls-cert " +
                                o.tls_cert);
  }
}

}  // namespace

const char* RoleName(Role role) {
  switch (role) {
    case Role::kPlan:
      return "plan";
    case Role::kAdmin:
      return "admin";
    case Role::kNone:
      break;
  }
  return "none";
}

Role RequiredRole(std::string_view method) {
  if (StartsWith(method, "/grpc.health.v1.Health/")) return Role::kNone;
  static const std::set<std::string_view> kPlanMethods = {
      "/foresight.v1.PlanningService/Session",
      "/foresight.v1.PlanningService/GetOccupancy",
      "/foresight.v1.ModelService/ListModels",
      "/foresight.v1.ModelService/GetModel",
      "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
  };
  return kPlanMethods.count(method) > 0 ? Role::kPlan : Role::kAdmin;
}

TokenTable TokenTable::Parse(std::string_view text, const std::string& source) {
  TokenTable table;
  std::set<std::string> names;
  std::set<std::array<unsigned char, 32>> digests;
  int line_number = 0;
  size_t pos = 0;
  while (pos <= text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(pos, end - pos);
    pos = end + 1;
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    const std::vector<std::string_view> words = SplitWords(line);
    if (words.empty() || words[0].front() == '#') continue;
    const std::string where = source + ":" + std::to_string(line_number) + ": ";
    if (words.size() != 3) {
      throw std::invalid_argument(where + "expected ROLE NAME TOKEN, got " +
                                  std::to_string(words.size()) + " fields");
    }
    Entry e;
    if (words[0] == "plan") {
      e.role = Role::kPlan;
    } else if (words[0] == "admin") {
      e.role = Role::kAdmin;
    } else {
      throw std::invalid_argument(where + "role must be plan or admin, got '" +
                                  std::string(words[0].substr(0, 32)) + "'");
    }
    if (!IsName(words[1])) {
      throw std::invalid_argument(where + "NAME must be 1-64 letters, digits, '.', '_' or '-'");
    }
    e.name = std::string(words[1]);
    const std::string_view token = words[2];
    if (token.size() < kMinTokenChars || token.size() > kMaxTokenChars || !IsB64Token(token)) {
      throw std::invalid_argument(where + "the token of " + e.name +
                                  " must be 16-4096 characters of A-Z a-z 0-9 - . _ ~ "
                                  "+ / (then = padding); e.g. openssl rand -base64 32");
    }
    if (!names.insert(e.name).second) {
      throw std::invalid_argument(where + "NAME " + e.name + " appears twice");
    }
    e.digest = Sha256(token);
    if (!digests.insert(e.digest).second) {
      throw std::invalid_argument(where + "the token of " + e.name +
                                  " is already another line's token");
    }
    table.entries_.push_back(std::move(e));
  }
  if (table.entries_.empty()) throw std::invalid_argument(source + ": no token in the file");
  return table;
}

TokenTable TokenTable::FromFile(const std::string& path) {
  const std::string text = ReadSecretFile(path, "--token-file");
  struct stat st {};
  if (stat(path.c_str(), &st) == 0 && (st.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    spdlog::warn("event=token_file_permissions file={} mode={:o} note={}", LogValue(path),
                 st.st_mode & 0777, LogValue("readable by others than its owner; chmod 600"));
  }
  return Parse(text, path);
}

TokenTable::Match TokenTable::Find(std::string_view token) const {
  const std::array<unsigned char, 32> digest = Sha256(token);
  // Every entry is compared, with no early exit, so the time does not say which line matched.
  size_t found = entries_.size();
  for (size_t i = 0; i < entries_.size(); ++i) {
    const int differs = CRYPTO_memcmp(digest.data(), entries_[i].digest.data(), digest.size());
    found = differs == 0 ? i : found;
  }
  if (found == entries_.size()) return {};
  return {entries_[found].role, entries_[found].name};
}

grpc::Status TokenAuthProcessor::Process(const InputMetadata& auth_metadata,
                                         grpc::AuthContext* context,
                                         OutputMetadata* consumed_auth_metadata,
                                         OutputMetadata* /*response_metadata*/) {
  std::string_view method;
  const auto path = auth_metadata.find(":path");
  if (path != auth_metadata.end())
    method = std::string_view(path->second.data(), path->second.size());
  const Role needed = RequiredRole(method);
  if (needed == Role::kNone) return grpc::Status::OK;

  const auto header = auth_metadata.find("authorization");
  if (header == auth_metadata.end()) {
    LogDenied(method, "no_token", "");
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "this server needs a bearer token (metadata authorization: Bearer TOKEN)");
  }
  const std::string_view value(header->second.data(), header->second.size());
  // The header leaves the call's metadata here: handlers never see the token.
  consumed_auth_metadata->insert(
      std::make_pair(std::string(header->first.data(), header->first.size()), std::string(value)));
  if (!HasBearerScheme(value)) {
    LogDenied(method, "not_bearer", "");
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "the authorization metadata must read 'Bearer TOKEN'");
  }
  const TokenTable::Match match = tokens_.Find(value.substr(7));
  if (match.role == Role::kNone) {
    LogDenied(method, "unknown_token", "");
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "unknown bearer token");
  }
  if (match.role == Role::kPlan && needed == Role::kAdmin) {
    LogDenied(method, "role_plan_needs_admin", match.name);
    return grpc::Status(
        grpc::StatusCode::PERMISSION_DENIED,
        "token " + match.name + " has role plan; " + std::string(method) + " needs role admin");
  }
  context->AddProperty(kRoleProperty, RoleName(match.role));
  context->AddProperty(kNameProperty, match.name);
  return grpc::Status::OK;
}

void SecurityOptions::Validate(const std::string& listen) const {
  auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
  const bool tls = !tls_cert.empty();
  if (tls != !tls_key.empty()) fail("--tls-cert and --tls-key go together");
  if (!tls_client_ca.empty() && !tls) {
    fail("--tls-client-ca (mutual TLS) needs --tls-cert and --tls-key");
  }
  if (tls && insecure) fail("--insecure contradicts --tls-cert: choose one");
  const bool loopback = IsLoopbackAddress(listen);
  if (!tls && !token_file.empty() && !loopback) {
    fail("--token-file on the non-loopback address " + listen +
         " needs TLS (--tls-cert, --tls-key): tokens would cross the network in clear");
  }
  if (!tls && !loopback && !insecure) {
    fail("--listen " + listen +
         " reaches beyond this machine: give --tls-cert and --tls-key (see --help), or "
         "--insecure to serve plaintext on purpose (e.g. behind a TLS-terminating proxy)");
  }
}

std::string ReadSecretFile(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(what + " " + path + ": cannot open the file");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0 || size > kMaxSecretFileBytes) {
    throw std::invalid_argument(what + " " + path + ": not a regular file of at most 1 MiB");
  }
  in.seekg(0);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

std::shared_ptr<grpc::ServerCredentials> MakeServerCredentials(const SecurityOptions& options,
                                                               const std::string& listen) {
  options.Validate(listen);
  std::shared_ptr<grpc::ServerCredentials> credentials;
  if (!options.tls_cert.empty()) {
    grpc::SslServerCredentialsOptions ssl;
    grpc::SslServerCredentialsOptions::PemKeyCertPair pair;
    pair.cert_chain = ReadSecretFile(options.tls_cert, "--tls-cert");
    pair.private_key = ReadSecretFile(options.tls_key, "--tls-key");
    CheckKeyPair(pair.cert_chain, pair.private_key, options);
    ssl.pem_key_cert_pairs.push_back(std::move(pair));
    if (!options.tls_client_ca.empty()) {
      ssl.pem_root_certs = ReadSecretFile(options.tls_client_ca, "--tls-client-ca");
      (void)FirstCertificate(ssl.pem_root_certs, "--tls-client-ca", options.tls_client_ca);
      ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
    }
    credentials = grpc::SslServerCredentials(ssl);
  } else if (!options.token_file.empty()) {
    credentials =
        grpc::experimental::LocalServerCredentials(StartsWith(listen, "unix") ? UDS : LOCAL_TCP);
  } else {
    return grpc::InsecureServerCredentials();
  }
  if (!options.token_file.empty()) {
    credentials->SetAuthMetadataProcessor(
        std::make_shared<TokenAuthProcessor>(TokenTable::FromFile(options.token_file)));
  }
  return credentials;
}

}  // namespace foresight::server
