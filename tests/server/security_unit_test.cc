// The server's token table, method-to-role map and address checks (server/security.h).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "core/common/address.h"
#include "server/security.h"

namespace foresight::server {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kAdmin[] = "AAAAbbbbCCCCdddd0123==";
constexpr char kPlan[] = "plan-token_with.all~chars+/0";

std::string ParseError(const std::string& text) {
  try {
    (void)TokenTable::Parse(text, "tokens");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(TokenTable, FindsEachTokensRoleAndNameAndNothingElse) {
  const TokenTable t = TokenTable::Parse(
      std::string("# comment\n\n  admin   ops  ") + kAdmin + "\r\nplan\tcell-7\t" + kPlan + "\n",
      "tokens");
  EXPECT_EQ(t.size(), 2u);
  EXPECT_EQ(t.Find(kAdmin).role, Role::kAdmin);
  EXPECT_EQ(t.Find(kAdmin).name, "ops");
  EXPECT_EQ(t.Find(kPlan).role, Role::kPlan);
  EXPECT_EQ(t.Find(kPlan).name, "cell-7");
  const std::string admin(kAdmin);
  for (const std::string& other :
       {std::string(), admin.substr(0, admin.size() - 1), admin + "x", std::string(" ") + kAdmin,
        std::string("aAAAbbbbCCCCdddd0123==")}) {
    EXPECT_EQ(t.Find(other).role, Role::kNone) << other;
    EXPECT_EQ(t.Find(other).name, "") << other;
  }
}

TEST(TokenTable, RefusesMalformedLinesNamingTheLineButNotTheToken) {
  EXPECT_THAT(ParseError(""), HasSubstr("no token"));
  EXPECT_THAT(ParseError("# only a comment\n"), HasSubstr("no token"));
  EXPECT_THAT(ParseError(std::string("root ops ") + kAdmin), HasSubstr("tokens:1: role must be"));
  EXPECT_THAT(ParseError(std::string("\nadmin ") + kAdmin), HasSubstr("tokens:2: expected ROLE"));
  EXPECT_THAT(ParseError(std::string("admin ops ") + kAdmin + " extra"), HasSubstr("4 fields"));
  EXPECT_THAT(ParseError("admin bad/name " + std::string(kAdmin)), HasSubstr("NAME must be"));
  const std::string weak = ParseError("admin ops tooShort123");
  EXPECT_THAT(weak, HasSubstr("16-4096 characters"));
  EXPECT_THAT(weak, Not(HasSubstr("tooShort123")));
  const std::string bad_chars = ParseError("admin ops 0123456789abcdef\"quoted\"");
  EXPECT_THAT(bad_chars, HasSubstr("16-4096 characters"));
  EXPECT_THAT(ParseError("admin ops 0123456789abcdef=x"), HasSubstr("16-4096"));  // = only at end
  EXPECT_THAT(ParseError(std::string("admin a ") + kAdmin + "\nplan a " + kPlan),
              HasSubstr("tokens:2: NAME a appears twice"));
  const std::string dup = ParseError(std::string("admin a ") + kAdmin + "\nplan b " + kAdmin);
  EXPECT_THAT(dup, HasSubstr("tokens:2: the token of b is already another line's token"));
  EXPECT_THAT(dup, Not(HasSubstr(kAdmin)));
  EXPECT_THAT(ParseError("plan a " + std::string(5000, 'x')), HasSubstr("16-4096"));
}

TEST(RequiredRole, PlanningAndReadingNeedPlanChangesNeedAdminHealthNothing) {
  EXPECT_EQ(RequiredRole("/grpc.health.v1.Health/Check"), Role::kNone);
  EXPECT_EQ(RequiredRole("/grpc.health.v1.Health/Watch"), Role::kNone);
  EXPECT_EQ(RequiredRole("/foresight.v1.PlanningService/Session"), Role::kPlan);
  EXPECT_EQ(RequiredRole("/foresight.v1.PlanningService/GetOccupancy"), Role::kPlan);
  EXPECT_EQ(RequiredRole("/foresight.v1.ModelService/ListModels"), Role::kPlan);
  EXPECT_EQ(RequiredRole("/foresight.v1.ModelService/GetModel"), Role::kPlan);
  EXPECT_EQ(RequiredRole("/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo"),
            Role::kPlan);
  EXPECT_EQ(RequiredRole("/foresight.v1.ModelService/UploadModel"), Role::kAdmin);
  EXPECT_EQ(RequiredRole("/foresight.v1.ModelService/TrainModel"), Role::kAdmin);
  EXPECT_EQ(RequiredRole("/foresight.v1.ModelService/DeleteModel"), Role::kAdmin);
  // Unknown methods and near misses are closed.
  EXPECT_EQ(RequiredRole("/foresight.v1.ModelService/ListModelsX"), Role::kAdmin);
  EXPECT_EQ(RequiredRole("/foresight.v2.PlanningService/Session"), Role::kAdmin);
  EXPECT_EQ(RequiredRole(""), Role::kAdmin);
  EXPECT_EQ(RequiredRole("/grpc.health.v1.HealthX/Check"), Role::kAdmin);
}

TEST(IsLoopbackAddress, OnlyThisMachine) {
  for (const char* a : {"127.0.0.1:50051", "127.1.2.3:0", "localhost:1", "[::1]:50051",
                        "unix:/tmp/foresight.sock"}) {
    EXPECT_TRUE(foresight::IsLoopbackAddress(a)) << a;
  }
  for (const char* a : {"0.0.0.0:50051", "[::]:50051", "10.0.0.1:1", "128.0.0.1:1",
                        "example.org:443", "[::ffff:127.0.0.1]:1", "localhost.example:1", ""}) {
    EXPECT_FALSE(foresight::IsLoopbackAddress(a)) << a;
  }
}

std::string ValidateError(const SecurityOptions& o, const std::string& listen) {
  try {
    o.Validate(listen);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(SecurityOptions, RefusesPlaintextBeyondLoopbackAndHalfConfiguredTls) {
  SecurityOptions o;
  EXPECT_EQ(ValidateError(o, "127.0.0.1:0"), "");
  EXPECT_THAT(ValidateError(o, "0.0.0.0:50051"), HasSubstr("--insecure"));
  o.insecure = true;
  EXPECT_EQ(ValidateError(o, "0.0.0.0:50051"), "");
  o.token_file = "tokens";
  EXPECT_THAT(ValidateError(o, "0.0.0.0:50051"), HasSubstr("needs TLS"));
  EXPECT_EQ(ValidateError(o, "127.0.0.1:0"), "");
  o = SecurityOptions();
  o.tls_cert = "cert.pem";
  EXPECT_THAT(ValidateError(o, "0.0.0.0:1"), HasSubstr("go together"));
  o.tls_key = "key.pem";
  EXPECT_EQ(ValidateError(o, "0.0.0.0:1"), "");
  o.insecure = true;
  EXPECT_THAT(ValidateError(o, "0.0.0.0:1"), HasSubstr("contradicts"));
  o = SecurityOptions();
  o.tls_client_ca = "ca.pem";
  EXPECT_THAT(ValidateError(o, "127.0.0.1:1"), HasSubstr("mutual TLS"));
}

}  // namespace
}  // namespace foresight::server
