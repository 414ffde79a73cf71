// End-to-end tests of foresight-server's transport security and bearer tokens: TLS, mutual TLS,
// token roles and the refusal of plaintext beyond loopback, against the real server process with
// certificates made by openssl in the test, and the `foresight` RPC commands' matching options.
#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "foresight/v1/model_service.grpc.pb.h"
#include "tests/server/server_process.h"
#include "tests/testing/run_command.h"
#include "tests/testing/temp_dir.h"
#include "tests/testing/test_pki.h"

namespace foresight {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using testing::ServerProcess;
using testing::TempDir;
using testing::TestPki;

constexpr char kAdminToken[] = "admin-0123456789abcdefXYZ";
constexpr char kPlanToken[] = "plan-0123456789abcdefXYZ+/=";

class SecurityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    pki_ = new TestPki(testing::MakeTestPki(*dir_));
    token_file_ = new std::string(dir_->Write("tokens", std::string("# role name token\n") +
                                                            "admin ops " + kAdminToken + "\n" +
                                                            "plan cell-7 " + kPlanToken + "\n"));
  }
  static void TearDownTestSuite() {
    delete token_file_;
    delete pki_;
    delete dir_;
  }

  std::string models() const { return models_.path(); }

  static std::shared_ptr<grpc::ChannelCredentials> Tls(bool client_cert = false,
                                                       bool rogue = false) {
    grpc::SslCredentialsOptions o;
    o.pem_root_certs = testing::ReadFile(pki_->ca_cert);
    if (client_cert) {
      o.pem_cert_chain = testing::ReadFile(rogue ? pki_->rogue_client_cert : pki_->client_cert);
      o.pem_private_key = testing::ReadFile(rogue ? pki_->rogue_client_key : pki_->client_key);
    }
    return grpc::SslCredentials(o);
  }

  // The status of ListModels over `credentials`, with `token` as bearer token ("" = none).
  static grpc::Status List(const ServerProcess& server,
                           const std::shared_ptr<grpc::ChannelCredentials>& credentials,
                           const std::string& token = "") {
    auto stub = v1::ModelService::NewStub(grpc::CreateChannel(server.address(), credentials));
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
    v1::ListModelsRequest req;
    v1::ListModelsResponse resp;
    return stub->ListModels(&ctx, req, &resp);
  }

  // DeleteModel of a model that does not exist: NOT_FOUND once authorised.
  static grpc::Status Delete(const std::shared_ptr<grpc::Channel>& channel,
                             const std::string& token) {
    auto stub = v1::ModelService::NewStub(channel);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
    v1::DeleteModelRequest req;
    req.set_model_id("nope");
    v1::DeleteModelResponse resp;
    return stub->DeleteModel(&ctx, req, &resp);
  }

  static grpc::Status Upload(const std::shared_ptr<grpc::Channel>& channel,
                             const std::string& token) {
    auto stub = v1::ModelService::NewStub(channel);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
    v1::UploadModelRequest req;
    req.set_bundle("not a bundle");
    v1::UploadModelResponse resp;
    return stub->UploadModel(&ctx, req, &resp);
  }

  std::vector<std::string> TlsArgs() const {
    return {"--tls-cert", pki_->server_cert, "--tls-key", pki_->server_key};
  }

  static TempDir* dir_;
  static TestPki* pki_;
  static std::string* token_file_;
  TempDir models_;
};

TempDir* SecurityTest::dir_ = nullptr;
TestPki* SecurityTest::pki_ = nullptr;
std::string* SecurityTest::token_file_ = nullptr;

TEST_F(SecurityTest, TlsServesVerifyingClientsAndRefusesPlaintextAndStrangers) {
  ServerProcess server(models(), TlsArgs());
  ASSERT_TRUE(server.started()) << server.log();
  server.set_credentials(Tls());
  ASSERT_TRUE(server.WaitServing()) << server.log();
  EXPECT_THAT(server.log(), HasSubstr("tls=true"));

  EXPECT_TRUE(List(server, Tls()).ok());
  EXPECT_EQ(List(server, grpc::InsecureChannelCredentials()).error_code(),
            grpc::StatusCode::UNAVAILABLE);
  // A client that trusts another CA refuses the server's certificate.
  grpc::SslCredentialsOptions other;
  other.pem_root_certs = testing::ReadFile(pki_->rogue_ca_cert);
  EXPECT_EQ(List(server, grpc::SslCredentials(other)).error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(server.Terminate().code, 0);
}

TEST_F(SecurityTest, MutualTlsNeedsAClientCertificateOfTheClientCa) {
  std::vector<std::string> args = TlsArgs();
  args.insert(args.end(), {"--tls-client-ca", pki_->ca_cert});
  ServerProcess server(models(), args);
  ASSERT_TRUE(server.started()) << server.log();
  server.set_credentials(Tls(/*client_cert=*/true));
  ASSERT_TRUE(server.WaitServing()) << server.log();

  EXPECT_TRUE(List(server, Tls(true)).ok());
  EXPECT_EQ(List(server, Tls(false)).error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(List(server, Tls(true, /*rogue=*/true)).error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(server.Terminate().code, 0);
}

// The roles over TLS: health needs no token, plan lists but may not change models, admin may.
TEST_F(SecurityTest, TokensGrantTheirRolesOverTlsAndAreNeverLogged) {
  std::vector<std::string> args = TlsArgs();
  args.insert(args.end(), {"--token-file", *token_file_});
  ServerProcess server(models(), args);
  ASSERT_TRUE(server.started()) << server.log();
  server.set_credentials(Tls());
  ASSERT_TRUE(server.WaitServing()) << server.log();  // health: no token
  const std::shared_ptr<grpc::Channel> channel = server.NewChannel();

  EXPECT_EQ(List(server, Tls()).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(List(server, Tls(), "wrong-token-0123456789abcdef").error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  // A prefix of a real token is not that token.
  EXPECT_EQ(List(server, Tls(), std::string(kAdminToken).substr(0, 20)).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_TRUE(List(server, Tls(), kPlanToken).ok());
  EXPECT_TRUE(List(server, Tls(), kAdminToken).ok());

  const grpc::Status plan_delete = Delete(channel, kPlanToken);
  EXPECT_EQ(plan_delete.error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_THAT(plan_delete.error_message(), HasSubstr("cell-7"));
  EXPECT_EQ(Upload(channel, kPlanToken).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(Delete(channel, "").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  // Past authorisation the handlers answer as usual.
  EXPECT_EQ(Delete(channel, kAdminToken).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Upload(channel, kAdminToken).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  // Call credentials (what the CLI and the Python client use) work like the raw header.
  auto with_token =
      grpc::CompositeChannelCredentials(Tls(), grpc::AccessTokenCredentials(kAdminToken));
  EXPECT_EQ(Delete(grpc::CreateChannel(server.address(), with_token), "").error_code(),
            grpc::StatusCode::NOT_FOUND);

  EXPECT_EQ(server.Terminate().code, 0);
  const std::string log = server.log();
  EXPECT_THAT(log, HasSubstr("event=auth_denied"));
  EXPECT_THAT(log, HasSubstr("token_name=cell-7"));
  EXPECT_THAT(log, Not(HasSubstr(kAdminToken)));
  EXPECT_THAT(log, Not(HasSubstr(kPlanToken)));
  EXPECT_THAT(log, Not(HasSubstr("wrong-token")));
}

// Tokens on loopback without TLS: the server uses gRPC's local credentials, plaintext clients
// still connect and the token check is the same.
TEST_F(SecurityTest, TokensOnLoopbackWithoutTls) {
  ServerProcess server(models(), {"--token-file", *token_file_});
  ASSERT_TRUE(server.started()) << server.log();
  ASSERT_TRUE(server.WaitServing()) << server.log();
  EXPECT_EQ(List(server, grpc::InsecureChannelCredentials()).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_TRUE(List(server, grpc::InsecureChannelCredentials(), kPlanToken).ok());
  EXPECT_EQ(Delete(server.channel(), kPlanToken).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(Delete(server.channel(), kAdminToken).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(server.Terminate().code, 0);
}

// What the server refuses to start with: exit 1 and a one-line reason.
TEST_F(SecurityTest, RefusesPlaintextBeyondLoopbackAndBrokenSecuritySettings) {
  const std::string bin = std::string(FORESIGHT_SERVER_BIN) + " --models " + models();
  testing::CommandRun r = testing::RunCommand(bin + " --listen 0.0.0.0:0");
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("--insecure"));
  r = testing::RunCommand(bin + " --listen 0.0.0.0:0 --insecure --token-file " + *token_file_);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("needs TLS"));
  r = testing::RunCommand(bin + " --listen 127.0.0.1:0 --tls-cert " + pki_->server_cert +
                          " --tls-key " + pki_->client_key);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("is not the key of --tls-cert"));
  r = testing::RunCommand(bin + " --listen 127.0.0.1:0 --tls-cert " + pki_->server_key +
                          " --tls-key " + pki_->server_key);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("no PEM certificate"));
  r = testing::RunCommand(bin + " --listen 127.0.0.1:0 --tls-client-ca " + pki_->ca_cert);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  const std::string bad_tokens =
      dir_->Write("bad-tokens", "admin ops short\nplan cell " + std::string(kPlanToken) + "\n");
  r = testing::RunCommand(bin + " --listen 127.0.0.1:0 --token-file " + bad_tokens);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("bad-tokens:1"));
  EXPECT_THAT(r.out, Not(HasSubstr("short")));
}

// --insecure lets a plaintext server listen on every interface (behind a TLS-terminating proxy).
TEST_F(SecurityTest, InsecureListensBeyondLoopbackOnPurpose) {
  TempDir dir;
  const std::string port_file = dir.File("port");
  const pid_t pid = testing::Spawn(
      FORESIGHT_SERVER_BIN,
      {"--models", models(), "--listen", "0.0.0.0:0", "--insecure", "--port-file", port_file},
      dir.File("log"));
  bool listening = false;
  for (int i = 0; i < 6000 && !listening; ++i) {
    listening = !testing::ReadFile(port_file).empty();
    if (!listening) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  kill(pid, SIGTERM);
  const testing::ProcessExit e = testing::WaitExit(pid, std::chrono::seconds(30));
  EXPECT_TRUE(listening) << testing::ReadFile(dir.File("log"));
  EXPECT_TRUE(e.exited && e.code == 0) << testing::ReadFile(dir.File("log"));
}

// `foresight probe` (and every RPC command, through the same options) speaks TLS, mutual TLS and
// tokens.
TEST_F(SecurityTest, CliRpcCommandsSpeakTlsAndTokens) {
  std::vector<std::string> args = TlsArgs();
  args.insert(args.end(), {"--tls-client-ca", pki_->ca_cert, "--token-file", *token_file_});
  ServerProcess server(models(), args);
  ASSERT_TRUE(server.started()) << server.log();
  server.set_credentials(Tls(true));
  ASSERT_TRUE(server.WaitServing()) << server.log();
  const std::string probe =
      std::string(FORESIGHT_CLIENT_BIN) + " probe --timeout 20 --server " + server.address();
  const std::string mtls = " --tls-ca " + pki_->ca_cert + " --tls-cert " + pki_->client_cert +
                           " --tls-key " + pki_->client_key;
  testing::CommandRun r = testing::RunCommand(probe + mtls);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("SERVING"));
  r = testing::RunCommand(probe + " --tls-ca " + pki_->ca_cert);  // no client certificate
  EXPECT_EQ(r.exit_code, 1) << r.out;
  r = testing::RunCommand(probe);  // plaintext
  EXPECT_EQ(r.exit_code, 1) << r.out;

  // replay: with the plan token the session reaches the handler (which knows no such model);
  // without it the server refuses the call before.
  TempDir work;
  std::string motion;
  for (int i = 0; i < 100; ++i) {
    motion += std::to_string(i) + ",-0.18,-1.83,0.76,1.25,0.1,0.03,0.0,1.33,-0.18,-0.37,0.1,0.4\n";
  }
  const std::string replay = std::string(FORESIGHT_CLIENT_BIN) + " replay --tries 1 --speed max " +
                             "--model nope --motion " + work.Write("m.csv", motion) + " --out " +
                             work.File("out") + " --server " + server.address() + mtls;
  const std::string plan_token = work.Write("plan.token", std::string(kPlanToken) + "\n");
  r = testing::RunCommand(replay + " --token-file " + plan_token);
  EXPECT_EQ(r.exit_code, 4) << r.out;
  EXPECT_THAT(r.out, HasSubstr("INVALID_ARGUMENT"));
  EXPECT_THAT(r.out, HasSubstr("nope"));
  r = testing::RunCommand(replay);
  EXPECT_EQ(r.exit_code, 4) << r.out;
  EXPECT_THAT(r.out, HasSubstr("UNAUTHENTICATED"));

  // A token on a plaintext channel to a non-loopback address is refused by the client itself,
  // before any connection.
  r = testing::RunCommand(std::string(FORESIGHT_CLIENT_BIN) +
                          " probe --server foresight.invalid:50051 --timeout 1 --token-file " +
                          plan_token);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("needs --tls"));
  EXPECT_EQ(server.Terminate().code, 0);
}

}  // namespace
}  // namespace foresight
