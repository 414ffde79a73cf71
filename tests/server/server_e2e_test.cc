// End-to-end tests of foresight-server: every test starts the real server process on a loopback
// port, talks to it over gRPC and stops it with SIGTERM.
#include <gmock/gmock.h>
#include <google/protobuf/unknown_field_set.h>
#include <google/protobuf/util/message_differencer.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/impl/rpc_method.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "core/model/bundle.h"
#include "core/model/classifier_config.h"
#include "core/model/training.h"
#include "core/motion/library.h"
#include "core/motion/synth.h"
#include "core/motion/trajectory.h"
#include "foresight/v1/model_service.grpc.pb.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "tests/server/raw_call.h"
#include "tests/server/rpc_errors.h"
#include "tests/server/server_process.h"
#include "tests/testing/temp_dir.h"

namespace foresight {
namespace {

namespace fs = std::filesystem;
using ::testing::Contains;
using ::testing::ElementsAre;
using testing::ErrorReason;
using ::testing::HasSubstr;
using ::testing::Not;
using testing::ServerProcess;
using testing::TempDir;
using ::testing::UnorderedElementsAre;
using testing::ViolationFields;
using HealthStatus = grpc::health::v1::HealthCheckResponse;

constexpr char kModelService[] = "foresight.v1.ModelService";

// A small two-class library: from a common rest posture the right arm reaches forward (class 0)
// or sideways (class 1), with trial-to-trial noise. Deterministic.
motion::MotionLibrary TinyLibrary(int per_class = 5, int postures = 30, uint64_t seed = 7) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.01);
  motion::MotionLibrary lib;
  lib.path = "tiny";
  const Eigen::VectorXd rest = (Eigen::VectorXd(12) << -0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0,
                                1.33, -0.18, -0.37, 0.1, 0.4)
                                   .finished();
  for (int c = 0; c < 2; ++c) {
    motion::MotionClass mc;
    mc.name = c == 0 ? "forward" : "sideways";
    for (int n = 0; n < per_class; ++n) {
      motion::Trajectory t;
      t.time = Eigen::VectorXd::LinSpaced(postures, 0.0, 0.04 * (postures - 1));
      t.timed = true;
      t.q.resize(12, postures);
      for (int i = 0; i < postures; ++i) {
        const double s = i / (postures - 1.0);
        const double phase = s * s * s * (10 - 15 * s + 6 * s * s);  // minimum jerk
        Eigen::VectorXd q = rest;
        q(7) -= 0.8 * phase;
        q(8) += (c == 0 ? 0.6 : -0.4) * phase;
        q(11) += 0.5 * phase;
        for (int d = 0; d < 12; ++d) q(d) += noise(rng);
        t.q.col(i) = q;
      }
      t.source = mc.name + "_" + std::to_string(n);
      mc.trajectories.push_back(t);
    }
    lib.classes.push_back(mc);
  }
  return lib;
}

// Small, fast training settings (the RPC's and the in-process ones agree).
v1::TrainModelStart SmallStart(const std::string& id, const motion::MotionLibrary& lib) {
  v1::TrainModelStart start;
  start.set_model_id(id);
  for (const motion::MotionClass& c : lib.classes) start.add_class_names(c.name);
  start.set_library_name("e2e tiny library");
  start.set_synthetic(true);
  v1::TrainingOptions* o = start.mutable_options();
  o->set_components(2);
  o->set_seed(3);
  o->set_samples_per_trajectory(30);
  o->set_regression_samples(20);
  o->set_voxel_size(0.1);
  o->set_surface_step(0.05);
  return start;
}

model::TrainingParams SmallParams() {
  model::TrainingParams p;
  p.gmm.components = 2;
  p.gmm.seed = 3;
  p.samples_per_trajectory = 30;
  p.regression_samples = 20;
  p.grid.voxel_size = 0.1;
  p.swept.surface_step = 0.05;
  p.threads = 1;
  return p;
}

// A valid bundle's bytes, trained in process once per test program.
const std::string& TinyBundle() {
  static const std::string bytes =
      model::SerializeBundle(*model::TrainMotionModel(TinyLibrary(), SmallParams()));
  return bytes;
}

v1::TrainModelRequest TrajectoryMessage(const motion::Trajectory& t, int class_index) {
  v1::TrainModelRequest r;
  v1::TrainingTrajectory* m = r.mutable_trajectory();
  m->set_class_index(class_index);
  for (int n = 0; n < t.size(); ++n) {
    for (int d = 0; d < motion::kHumanDof; ++d) m->add_positions(t.q(d, n));
    if (t.timed) m->add_times(t.time(n));
  }
  m->set_source(t.source);
  return r;
}

// The whole TrainModel stream for `lib`.
std::vector<v1::TrainModelRequest> TrainMessages(const motion::MotionLibrary& lib,
                                                 const v1::TrainModelStart& start) {
  std::vector<v1::TrainModelRequest> out(1);
  *out[0].mutable_start() = start;
  for (size_t c = 0; c < lib.classes.size(); ++c) {
    for (const motion::Trajectory& t : lib.classes[c].trajectories) {
      out.push_back(TrajectoryMessage(t, static_cast<int>(c)));
    }
  }
  return out;
}

struct TrainOutcome {
  grpc::Status status;
  std::vector<v1::TrainingProgress> progress;
  std::optional<v1::Model> model;
};

// Sends `messages`, half-closes, reads every response.
TrainOutcome Train(const std::shared_ptr<grpc::Channel>& channel,
                   const std::vector<v1::TrainModelRequest>& messages) {
  auto stub = v1::ModelService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(5));
  auto stream = stub->TrainModel(&ctx);
  for (const v1::TrainModelRequest& m : messages) {
    if (!stream->Write(m)) break;  // the server has already answered
  }
  stream->WritesDone();
  TrainOutcome out;
  v1::TrainModelResponse r;
  while (stream->Read(&r)) {
    if (r.has_progress()) out.progress.push_back(r.progress());
    if (r.has_model()) out.model = r.model();
  }
  out.status = stream->Finish();
  return out;
}

// The JSON path of the first element where `a` and `b` differ in type or bits (a float's exact
// value, so that -0.0 and 0.0 differ), with both values; empty if they are the same.
std::string FirstDifference(const nlohmann::json& a, const nlohmann::json& b,
                            const std::string& path = "") {
  const auto show = [](const nlohmann::json& v) {
    if (!v.is_number_float()) return v.dump().substr(0, 80) + " (" + v.type_name() + ")";
    char buf[64];
    std::snprintf(buf, sizeof(buf), "%a (float)", v.get<double>());
    return std::string(buf);
  };
  if (a.type() != b.type() || a.size() != b.size()) {
    return path + ": " + show(a) + " vs " + show(b);
  }
  if (a.is_object()) {
    for (auto it = a.begin(); it != a.end(); ++it) {
      if (!b.contains(it.key())) return path + "/" + it.key() + ": missing";
      std::string d = FirstDifference(it.value(), b[it.key()], path + "/" + it.key());
      if (!d.empty()) return d;
    }
    return "";
  }
  if (a.is_array()) {
    for (size_t i = 0; i < a.size(); ++i) {
      std::string d = FirstDifference(a[i], b[i], path + "/" + std::to_string(i));
      if (!d.empty()) return d;
    }
    return "";
  }
  if (a.is_number_float()) {
    const double x = a.get<double>(), y = b.get<double>();
    uint64_t x_bits = 0, y_bits = 0;
    std::memcpy(&x_bits, &x, sizeof(x));
    std::memcpy(&y_bits, &y, sizeof(y));
    return x_bits == y_bits ? "" : path + ": " + show(a) + " vs " + show(b);
  }
  return a == b ? "" : path + ": " + show(a) + " vs " + show(b);
}

std::unique_ptr<grpc::ClientContext> Context() {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  return ctx;
}

grpc::Status ListIds(const std::shared_ptr<grpc::Channel>& channel, std::vector<std::string>* ids) {
  auto stub = v1::ModelService::NewStub(channel);
  v1::ListModelsResponse resp;
  grpc::Status s = stub->ListModels(Context().get(), v1::ListModelsRequest{}, &resp);
  ids->clear();
  for (const v1::Model& m : resp.models()) ids->push_back(m.model_id());
  return s;
}

grpc::Status Get(const std::shared_ptr<grpc::Channel>& channel, const std::string& id,
                 v1::Model* out) {
  auto stub = v1::ModelService::NewStub(channel);
  v1::GetModelRequest req;
  req.set_model_id(id);
  v1::GetModelResponse resp;
  grpc::Status s = stub->GetModel(Context().get(), req, &resp);
  if (out) *out = resp.model();
  return s;
}

grpc::Status Upload(const std::shared_ptr<grpc::Channel>& channel, const std::string& id,
                    const std::string& bytes, v1::Model* out = nullptr) {
  auto stub = v1::ModelService::NewStub(channel);
  v1::UploadModelRequest req;
  req.set_model_id(id);
  req.set_bundle(bytes);
  v1::UploadModelResponse resp;
  grpc::Status s = stub->UploadModel(Context().get(), req, &resp);
  if (out) *out = resp.model();
  return s;
}

grpc::Status Delete(const std::shared_ptr<grpc::Channel>& channel, const std::string& id) {
  auto stub = v1::ModelService::NewStub(channel);
  v1::DeleteModelRequest req;
  req.set_model_id(id);
  v1::DeleteModelResponse resp;
  return stub->DeleteModel(Context().get(), req, &resp);
}

// SIGTERM, then the exit must be a clean exit(0).
void ExpectCleanExit(ServerProcess& server) {
  const testing::ProcessExit e = server.Terminate();
  EXPECT_TRUE(e.exited) << "signal " << e.signal << "\n" << server.log();
  EXPECT_EQ(e.code, 0) << server.log();
  ::testing::Test::RecordProperty("shutdown_seconds", std::to_string(e.seconds));
}

// Runs `foresight probe` with `args` and returns its exit code.
int Probe(const std::vector<std::string>& args) {
  TempDir dir;
  std::vector<std::string> all = {"probe"};
  all.insert(all.end(), args.begin(), args.end());
  const pid_t pid = testing::Spawn(FORESIGHT_CLIENT_BIN, all, dir.File("probe.log"));
  const testing::ProcessExit e = testing::WaitExit(pid, std::chrono::seconds(60));
  return e.exited ? e.code : -1;
}

// The services grpc.reflection.v1alpha lists, asked without its generated stubs (Debian ships
// none): the request ServerReflectionRequest{list_services: ""} is encoded by hand and the answer
// read field by field (list_services_response = 6, its service = 1, their name = 1). Returns the
// call's status (UNIMPLEMENTED where the server has no reflection).
grpc::Status ReflectedServices(const std::shared_ptr<grpc::Channel>& channel,
                               std::vector<std::string>* names) {
  using google::protobuf::UnknownField;
  using google::protobuf::UnknownFieldSet;
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  const grpc::internal::RpcMethod method(
      "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
      grpc::internal::RpcMethod::BIDI_STREAMING);
  std::unique_ptr<grpc::ClientReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>> stream(
      grpc::internal::ClientReaderWriterFactory<grpc::ByteBuffer, grpc::ByteBuffer>::Create(
          channel.get(), method, &ctx));
  grpc::Slice request(std::string("\x3a\x00", 2));  // field 7, length 0
  grpc::ByteBuffer out(&request, 1);
  grpc::ByteBuffer in;
  if (stream->Write(out) && stream->WritesDone() && stream->Read(&in)) {
    std::vector<grpc::Slice> slices;
    (void)in.Dump(&slices);
    std::string bytes;
    for (const grpc::Slice& s : slices)
      bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    UnknownFieldSet response;
    if (response.ParseFromString(bytes)) {
      for (int i = 0; i < response.field_count(); ++i) {
        if (response.field(i).number() != 6 ||
            response.field(i).type() != UnknownField::TYPE_LENGTH_DELIMITED)
          continue;
        UnknownFieldSet list;
        if (!list.ParseFromString(response.field(i).length_delimited())) continue;
        for (int j = 0; j < list.field_count(); ++j) {
          UnknownFieldSet service;
          if (list.field(j).number() != 1 ||
              list.field(j).type() != UnknownField::TYPE_LENGTH_DELIMITED ||
              !service.ParseFromString(list.field(j).length_delimited()))
            continue;
          for (int k = 0; k < service.field_count(); ++k) {
            if (service.field(k).number() == 1)
              names->push_back(service.field(k).length_delimited());
          }
        }
      }
    }
    while (stream->Read(&in)) {
    }
  }
  return stream->Finish();
}

TEST(ServerE2e, ReflectionListsTheServicesUnlessTurnedOff) {
  TempDir models;
  models.Write("a.fsb", TinyBundle());
  {
    ServerProcess server(models.path());
    ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
    std::vector<std::string> names;
    const grpc::Status s = ReflectedServices(server.channel(), &names);
    EXPECT_TRUE(s.ok()) << s.error_message();
    EXPECT_THAT(names, ::testing::IsSupersetOf(
                           {"foresight.v1.ModelService", "foresight.v1.PlanningService"}));
    ExpectCleanExit(server);
  }
  ServerProcess server(models.path(), {"--no-reflection"});
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  std::vector<std::string> names;
  const grpc::Status s = ReflectedServices(server.channel(), &names);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNIMPLEMENTED) << s.error_message();
  EXPECT_TRUE(names.empty());
  EXPECT_THAT(server.log(), HasSubstr("reflection=false"));
  ExpectCleanExit(server);
}

TEST(ServerE2e, HealthIsNotServingUntilTheModelsAreLoaded) {
  TempDir models;
  models.Write("a.fsb", TinyBundle());
  TempDir gate_dir;
  ServerProcess server(models.path(), {"--load-gate", gate_dir.File("go")});
  ASSERT_TRUE(server.started()) << server.log();

  EXPECT_EQ(server.Health(""), HealthStatus::NOT_SERVING);
  EXPECT_EQ(server.Health(kModelService), HealthStatus::NOT_SERVING);
  std::vector<std::string> ids;
  EXPECT_EQ(ListIds(server.channel(), &ids).error_code(), grpc::StatusCode::UNAVAILABLE);

  gate_dir.Write("go", "");
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  EXPECT_EQ(server.Health(""), HealthStatus::SERVING);
  grpc::StatusCode code = grpc::StatusCode::OK;
  EXPECT_EQ(server.Health("no.such.Service", &code), HealthStatus::UNKNOWN);
  EXPECT_EQ(code, grpc::StatusCode::NOT_FOUND);
  ASSERT_TRUE(ListIds(server.channel(), &ids).ok());
  EXPECT_THAT(ids, ElementsAre("a"));
  ExpectCleanExit(server);
}

TEST(ServerE2e, CorruptBundlesAreSkippedAndTheOthersServed) {
  TempDir models;
  models.Write("a.fsb", TinyBundle());
  models.Write("b.fsb", TinyBundle());
  models.Write("garbage.fsb", "this is not a model bundle");
  models.Write("truncated.fsb", TinyBundle().substr(0, TinyBundle().size() / 2));
  models.Write("bad name.fsb", TinyBundle());  // a valid bundle, but not a valid id
  models.Write("notes.txt", "ignored");
  models.Write(".c.fsb.tmp.12345", "left over by an interrupted write");
  fs::last_write_time(models.File(".c.fsb.tmp.12345"),
                      fs::file_time_type::clock::now() - std::chrono::hours(1));
  // A write in progress in another replica sharing the directory: left alone.
  models.Write(".d.fsb.tmp.1.Xy12Zz", "being written");

  ServerProcess server(models.path());
  ASSERT_TRUE(server.started()) << server.log();
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(server.channel(), &ids).ok());
  EXPECT_THAT(ids, ElementsAre("a", "b"));
  const std::string log = server.log();
  EXPECT_THAT(log, HasSubstr("event=model_skipped file=" + models.File("garbage.fsb")));
  EXPECT_THAT(log, HasSubstr("event=model_skipped file=" + models.File("truncated.fsb")));
  EXPECT_THAT(log, HasSubstr("not a valid model id"));
  EXPECT_FALSE(fs::exists(models.File(".c.fsb.tmp.12345")));
  EXPECT_TRUE(fs::exists(models.File(".d.fsb.tmp.1.Xy12Zz")));
  EXPECT_TRUE(fs::exists(models.File("garbage.fsb"))) << "skipped files are left alone";
  ExpectCleanExit(server);
}

TEST(ServerE2e, TrainGetListUploadDeleteAndRestart) {
  TempDir models;
  auto server = std::make_unique<ServerProcess>(models.path());
  ASSERT_TRUE(server->started()) << server->log();
  ASSERT_TRUE(server->WaitServing(kModelService)) << server->log();
  const std::shared_ptr<grpc::Channel> ch = server->channel();

  const motion::MotionLibrary lib = TinyLibrary();
  const TrainOutcome trained = Train(ch, TrainMessages(lib, SmallStart("tiny", lib)));
  ASSERT_TRUE(trained.status.ok()) << trained.status.error_message() << "\n" << server->log();
  ASSERT_FALSE(trained.progress.empty());
  EXPECT_EQ(trained.progress.front().stage(), v1::TRAINING_STAGE_RECEIVING);
  EXPECT_EQ(trained.progress.back().stage(), v1::TRAINING_STAGE_SAVING);
  ASSERT_TRUE(trained.model.has_value());
  const v1::Model& m = *trained.model;
  EXPECT_EQ(m.model_id(), "tiny");
  ASSERT_EQ(m.classes_size(), 2);
  EXPECT_EQ(m.classes(0).name(), "forward");
  EXPECT_EQ(m.classes(1).name(), "sideways");
  for (const v1::ModelClass& c : m.classes()) {
    EXPECT_EQ(c.components(), 2);
    EXPECT_EQ(c.stats().trajectories_used(), 5);
    EXPECT_EQ(c.regression_samples(), 20);
    EXPECT_GT(c.swept_voxels(), 0);
  }
  ASSERT_EQ(m.dof_names_size(), motion::kHumanDof);
  for (int d = 0; d < motion::kHumanDof; ++d) EXPECT_EQ(m.dof_names(d), motion::HumanDofNames()[d]);
  EXPECT_DOUBLE_EQ(m.grid().voxel_size(), 0.1);
  EXPECT_EQ(m.training().library(), "e2e tiny library");
  EXPECT_TRUE(m.training().synthetic());
  EXPECT_EQ(m.training().seed(), 3u);
  EXPECT_GT(m.create_time().seconds(), 0);

  // Persisted atomically as <id>.fsb, readable by the core loader.
  ASSERT_TRUE(fs::exists(models.File("tiny.fsb")));
  EXPECT_EQ(m.bundle_size(), static_cast<int64_t>(fs::file_size(models.File("tiny.fsb"))));
  EXPECT_EQ(model::ReadBundleFile(models.File("tiny.fsb"))->num_classes(), 2);

  v1::Model got;
  ASSERT_TRUE(Get(ch, "tiny", &got).ok());
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(got, m));

  // Upload the trained file again under another id, and once without an id.
  const std::string bytes = testing::ReadFile(models.File("tiny.fsb"));
  v1::Model copy;
  ASSERT_TRUE(Upload(ch, "copy", bytes, &copy).ok());
  EXPECT_EQ(copy.model_id(), "copy");
  EXPECT_EQ(copy.classes_size(), 2);
  EXPECT_TRUE(fs::exists(models.File("copy.fsb")));
  v1::Model anonymous;
  ASSERT_TRUE(Upload(ch, "", TinyBundle(), &anonymous).ok());
  EXPECT_THAT(anonymous.model_id(), ::testing::MatchesRegex("model-[0-9a-f]{16}"));
  EXPECT_EQ(Upload(ch, "", TinyBundle()).error_code(), grpc::StatusCode::ALREADY_EXISTS);
  EXPECT_EQ(Upload(ch, "copy", bytes).error_code(), grpc::StatusCode::ALREADY_EXISTS);

  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(ch, &ids).ok());
  EXPECT_THAT(ids, ElementsAre("copy", anonymous.model_id(), "tiny"));

  ASSERT_TRUE(Delete(ch, "copy").ok());
  EXPECT_FALSE(fs::exists(models.File("copy.fsb")));
  EXPECT_EQ(Get(ch, "copy", nullptr).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Delete(ch, "copy").error_code(), grpc::StatusCode::NOT_FOUND);

  // A restarted server finds what was stored.
  ExpectCleanExit(*server);
  server = std::make_unique<ServerProcess>(models.path());
  ASSERT_TRUE(server->started()) << server->log();
  ASSERT_TRUE(server->WaitServing(kModelService)) << server->log();
  ASSERT_TRUE(ListIds(server->channel(), &ids).ok());
  EXPECT_THAT(ids, ElementsAre(anonymous.model_id(), "tiny"));
  ASSERT_TRUE(Get(server->channel(), "tiny", &got).ok());
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(got, m));
  ExpectCleanExit(*server);
}

// A message names its field once, in the API's words: "bundle: not a Foresight model bundle",
// never "bundle: bundle: ...".
TEST(ServerE2e, UploadErrorsNameTheFieldOnce) {
  TempDir models;
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const grpc::Status garbage = Upload(server.channel(), "g", "certainly not a bundle");
  EXPECT_EQ(garbage.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(garbage.error_message(), "bundle: not a Foresight model bundle (bad magic)");
  const grpc::Status truncated =
      Upload(server.channel(), "t", TinyBundle().substr(0, TinyBundle().size() - 10));
  EXPECT_THAT(truncated.error_message(), ::testing::StartsWith("bundle: truncated"));
  EXPECT_THAT(truncated.error_message(), Not(HasSubstr("bundle: bundle")));
  ExpectCleanExit(server);
}

TEST(ServerE2e, MalformedUploadsAndIdsAreInvalidArgument) {
  TempDir models;
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const std::shared_ptr<grpc::Channel> ch = server.channel();

  const grpc::Status garbage = Upload(ch, "g", "certainly not a bundle");
  EXPECT_EQ(garbage.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(garbage), ElementsAre("bundle"));
  EXPECT_THAT(garbage.error_message(), HasSubstr("not a Foresight model bundle"));

  const grpc::Status truncated = Upload(ch, "t", TinyBundle().substr(0, TinyBundle().size() - 10));
  EXPECT_EQ(truncated.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(truncated), ElementsAre("bundle"));

  EXPECT_THAT(ViolationFields(Upload(ch, "e", "")), ElementsAre("bundle"));
  const grpc::Status evil = Upload(ch, "../evil", TinyBundle());
  EXPECT_EQ(evil.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(evil), ElementsAre("model_id"));
  EXPECT_FALSE(fs::exists(fs::path(models.path()).parent_path() / "evil.fsb"));
  EXPECT_THAT(ViolationFields(Get(ch, "", nullptr)), ElementsAre("model_id"));
  EXPECT_THAT(ViolationFields(Delete(ch, "a/b")), ElementsAre("model_id"));

  EXPECT_EQ(Get(ch, "nope", nullptr).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Delete(ch, "nope").error_code(), grpc::StatusCode::NOT_FOUND);

  // Nothing was stored, and the server still answers.
  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(ch, &ids).ok());
  EXPECT_TRUE(ids.empty());
  EXPECT_TRUE(fs::is_empty(models.path()));
  ExpectCleanExit(server);
}

TEST(ServerE2e, TrainModelRejectsMalformedAndOutOfOrderStreams) {
  TempDir models;
  models.Write("taken.fsb", TinyBundle());
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const std::shared_ptr<grpc::Channel> ch = server.channel();
  const motion::MotionLibrary lib = TinyLibrary();
  const std::vector<v1::TrainModelRequest> good = TrainMessages(lib, SmallStart("fresh", lib));

  {  // A trajectory before start.
    const TrainOutcome r = Train(ch, {good[1]});
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION)
        << r.status.error_message();
  }
  {  // Two starts.
    const TrainOutcome r = Train(ch, {good[0], good[0]});
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  }
  {  // No message at all.
    const TrainOutcome r = Train(ch, {});
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  }
  {  // An empty envelope.
    const TrainOutcome r = Train(ch, {v1::TrainModelRequest{}});
    EXPECT_THAT(ViolationFields(r.status), ElementsAre("request"));
  }
  {  // Wrong DoF count: 13 values are not 12 x N.
    v1::TrainModelRequest bad = good[1];
    bad.mutable_trajectory()->clear_positions();
    for (int i = 0; i < 13; ++i) bad.mutable_trajectory()->add_positions(0.1);
    const TrainOutcome r = Train(ch, {good[0], bad});
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(ViolationFields(r.status), Contains("trajectory.positions"));
  }
  {  // NaN in a posture.
    v1::TrainModelRequest bad = good[1];
    bad.mutable_trajectory()->set_positions(30, std::numeric_limits<double>::quiet_NaN());
    const TrainOutcome r = Train(ch, {good[0], bad});
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(ViolationFields(r.status), ElementsAre("trajectory.positions[30]"));
    EXPECT_THAT(r.status.error_message(), HasSubstr("TorsoZ"));
  }
  // Finite values beyond any human posture: 1e200 once made every GMM component collapse and the
  // failed invariant abort the whole server. Every magnitude from 1e160 up is refused by field.
  for (const double huge : {1e160, 1e200, -1e300, std::numeric_limits<double>::max()}) {
    v1::TrainModelRequest bad = good[1];
    bad.mutable_trajectory()->set_positions(14, huge);
    const TrainOutcome r = Train(ch, {good[0], bad});
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << huge;
    EXPECT_THAT(ViolationFields(r.status), ElementsAre("trajectory.positions")) << huge;
    EXPECT_THAT(r.status.error_message(), HasSubstr("outside the human model's range")) << huge;
    v1::TrainModelRequest late = good[1];
    late.mutable_trajectory()->set_times(2, huge);
    const TrainOutcome t = Train(ch, {good[0], late});
    EXPECT_THAT(ViolationFields(t.status), ElementsAre("trajectory.times[2]")) << huge;
  }
  {  // Unknown class, times going backwards.
    v1::TrainModelRequest bad = good[1];
    bad.mutable_trajectory()->set_class_index(5);
    bad.mutable_trajectory()->set_times(3, -1.0);
    const TrainOutcome r = Train(ch, {good[0], bad});
    EXPECT_THAT(ViolationFields(r.status),
                UnorderedElementsAre("trajectory.class_index", "trajectory.times[3]"));
  }
  {  // A class without trajectories.
    std::vector<v1::TrainModelRequest> only_first(good.begin(), good.begin() + 6);
    const TrainOutcome r = Train(ch, only_first);
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(ViolationFields(r.status), ElementsAre("start.class_names[1]"));
  }
  {  // Bad settings in start: one class, too many components, a negative grid.
    v1::TrainModelRequest bad = good[0];
    bad.mutable_start()->mutable_class_names()->RemoveLast();
    bad.mutable_start()->mutable_options()->set_components(5000);
    bad.mutable_start()->mutable_options()->mutable_grid()->set_nx(-4);
    const TrainOutcome r = Train(ch, {bad});
    EXPECT_THAT(ViolationFields(r.status),
                ::testing::IsSupersetOf(
                    {"start.class_names", "start.options.components", "start.options.grid.nx"}));
  }
  {  // An id that is taken.
    std::vector<v1::TrainModelRequest> taken = good;
    taken[0].mutable_start()->set_model_id("taken");
    const TrainOutcome r = Train(ch, taken);
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
  }
  {  // Well formed, but the trainer refuses it: more Gaussians than postures per class.
    std::vector<v1::TrainModelRequest> big = good;
    big[0].mutable_start()->mutable_options()->set_components(900);
    const TrainOutcome r = Train(ch, big);
    EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(r.status.error_message(), HasSubstr("cannot be trained"));
  }

  // None of that stored anything or disturbed the server: a good stream trains.
  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(ch, &ids).ok());
  EXPECT_THAT(ids, ElementsAre("taken"));
  const TrainOutcome ok = Train(ch, good);
  EXPECT_TRUE(ok.status.ok()) << ok.status.error_message();
  ExpectCleanExit(server);
}

TEST(ServerE2e, TrainingCapGivesResourceExhausted) {
  TempDir models;
  ServerProcess server(models.path(), {"--max-trainings", "1"});
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const motion::MotionLibrary lib = TinyLibrary();
  const std::vector<v1::TrainModelRequest> messages = TrainMessages(lib, SmallStart("first", lib));

  // The first call holds the only slot once its start is acknowledged.
  auto stub = v1::ModelService::NewStub(server.channel());
  grpc::ClientContext ctx;
  auto first = stub->TrainModel(&ctx);
  ASSERT_TRUE(first->Write(messages[0]));
  v1::TrainModelResponse ack;
  ASSERT_TRUE(first->Read(&ack));
  EXPECT_EQ(ack.progress().stage(), v1::TRAINING_STAGE_RECEIVING);

  std::vector<v1::TrainModelRequest> other = messages;
  other[0].mutable_start()->set_model_id("second");
  const TrainOutcome second = Train(server.NewChannel(), other);
  EXPECT_EQ(second.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(ErrorReason(second.status), "TRAINING_CAP_REACHED");

  for (size_t i = 1; i < messages.size(); ++i) ASSERT_TRUE(first->Write(messages[i]));
  first->WritesDone();
  std::optional<v1::Model> model;
  v1::TrainModelResponse r;
  while (first->Read(&r)) {
    if (r.has_model()) model = r.model();
  }
  EXPECT_TRUE(first->Finish().ok());
  ASSERT_TRUE(model.has_value());
  EXPECT_EQ(model->model_id(), "first");
  ExpectCleanExit(server);
}

TEST(ServerE2e, ClientThatDisconnectsMidStreamStoresNothingAndFreesItsSlot) {
  TempDir models;
  ServerProcess server(models.path(), {"--max-trainings", "1"});
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const motion::MotionLibrary lib = TinyLibrary();
  {
    const std::vector<v1::TrainModelRequest> messages = TrainMessages(lib, SmallStart("gone", lib));
    auto channel = server.NewChannel();
    auto stub = v1::ModelService::NewStub(channel);
    grpc::ClientContext ctx;
    auto stream = stub->TrainModel(&ctx);
    ASSERT_TRUE(stream->Write(messages[0]));
    v1::TrainModelResponse ack;
    ASSERT_TRUE(stream->Read(&ack));
    ASSERT_TRUE(stream->Write(messages[1]));
    ASSERT_TRUE(stream->Write(messages[2]));
    ctx.TryCancel();
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  // The slot comes back once the server has seen the cancellation (bounded wait).
  const std::vector<v1::TrainModelRequest> after = TrainMessages(lib, SmallStart("after", lib));
  TrainOutcome r;
  for (int attempt = 0; attempt < 300; ++attempt) {
    r = Train(server.channel(), after);
    if (r.status.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_TRUE(r.status.ok()) << r.status.error_message();
  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(server.channel(), &ids).ok());
  EXPECT_THAT(ids, ElementsAre("after"));
  EXPECT_FALSE(fs::exists(models.File("gone.fsb")));
  ExpectCleanExit(server);
}

TEST(ServerE2e, SigtermEndsLiveStreamsWithUnavailableAndExitsZero) {
  TempDir models;
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const motion::MotionLibrary lib = TinyLibrary();
  const std::vector<v1::TrainModelRequest> messages = TrainMessages(lib, SmallStart("held", lib));
  auto stub = v1::ModelService::NewStub(server.channel());
  grpc::ClientContext ctx;
  auto stream = stub->TrainModel(&ctx);
  ASSERT_TRUE(stream->Write(messages[0]));
  v1::TrainModelResponse ack;
  ASSERT_TRUE(stream->Read(&ack));

  const testing::ProcessExit e = server.Terminate();
  v1::TrainModelResponse r;
  while (stream->Read(&r)) {
  }
  const grpc::Status status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
  EXPECT_TRUE(e.exited) << server.log();
  EXPECT_EQ(e.code, 0) << server.log();
  RecordProperty("shutdown_seconds", std::to_string(e.seconds));
  EXPECT_THAT(server.log(), HasSubstr("event=shutdown_done"));
  EXPECT_FALSE(fs::exists(models.File("held.fsb")));
}

TEST(ServerE2e, SecondServerOnTheSamePortFailsLoudly) {
  TempDir models;
  ServerProcess first(models.path());
  ASSERT_TRUE(first.WaitServing()) << first.log();
  TempDir dir;
  const pid_t pid =
      testing::Spawn(FORESIGHT_SERVER_BIN, {"--models", models.path(), "--listen", first.address()},
                     dir.File("log"));
  const testing::ProcessExit e = testing::WaitExit(pid, std::chrono::seconds(60));
  EXPECT_TRUE(e.exited);
  EXPECT_EQ(e.code, 1);
  EXPECT_THAT(testing::ReadFile(dir.File("log")), HasSubstr("cannot listen on " + first.address()));
  EXPECT_EQ(first.Health(""), HealthStatus::SERVING);
  ExpectCleanExit(first);
}

TEST(ServerE2e, ProbeExitsZeroOnlyWhenServing) {
  TempDir models;
  TempDir gate_dir;
  ServerProcess server(models.path(), {"--load-gate", gate_dir.File("go")});
  ASSERT_TRUE(server.started()) << server.log();
  const std::string addr = server.address();
  EXPECT_EQ(Probe({"--server", addr}), 1);
  EXPECT_EQ(Probe({"--server", addr, "--service", kModelService}), 1);
  gate_dir.Write("go", "");
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  EXPECT_EQ(Probe({"--server", addr}), 0);
  EXPECT_EQ(Probe({"--server", addr, "--service", kModelService}), 0);
  EXPECT_EQ(Probe({"--server", addr, "--service", "no.such.Service"}), 1);
  ExpectCleanExit(server);
  EXPECT_EQ(Probe({"--server", addr, "--timeout", "1"}), 1);
}

TEST(ServerE2e, ConcurrentClientsSeeAConsistentStore) {
  TempDir models;
  models.Write("base.fsb", TinyBundle());
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();

  constexpr int kReaders = 4;
  constexpr int kRounds = 25;
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  threads.reserve(kReaders);
  for (int t = 0; t < kReaders; ++t) {
    threads.emplace_back([&] {
      auto ch = server.NewChannel();
      for (int i = 0; i < kRounds; ++i) {
        std::vector<std::string> ids;
        v1::Model m;
        if (!ListIds(ch, &ids).ok() || !Get(ch, "base", &m).ok() || m.classes_size() != 2)
          ++failures;
        if (std::find(ids.begin(), ids.end(), "base") == ids.end()) ++failures;
      }
    });
  }
  // Meanwhile a writer adds and removes models.
  threads.emplace_back([&] {
    auto ch = server.NewChannel();
    for (int i = 0; i < 10; ++i) {
      const std::string id = "w" + std::to_string(i);
      if (!Upload(ch, id, TinyBundle()).ok()) ++failures;
      if (!Delete(ch, id).ok()) ++failures;
    }
  });
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(failures.load(), 0);
  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(server.channel(), &ids).ok());
  EXPECT_THAT(ids, ElementsAre("base"));
  ExpectCleanExit(server);
}

// Another valid bundle, different from TinyBundle in every run (another library seed).
const std::string& OtherBundle() {
  static const std::string bytes = model::SerializeBundle(
      *model::TrainMotionModel(TinyLibrary(5, 30, /*seed=*/8), SmallParams()));
  return bytes;
}

// Polls `done` every 20 ms for up to `limit`; true once it holds. Returns the seconds it took
// through `seconds`.
bool WaitFor(const std::function<bool()>& done, std::chrono::seconds limit,
             double* seconds = nullptr) {
  const auto start = std::chrono::steady_clock::now();
  for (;;) {
    if (done()) {
      if (seconds)
        *seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      return true;
    }
    if (std::chrono::steady_clock::now() - start > limit) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

bool Lists(ServerProcess& server, const std::string& id) {
  std::vector<std::string> ids;
  return ListIds(server.channel(), &ids).ok() && std::find(ids.begin(), ids.end(), id) != ids.end();
}

TEST(ServerE2e, TwoReplicasOnOneModelsDirectorySeeEachOthersChanges) {
  TempDir models;
  models.Write("base.fsb", TinyBundle());
  ServerProcess a(models.path(), {"--models-poll", "0.2"});
  ServerProcess b(models.path(), {"--models-poll", "0.2"});
  ASSERT_TRUE(a.WaitServing(kModelService)) << a.log();
  ASSERT_TRUE(b.WaitServing(kModelService)) << b.log();
  // The product promises 2 s at the default 1 s poll; the bound here is wide for a loaded
  // machine, the measured time is recorded.
  constexpr std::chrono::seconds kLimit{20};

  ASSERT_TRUE(Upload(a.channel(), "up", TinyBundle()).ok());
  double seconds = 0.0;
  ASSERT_TRUE(WaitFor([&] { return Lists(b, "up"); }, kLimit, &seconds)) << b.log();
  ::testing::Test::RecordProperty("upload_visible_seconds", std::to_string(seconds));
  v1::Model m;
  ASSERT_TRUE(Get(b.channel(), "up", &m).ok());
  EXPECT_EQ(m.classes_size(), 2);
  // The id is now taken on both.
  EXPECT_EQ(Upload(b.channel(), "up", TinyBundle()).error_code(), grpc::StatusCode::ALREADY_EXISTS);

  ASSERT_TRUE(Delete(b.channel(), "up").ok());
  EXPECT_TRUE(WaitFor([&] { return !Lists(a, "up"); }, kLimit)) << a.log();
  EXPECT_EQ(Delete(a.channel(), "up").error_code(), grpc::StatusCode::NOT_FOUND);

  // Dropped into the directory by hand, slowly (a copy in progress must not be half-loaded), and
  // a corrupt file beside it: both replicas load the one and skip the other.
  {
    std::ofstream out(models.File("dropped.fsb"), std::ios::binary);
    out.write(TinyBundle().data(), 100);
    out.flush();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    out.write(TinyBundle().data() + 100, static_cast<std::streamsize>(TinyBundle().size() - 100));
  }
  models.Write("corrupt.fsb", "not a bundle");
  EXPECT_TRUE(WaitFor([&] { return Lists(a, "dropped") && Lists(b, "dropped"); }, kLimit));
  EXPECT_TRUE(WaitFor(
      [&] {
        return a.log().find("event=model_skipped file=" + models.File("corrupt.fsb")) !=
                   std::string::npos &&
               b.log().find("event=model_skipped file=" + models.File("corrupt.fsb")) !=
                   std::string::npos;
      },
      kLimit));
  EXPECT_FALSE(Lists(a, "corrupt"));
  EXPECT_TRUE(Lists(a, "base") && Lists(b, "base")) << "the other models stay served";
  EXPECT_EQ(a.Health(""), HealthStatus::SERVING);
  ExpectCleanExit(a);
  ExpectCleanExit(b);
}

TEST(ServerE2e, SimultaneousUploadsOfOneIdToTwoReplicasStoreExactlyOne) {
  TempDir models;
  ServerProcess a(models.path(), {"--models-poll", "0.2"});
  ServerProcess b(models.path(), {"--models-poll", "0.2"});
  ASSERT_TRUE(a.WaitServing(kModelService)) << a.log();
  ASSERT_TRUE(b.WaitServing(kModelService)) << b.log();
  // What each bundle is once stored (the store writes the parsed model).
  const std::string stored_a = model::SerializeBundle(*model::ParseBundle(TinyBundle()));
  const std::string stored_b = model::SerializeBundle(*model::ParseBundle(OtherBundle()));
  ASSERT_NE(stored_a, stored_b);
  for (int round = 0; round < 10; ++round) {
    const std::string id = "race" + std::to_string(round);
    grpc::Status ra;
    grpc::Status rb;
    std::atomic<int> ready{0};
    auto go = [&ready] {
      ++ready;
      while (ready.load() < 2) std::this_thread::yield();
    };
    std::thread ta([&] {
      go();
      ra = Upload(a.channel(), id, TinyBundle());
    });
    std::thread tb([&] {
      go();
      rb = Upload(b.channel(), id, OtherBundle());
    });
    ta.join();
    tb.join();
    ASSERT_NE(ra.ok(), rb.ok()) << ra.error_message() << " / " << rb.error_message();
    const grpc::Status& lost = ra.ok() ? rb : ra;
    EXPECT_EQ(lost.error_code(), grpc::StatusCode::ALREADY_EXISTS) << lost.error_message();
    EXPECT_EQ(testing::ReadFile(models.File(id + ".fsb")), ra.ok() ? stored_a : stored_b);
  }
  ExpectCleanExit(a);
  ExpectCleanExit(b);
}

TEST(ServerE2e, AnUnreadableModelsDirectoryIsNotServingAndLoggedNotACrash) {
  TempDir parent;
  const std::string dir = parent.File("models");
  fs::create_directory(dir);
  TempDir gate;
  ServerProcess server(dir, {"--models-poll", "0.2", "--load-gate", gate.File("go")});
  ASSERT_TRUE(server.started()) << server.log();
  // Unreadable when the server first reads it (as root, permissions do not stop a read: the
  // directory is moved away, as a lost mount would be).
  fs::rename(dir, parent.File("away"));
  gate.Write("go", "");
  ASSERT_TRUE(
      WaitFor([&] { return server.log().find("event=models_unreadable") != std::string::npos; },
              std::chrono::seconds(30)))
      << server.log();
  EXPECT_EQ(server.Health(""), HealthStatus::NOT_SERVING);
  std::vector<std::string> ids;
  EXPECT_EQ(ListIds(server.channel(), &ids).error_code(), grpc::StatusCode::UNAVAILABLE);
  fs::rename(parent.File("away"), dir);
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  ASSERT_TRUE(Upload(server.channel(), "m", TinyBundle()).ok());

  // Unreadable while serving: NOT_SERVING (orchestrators route elsewhere), the models held are
  // still served, writes are UNAVAILABLE.
  fs::rename(dir, parent.File("away"));
  EXPECT_TRUE(WaitFor([&] { return server.Health("") == HealthStatus::NOT_SERVING; },
                      std::chrono::seconds(30)));
  EXPECT_TRUE(Lists(server, "m"));
  EXPECT_EQ(Upload(server.channel(), "n", TinyBundle()).error_code(),
            grpc::StatusCode::UNAVAILABLE);
  fs::rename(parent.File("away"), dir);
  EXPECT_TRUE(WaitFor([&] { return server.Health("") == HealthStatus::SERVING; },
                      std::chrono::seconds(30)));
  EXPECT_TRUE(Upload(server.channel(), "n", TinyBundle()).ok());
  EXPECT_THAT(server.log(), HasSubstr("event=models_readable"));
  ExpectCleanExit(server);
}

TEST(ServerE2e, TrainModelOnTheIros8RawRecordings) {
  const std::string dir = testing::DataDir("iros8-raw");
  if (dir.empty()) GTEST_SKIP() << "no ../shared/data/mainprice2013/iros8-raw";
  const motion::MotionLibrary lib = motion::LoadLibrary(dir);
  TempDir models;
  ServerProcess server(models.path(), {"--training-threads", "2"});
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();

  v1::TrainModelStart start = SmallStart("iros8", lib);
  start.set_library_name("iros8-raw");
  start.set_synthetic(false);
  start.mutable_options()->set_components(4);
  start.mutable_options()->set_samples_per_trajectory(50);
  const TrainOutcome r = Train(server.channel(), TrainMessages(lib, start));
  ASSERT_TRUE(r.status.ok()) << r.status.error_message();
  ASSERT_TRUE(r.model.has_value());
  ASSERT_EQ(r.model->classes_size(), static_cast<int>(lib.classes.size()));
  int used = 0;
  for (const v1::ModelClass& c : r.model->classes()) {
    used += c.stats().trajectories_used();
    EXPECT_TRUE(std::isfinite(c.stats().mean_log_likelihood()));
    EXPECT_GT(c.swept_voxels(), 0);
  }
  EXPECT_EQ(used, lib.total_trajectories());
  EXPECT_FALSE(r.model->training().synthetic());
  ExpectCleanExit(server);
}

// The TrainModel RPC and `foresight train` are one training pipeline: with the same library,
// parameters and seed they store the same bundle, calibrated classifier included. The bundles'
// bytes are compared as written, not parsed and re-serialised (parsing renormalises each GMM's
// mixing weights, which may move their last bits): the format header, then the CBOR payload, in
// which only what a run records of itself (when it ran, how long it and each class's fit took) is
// set to the CLI's values before re-encoding.
// Trains one synthetic library with `foresight train` (cli_options added) and through TrainModel
// (rpc_options added to the same base settings), expects the same bundle (the run's timings and
// date aside) and returns the stored model as GetModel describes it.
void ExpectTheRpcTrainsTheCliBundle(const std::vector<std::string>& cli_options,
                                    const v1::TrainingOptions& rpc_options, v1::Model* described) {
  TempDir dir;
  motion::SynthParams sp;
  sp.classes = 3;
  sp.per_class = 4;
  sp.seed = 9;
  motion::WriteSyntheticLibrary(motion::SynthesizeLibrary(sp), dir.File("library"));
  const std::string library_dir = dir.File("library") + "/compound";
  const motion::MotionLibrary lib = motion::LoadLibrary(library_dir);

  std::vector<std::string> args = {"train", "--library", library_dir, "--out", dir.File("cli.fsb")};
  for (const char* a : {"--components", "3", "--seed", "5", "--voxel-size", "0.1", "--surface-step",
                        "0.05", "--threads", "1"}) {
    args.emplace_back(a);
  }
  args.insert(args.end(), cli_options.begin(), cli_options.end());
  const pid_t cli = testing::Spawn(FORESIGHT_CLIENT_BIN, args, dir.File("train.log"));
  const testing::ProcessExit trained = testing::WaitExit(cli, std::chrono::minutes(5));
  ASSERT_TRUE(trained.exited && trained.code == 0) << testing::ReadFile(dir.File("train.log"));
  const std::string cli_bytes = testing::ReadFile(dir.File("cli.fsb"));

  TempDir models;
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  v1::TrainModelStart start;
  start.set_model_id("rpc");
  for (const motion::MotionClass& c : lib.classes) start.add_class_names(c.name);
  start.set_library_name(lib.path);
  start.set_synthetic(lib.synthetic);
  *start.mutable_options() = rpc_options;
  start.mutable_options()->set_components(3);
  start.mutable_options()->set_seed(5);
  start.mutable_options()->set_voxel_size(0.1);
  start.mutable_options()->set_surface_step(0.05);
  const TrainOutcome r = Train(server.channel(), TrainMessages(lib, start));
  ASSERT_TRUE(r.status.ok()) << r.status.error_message() << "\n" << server.log();
  const std::string rpc_bytes = testing::ReadFile(models.File("rpc.fsb"));
  ASSERT_TRUE(Get(server.channel(), "rpc", described).ok());

  // Magic and format version; the payload length and its checksum follow and may differ.
  constexpr size_t kVersionEnd = 12;
  constexpr size_t kHeaderSize = 24;
  ASSERT_GT(cli_bytes.size(), kHeaderSize);
  ASSERT_GT(rpc_bytes.size(), kHeaderSize);
  EXPECT_EQ(rpc_bytes.substr(0, kVersionEnd), cli_bytes.substr(0, kVersionEnd));
  const std::string cli_payload = cli_bytes.substr(kHeaderSize);
  const nlohmann::json cli_doc = nlohmann::json::from_cbor(cli_payload);
  nlohmann::json rpc_doc = nlohmann::json::from_cbor(rpc_bytes.substr(kHeaderSize));
  ASSERT_EQ(nlohmann::json::to_cbor(cli_doc),
            std::vector<uint8_t>(cli_payload.begin(), cli_payload.end()))
      << "re-encoding a payload must reproduce its bytes for this comparison to hold";
  EXPECT_NE(rpc_doc["info"]["created_utc"], "");
  for (const char* run_record : {"created_utc", "training_seconds"}) {
    rpc_doc["info"][run_record] = cli_doc["info"][run_record];
  }
  ASSERT_EQ(rpc_doc["classes"].size(), cli_doc["classes"].size());
  for (size_t c = 0; c < rpc_doc["classes"].size(); ++c) {
    rpc_doc["classes"][c]["stats"]["fit_seconds"] = cli_doc["classes"][c]["stats"]["fit_seconds"];
  }
  const std::vector<uint8_t> rpc_payload = nlohmann::json::to_cbor(rpc_doc);
  EXPECT_TRUE(rpc_payload == std::vector<uint8_t>(cli_payload.begin(), cli_payload.end()))
      << "the RPC's bundle differs from `foresight train`'s; first difference (CLI vs RPC) at "
      << FirstDifference(cli_doc, rpc_doc);
  ExpectCleanExit(server);
}

TEST(ServerE2e, TrainModelRpcAndTheCliTrainTheSameBundle) {
  v1::Model m;
  ExpectTheRpcTrainsTheCliBundle({}, v1::TrainingOptions(), &m);
  EXPECT_TRUE(m.classifier().calibrated()) << "the RPC serves a calibrated posterior";
  EXPECT_EQ(m.classifier().features(), v1::CLASSIFIER_FEATURES_PELVIS_RELATIVE);
  EXPECT_THAT(m.classifier().relative_dofs(),
              ElementsAre("PelvisTransX", "PelvisTransY", "PelvisTransZ"));
  EXPECT_DOUBLE_EQ(m.classifier().hand_weight(), model::ClassifierConfig().hand_weight);
  EXPECT_EQ(m.classifier().hand_components(), model::ClassifierConfig().hand_components);
}

// What `foresight train` offers beyond the mixtures (--no-calibrate, --absolute, --hand-weight,
// --hand-components) TrainModel takes too, with the same bundle, and GetModel says it.
TEST(ServerE2e, TrainModelTakesTheCliClassifierChoices) {
  v1::TrainingOptions o;
  o.set_calibrate(false);
  o.set_features(v1::CLASSIFIER_FEATURES_ABSOLUTE);
  o.set_hand_weight(0.25);
  o.set_hand_components(4);
  v1::Model m;
  ExpectTheRpcTrainsTheCliBundle(
      {"--no-calibrate", "--absolute", "--hand-weight", "0.25", "--hand-components", "4"}, o, &m);
  EXPECT_FALSE(m.classifier().calibrated());
  EXPECT_EQ(m.classifier().features(), v1::CLASSIFIER_FEATURES_ABSOLUTE);
  EXPECT_TRUE(m.classifier().relative_dofs().empty());
  EXPECT_DOUBLE_EQ(m.classifier().hand_weight(), 0.25);
  EXPECT_EQ(m.classifier().hand_components(), 4);

  v1::TrainingOptions no_hand;
  no_hand.set_calibrate(false);
  no_hand.set_hand_weight(0.0);
  ExpectTheRpcTrainsTheCliBundle({"--no-calibrate", "--hand-weight", "0"}, no_hand, &m);
  EXPECT_DOUBLE_EQ(m.classifier().hand_weight(), 0.0);
  EXPECT_EQ(m.classifier().hand_components(), 0) << "no hand expert";
}

}  // namespace
}  // namespace foresight

namespace foresight {
namespace {

constexpr char kTrainMethod[] = "/foresight.v1.ModelService/TrainModel";

// One unparseable message in the middle of a TrainModel stream once passed for the client's
// half-close: the call returned OK with a model trained on the trajectories before it.
TEST(ServerE2e, AMalformedMessageMidStreamFailsTrainModelAndStoresNothing) {
  TempDir models;
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const motion::MotionLibrary lib = TinyLibrary(2);
  const std::vector<v1::TrainModelRequest> messages = TrainMessages(lib, SmallStart("half", lib));
  ASSERT_EQ(messages.size(), 5u);
  testing::RawStream stream(server.channel(), kTrainMethod);
  for (size_t i = 0; i < messages.size(); ++i) {
    if (i == 3) {
      ASSERT_TRUE(stream.Write(testing::Bytes("\xff\xff\xff\xff not a message")));
    }
    if (!stream.WriteMessage(messages[i])) break;
  }
  std::vector<v1::TrainModelResponse> responses;
  const grpc::Status status = stream.Close(&responses);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << status.error_message();
  EXPECT_EQ(ErrorReason(status), "MALFORMED_MESSAGE");
  EXPECT_THAT(status.error_message(), HasSubstr("message 4"));
  for (const v1::TrainModelResponse& r : responses) EXPECT_FALSE(r.has_model());
  std::vector<std::string> ids;
  ASSERT_TRUE(ListIds(server.channel(), &ids).ok());
  EXPECT_TRUE(ids.empty());
  // The same stream without the bad message trains.
  EXPECT_TRUE(Train(server.channel(), messages).status.ok());
  ExpectCleanExit(server);
}

// gRPC 1.51's typed handlers answer an unparseable unary body with a bare UNIMPLEMENTED.
TEST(ServerE2e, UnparseableUnaryBodiesAreInvalidArgumentWithDetails) {
  TempDir models;
  models.Write("tiny.fsb", TinyBundle());
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  for (const char* method : {"ListModels", "GetModel", "UploadModel", "DeleteModel"}) {
    const grpc::Status s =
        testing::RawUnaryCall(server.channel(), std::string("/foresight.v1.ModelService/") + method,
                              testing::Bytes("\x0a\xff\xff\xff\xff\xff\x01"));
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << method;
    EXPECT_EQ(ErrorReason(s), "MALFORMED_MESSAGE") << method;
  }
  // A well-formed body through the same path is served, and nothing was deleted.
  v1::GetModelRequest get;
  get.set_model_id("tiny");
  grpc::ByteBuffer reply;
  EXPECT_TRUE(testing::RawUnaryCall(server.channel(), "/foresight.v1.ModelService/GetModel",
                                    testing::Serialized(get), &reply)
                  .ok());
  EXPECT_TRUE(Get(server.channel(), "tiny", nullptr).ok());
  ExpectCleanExit(server);
}

// A 10,000-character id was echoed back in the status and overflowed the client's metadata
// limit (RESOURCE_EXHAUSTED on the client instead of the server's INVALID_ARGUMENT).
TEST(ServerE2e, LongIdsAreInvalidArgumentAndNotEchoedWhole) {
  TempDir models;
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const std::string long_id(10000, 'a');
  for (const grpc::Status& s :
       {Get(server.channel(), long_id, nullptr), Delete(server.channel(), long_id),
        Upload(server.channel(), long_id, TinyBundle())}) {
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
    EXPECT_THAT(ViolationFields(s), ElementsAre("model_id"));
    EXPECT_LT(s.error_message().size(), 300u);
  }
  const motion::MotionLibrary lib = TinyLibrary();
  const TrainOutcome r = Train(server.channel(), TrainMessages(lib, SmallStart(long_id, lib)));
  EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(r.status), ElementsAre("start.model_id"));
  ExpectCleanExit(server);
}

// Training memory grew with trajectories x samples_per_trajectory up to ~100 GB at the limits
// then allowed; a library past the server's cap is refused while it arrives.
TEST(ServerE2e, ALibraryBeyondTheTrainingMemoryCapIsRefusedAsItArrives) {
  TempDir models;
  ServerProcess server(models.path(), {"--max-training-memory", "16"});
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const motion::MotionLibrary lib = TinyLibrary();
  v1::TrainModelStart start = SmallStart("big", lib);
  start.mutable_options()->set_samples_per_trajectory(10000);
  const TrainOutcome refused = Train(server.channel(), TrainMessages(lib, start));
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED)
      << refused.status.error_message();
  EXPECT_EQ(ErrorReason(refused.status), "TRAINING_MEMORY_CAP");
  EXPECT_THAT(refused.status.error_message(), HasSubstr("--max-training-memory"));
  // The same library at the default sampling fits and trains.
  EXPECT_TRUE(Train(server.channel(), TrainMessages(lib, SmallStart("small", lib))).status.ok());
  ExpectCleanExit(server);
}

// A training whose client gave up kept a core and the only training slot until it finished.
TEST(ServerE2e, ACancelledTrainingStopsAndGivesItsSlotBack) {
  TempDir models;
  ServerProcess server(models.path(), {"--max-trainings", "1"});
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  // Long enough to be cancelled mid-run for sure: 50 trajectories per class resampled to 1000
  // postures, 100 Gaussians (tens of seconds of EM on one core).
  const motion::MotionLibrary slow_lib = TinyLibrary(50);
  v1::TrainModelStart slow = SmallStart("slow", slow_lib);
  slow.mutable_options()->set_samples_per_trajectory(1000);
  slow.mutable_options()->set_components(100);
  const std::vector<v1::TrainModelRequest> messages = TrainMessages(slow_lib, slow);
  {
    auto stub = v1::ModelService::NewStub(server.NewChannel());
    grpc::ClientContext ctx;
    auto stream = stub->TrainModel(&ctx);
    for (const v1::TrainModelRequest& m : messages) ASSERT_TRUE(stream->Write(m));
    stream->WritesDone();
    v1::TrainModelResponse r;
    bool fitting = false;
    while (!fitting && stream->Read(&r)) {
      fitting = r.progress().stage() == v1::TRAINING_STAGE_FITTING;
    }
    ASSERT_TRUE(fitting);
    ctx.TryCancel();
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  // The run stops and the slot comes back (bounded wait); nothing of it is stored.
  const motion::MotionLibrary lib = TinyLibrary();
  TrainOutcome next;
  for (int attempt = 0; attempt < 600; ++attempt) {
    next = Train(server.channel(), TrainMessages(lib, SmallStart("next", lib)));
    if (next.status.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_TRUE(next.status.ok()) << next.status.error_message();
  EXPECT_THAT(server.log(), HasSubstr("event=train_cancelled model_id=slow"));
  EXPECT_THAT(server.log(), Not(HasSubstr("event=model_trained model_id=slow")));
  EXPECT_FALSE(fs::exists(models.File("slow.fsb")));
  ExpectCleanExit(server);
}

}  // namespace
}  // namespace foresight
