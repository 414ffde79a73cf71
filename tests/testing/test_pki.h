#pragma once

// Certificates for the TLS tests, made by the openssl command (Debian's openssl package) in a
// temporary directory when the test runs: nothing secret is kept in the repository.
#include <stdexcept>
#include <string>

#include "tests/testing/run_command.h"
#include "tests/testing/temp_dir.h"

namespace foresight::testing {

// A test CA with a server certificate for localhost / 127.0.0.1 and a client certificate, plus a
// second, unrelated CA with its own client certificate (what mutual TLS must refuse). Every
// member is a PEM file path; keys are unencrypted P-256 keys; certificates last 2 days.
struct TestPki {
  std::string ca_cert;
  std::string server_cert;
  std::string server_key;
  std::string client_cert;
  std::string client_key;
  std::string rogue_ca_cert;
  std::string rogue_client_cert;
  std::string rogue_client_key;
};

namespace internal {

inline void RunOpenSsl(const std::string& args) {
  const CommandRun r = RunCommand("openssl " + args);
  if (r.exit_code != 0) throw std::runtime_error("openssl " + args + " failed: " + r.out);
}

inline void MakeCa(const TempDir& dir, const std::string& name) {
  RunOpenSsl(
      "req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 2 -subj '/CN=" +
      name + "' -keyout " + dir.File(name + ".key") + " -out " + dir.File(name + ".pem"));
}

// A leaf certificate `name` signed by CA `ca`, with the extensions of `ext` (an openssl
// extension file's lines).
inline void MakeLeaf(const TempDir& dir, const std::string& ca, const std::string& name,
                     const std::string& subject, const std::string& ext) {
  const std::string ext_file = dir.Write(name + ".ext", ext);
  RunOpenSsl("req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -subj '/CN=" + subject +
             "' -keyout " + dir.File(name + ".key") + " -out " + dir.File(name + ".csr"));
  RunOpenSsl("x509 -req -days 2 -in " + dir.File(name + ".csr") + " -CA " + dir.File(ca + ".pem") +
             " -CAkey " + dir.File(ca + ".key") + " -CAcreateserial -CAserial " +
             dir.File(ca + ".srl") + " -extfile " + ext_file + " -out " + dir.File(name + ".pem"));
}

}  // namespace internal

// Makes the certificates in `dir`. Throws std::runtime_error when openssl fails.
inline TestPki MakeTestPki(const TempDir& dir) {
  internal::MakeCa(dir, "ca");
  internal::MakeCa(dir, "rogue-ca");
  internal::MakeLeaf(dir, "ca", "server", "localhost",
                     "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n");
  internal::MakeLeaf(dir, "ca", "client", "planner-client", "extendedKeyUsage=clientAuth\n");
  internal::MakeLeaf(dir, "rogue-ca", "rogue-client", "rogue-client",
                     "extendedKeyUsage=clientAuth\n");
  TestPki p;
  p.ca_cert = dir.File("ca.pem");
  p.server_cert = dir.File("server.pem");
  p.server_key = dir.File("server.key");
  p.client_cert = dir.File("client.pem");
  p.client_key = dir.File("client.key");
  p.rogue_ca_cert = dir.File("rogue-ca.pem");
  p.rogue_client_cert = dir.File("rogue-client.pem");
  p.rogue_client_key = dir.File("rogue-client.key");
  return p;
}

}  // namespace foresight::testing
