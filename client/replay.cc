// `foresight replay`: streams a recorded human motion through a PlanningService session and
// writes the ticks (ticks.jsonl), a summary (summary.json) and a visual report (report.html).
#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "client/command.h"
#include "client/output.h"
#include "client/report.h"
#include "client/robot_path.h"
#include "client/rpc_channel.h"
#include "core/common/stats.h"
#include "core/motion/library.h"
#include "core/planning/scene.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace foresight::client {
namespace {

namespace v1 = foresight::v1;
using Clock = std::chrono::steady_clock;

struct ReplayOptions {
  std::string robot_path;  // --robot-path: where the report finds the scene's robot
  std::string server = "127.0.0.1:50051";
  RpcChannelOptions channel;  // TLS, client certificate, bearer token
  std::string model;
  std::string motion;
  int trajectory = 0;
  std::string scene = "pr2_two_cups";
  std::string scenes_dir = FORESIGHT_SCENES_DIR;
  std::string speed = "1";
  uint64_t seed = 1;
  std::string out = "replay";
  double tick_period = 0.1;     // s
  double tail = 1.0;            // s of ticks after the last pose
  double sample_period = 0.02;  // s between the postures of an index-timed library trajectory
  int tries = 5;
  double backoff = 0.25;  // s before the second try; doubles per try
  int resumes = 5;        // sessions lost mid-replay that are continued on another server
  int waypoints = 0;      // 0 = server default
  int iterations = 0;
  int rollouts = 0;
  bool report = true;
  bool quiet = false;
};

// A failure with its own exit code (the runner's other exceptions become kExitFailure).
struct ExitError : std::runtime_error {
  ExitError(int exit_code, const std::string& what) : std::runtime_error(what), code(exit_code) {}
  int code;
};

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

nlohmann::json ToJson(const google::protobuf::Message& m) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  std::string text;
  const auto status = google::protobuf::util::MessageToJsonString(m, &text, options);
  if (!status.ok()) throw std::runtime_error("cannot print " + m.GetTypeName() + " as JSON");
  return nlohmann::json::parse(text);
}

// ---- inputs ----

motion::Trajectory LoadMotion(const ReplayOptions& o) {
  std::ifstream in(o.motion);
  if (!in) throw ExitError(kExitFailure, o.motion + ": cannot open the motion file");
  std::string first;
  std::getline(in, first);
  in.close();
  const bool raw = !first.empty() && !(std::isdigit(static_cast<unsigned char>(first[0])) ||
                                       first[0] == '-' || first[0] == '+' || first[0] == '.');
  try {
    if (raw) {
      if (o.trajectory != 0) {
        throw std::invalid_argument("--trajectory " + std::to_string(o.trajectory) +
                                    ": a raw recording holds one trajectory (use 0)");
      }
      return motion::LoadRawFile(o.motion, {});
    }
    std::vector<motion::SkippedTrajectory> skipped;
    const std::vector<motion::Trajectory> all = motion::LoadCompoundFile(o.motion, {}, &skipped);
    if (o.trajectory < 0 || o.trajectory >= static_cast<int>(all.size())) {
      throw std::invalid_argument("--trajectory " + std::to_string(o.trajectory) + ": " + o.motion +
                                  " holds " + std::to_string(all.size()) + " usable trajectories");
    }
    motion::Trajectory t = all[static_cast<size_t>(o.trajectory)];
    // Index-timed: give the samples a real spacing.
    t.time = t.time * o.sample_period;
    t.timed = true;
    return t;
  } catch (const std::invalid_argument& e) {
    throw ExitError(kExitFailure, std::string("motion file: ") + e.what());
  }
}

struct SceneChoice {
  planning::Scene scene;
  std::string id;    // sent as scene_id when not empty
  std::string json;  // sent as scene_json otherwise
};

SceneChoice ResolveScene(const ReplayOptions& o) {
  SceneChoice c;
  std::error_code ec;
  if (std::filesystem::is_regular_file(o.scene, ec)) {
    std::ifstream in(o.scene, std::ios::binary);
    std::ostringstream text;
    text << in.rdbuf();
    c.json = text.str();
    c.scene =
        planning::ParseScene(c.json, o.scene, std::filesystem::path(o.scene).parent_path().string(),
                             RobotLoading(o.robot_path));
    return c;
  }
  const std::string path = (std::filesystem::path(o.scenes_dir) / (o.scene + ".json")).string();
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw std::invalid_argument(
        "--scene " + o.scene + ": neither a scene file nor " + path +
        " (the report needs the scene's geometry; --scenes-dir sets where ids are looked up)");
  }
  c.scene = planning::LoadScene(path, RobotLoading(o.robot_path));
  c.id = o.scene;
  return c;
}

// ---- occupancy held by the client ----

class HeldOccupancy {
 public:
  // Applies an update; false when a delta does not apply to the version held (a keyframe is
  // needed).
  bool Apply(const v1::OccupancyUpdate& u) {
    if (u.keyframe()) {
      voxels_.clear();
    } else if (u.base_version() != version_) {
      return false;
    }
    for (int i = 0; i < u.voxel_indices_size() && i < u.probabilities_size(); ++i) {
      if (u.probabilities(i) < u.threshold()) {
        voxels_.erase(u.voxel_indices(i));
      } else {
        voxels_[u.voxel_indices(i)] = u.probabilities(i);
      }
    }
    version_ = u.version();
    return true;
  }
  std::vector<std::pair<uint32_t, float>> Voxels() const {
    return {voxels_.begin(), voxels_.end()};
  }

 private:
  std::map<uint32_t, float> voxels_;
  uint64_t version_ = 0;
};

// ---- the session ----

// What was sent, by seq (seq n is sent[n - 1]).
struct Sent {
  v1::SessionRequest request;
  Clock::time_point when;
};

struct Received {
  v1::TickUpdate tick;
  std::vector<v1::Diagnostic> diagnostics;  // received since the previous tick
  Clock::time_point when;
  double latency = 0.0;    // s
  uint64_t first_seq = 1;  // inputs folded in: seqs [first_seq, tick.last_seq]
};

std::string CodeName(int code) {
  static const char* const kNames[] = {"OK",
                                       "CANCELLED",
                                       "UNKNOWN",
                                       "INVALID_ARGUMENT",
                                       "DEADLINE_EXCEEDED",
                                       "NOT_FOUND",
                                       "ALREADY_EXISTS",
                                       "PERMISSION_DENIED",
                                       "RESOURCE_EXHAUSTED",
                                       "FAILED_PRECONDITION",
                                       "ABORTED",
                                       "OUT_OF_RANGE",
                                       "UNIMPLEMENTED",
                                       "INTERNAL",
                                       "UNAVAILABLE",
                                       "DATA_LOSS",
                                       "UNAUTHENTICATED"};
  return code >= 0 && code <= 16 ? kNames[code] : "code " + std::to_string(code);
}

// "CODE: message" and one "  field: description" line per BadRequest violation.
std::string DescribeStatus(const grpc::Status& status) {
  std::ostringstream s;
  s << CodeName(status.error_code()) << ": " << status.error_message();
  google::rpc::Status details;
  if (!status.error_details().empty() && details.ParseFromString(status.error_details())) {
    for (const google::protobuf::Any& any : details.details()) {
      google::rpc::BadRequest bad;
      if (!any.UnpackTo(&bad)) continue;
      for (const auto& v : bad.field_violations()) {
        s << "\n  " << v.field() << ": " << v.description();
      }
    }
  }
  return s.str();
}

std::string DescribeDiagnostic(const v1::Diagnostic& d) {
  std::ostringstream s;
  s << "diagnostic (seq " << d.seq() << ") " << CodeName(d.code()) << ": " << d.message();
  for (const auto& v : d.field_violations()) s << "; " << v.field() << ": " << v.description();
  return s.str();
}

class Replay {
 public:
  Replay(const ReplayOptions& o, motion::Trajectory motion, SceneChoice scene)
      : o_(o), motion_(std::move(motion)), scene_(std::move(scene)), geometry_(scene_.scene) {}

  int Run() {
    MakeOutputDirectory(o_.out);
    ticks_log_.open((std::filesystem::path(o_.out) / "ticks.jsonl").string(), std::ios::trunc);
    if (!ticks_log_) throw std::runtime_error(o_.out + "/ticks.jsonl: cannot open for writing");
    const grpc::Status status = RunSessions();
    int code = kExitOk;
    if (!status.ok()) {
      code = status.error_code() == grpc::StatusCode::UNAVAILABLE ? kExitUnavailable
                                                                  : kExitServerError;
      std::cerr << "error: " << (started_ ? "the server ended the session: " : "session refused: ")
                << DescribeStatus(status) << "\n";
    }
    if (started_) {
      WriteSummary(status);
      if (o_.report) WriteHtml();
    }
    return code;
  }

 private:
  v1::SessionStart StartMessage() const {
    v1::SessionStart s;
    s.set_model_id(o_.model);
    if (!scene_.id.empty()) {
      s.set_scene_id(scene_.id);
    } else {
      s.set_scene_json(scene_.json);
    }
    s.set_tick_mode(client_mode() ? v1::TICK_MODE_CLIENT : v1::TICK_MODE_TIMED);
    s.set_tick_period(o_.tick_period);
    s.set_seed(o_.seed);
    s.set_execution(v1::EXECUTION_MODE_SIMULATED);
    s.set_label("foresight replay " + std::filesystem::path(o_.motion).filename().string());
    if (o_.waypoints > 0) s.mutable_planner()->set_waypoints(o_.waypoints);
    if (o_.iterations > 0) s.mutable_planner()->set_iterations(o_.iterations);
    if (o_.rollouts > 0) s.mutable_planner()->set_rollouts(o_.rollouts);
    return s;
  }

  bool client_mode() const { return o_.speed == "max"; }

  // Opens the session and streams the motion; a session that the server drains or loses midway
  // (Resumable) is continued in a new session seeded with every pose sent so far, up to
  // --resumes times. Returns the last call's final status.
  grpc::Status RunSessions() {
    grpc::Status status = Open(std::nullopt);
    if (!status.ok()) return status;
    session_start_ = Clock::now();
    first_session_id_ = started_msg_.session_id();
    for (;;) {
      if (client_mode()) {
        StreamLockstep();
      } else {
        StreamTimed();
      }
      status = stream_->Finish();
      if (status.ok() || !Resumable(status) || finished_) return status;
      if (resumed_ >= o_.resumes) {
        std::cerr << "session " << started_msg_.session_id() << " ended (" << DescribeStatus(status)
                  << ") after " << resumed_ << " resumes; --resumes allows no more\n";
        return status;
      }
      ++resumed_;
      const Clock::time_point lost = Clock::now();
      lost_at_ = lost;
      std::cerr << "session " << started_msg_.session_id()
                << " ended: " << CodeName(status.error_code()) << " (" << ResumeReason(status)
                << "); resuming with " << PosesSent() << " poses after tick " << LastTick()
                << " (resume " << resumed_ << "/" << o_.resumes << ")\n";
      status = Open(MakeResume());
      if (!status.ok()) return status;
      resume_gaps_.push_back(Seconds(Clock::now() - lost));
      session_ids_.push_back(started_msg_.session_id());
    }
  }

  // Whether a session that ended with `status` can be continued elsewhere: the server drained it
  // or let it expire (UNAVAILABLE, ErrorInfo SESSION_DRAINING / SESSION_EXPIRED), the server or
  // the connection went away (UNAVAILABLE), or a proxy between reset the stream because the
  // server behind it died (INTERNAL "RST_STREAM", which nginx sends; a server's own INTERNAL
  // status is a failure of the session and is not retried).
  static bool Resumable(const grpc::Status& status) {
    if (status.error_code() == grpc::StatusCode::UNAVAILABLE) return true;
    return status.error_code() == grpc::StatusCode::INTERNAL &&
           status.error_message().find("RST_STREAM") != std::string::npos;
  }

  // The ErrorInfo reason of `status`, or its message.
  static std::string ResumeReason(const grpc::Status& status) {
    google::rpc::Status details;
    if (!status.error_details().empty() && details.ParseFromString(status.error_details())) {
      for (const google::protobuf::Any& any : details.details()) {
        google::rpc::ErrorInfo info;
        if (any.UnpackTo(&info)) return info.reason();
      }
    }
    return status.error_message();
  }

  uint64_t LastTick() const { return received_.empty() ? 0 : received_.back().tick.tick(); }

  int PosesSent() {
    std::lock_guard<std::mutex> state(state_mutex_);
    int n = 0;
    for (const Sent& sent : sent_) n += sent.request.has_pose() ? 1 : 0;
    return n;
  }

  // What the next session continues from: every pose sent, the last tick and the robot's state
  // there.
  v1::SessionResume MakeResume() {
    v1::SessionResume r;
    r.set_resume_key(started_msg_.resume_key());
    r.set_previous_session_id(started_msg_.session_id());
    r.set_ticks(LastTick());
    std::lock_guard<std::mutex> state(state_mutex_);
    for (const Sent& sent : sent_) {
      if (sent.request.has_pose()) *r.add_poses() = sent.request.pose();
    }
    return r;
  }

  // Opens a session (resuming one when `resume` is set), retrying UNAVAILABLE before `started`
  // with exponential backoff. OK once `started` arrived.
  grpc::Status Open(const std::optional<v1::SessionResume>& resume) {
    if (!stub_) {
      channel_ = OpenChannel(o_.server, o_.channel);
      stub_ = v1::PlanningService::NewStub(channel_);
    }
    double wait = o_.backoff;
    for (int attempt = 1;; ++attempt) {
      stream_.reset();  // before the context it uses
      context_ = std::make_unique<grpc::ClientContext>();
      stream_ = stub_->Session(context_.get());
      v1::SessionRequest start;
      *start.mutable_start() = StartMessage();
      if (resume) {
        *start.mutable_start()->mutable_resume() = *resume;
        if (!received_.empty()) {
          *start.mutable_start()->mutable_start_state() = received_.back().tick.robot_state();
        }
      }
      v1::SessionResponse first;
      const bool ok = stream_->Write(start) && stream_->Read(&first);
      if (ok && first.has_started()) {
        started_msg_ = first.started();
        started_ = true;
        break;
      }
      if (ok) {
        context_->TryCancel();
        (void)stream_->Finish();
        return grpc::Status(grpc::StatusCode::INTERNAL,
                            "the server's first message is not `started`");
      }
      grpc::Status status = stream_->Finish();
      if (status.error_code() != grpc::StatusCode::UNAVAILABLE || attempt >= o_.tries) {
        if (status.error_code() == grpc::StatusCode::UNAVAILABLE) {
          std::cerr << "server " << o_.server << " unavailable after " << attempt << " tries\n";
        }
        return status;
      }
      std::cerr << "server " << o_.server << " unavailable (" << status.error_message() << "); try "
                << attempt + 1 << "/" << o_.tries << " in " << wait << " s\n";
      std::this_thread::sleep_for(std::chrono::duration<double>(wait));
      wait = std::min(wait * 2.0, 8.0);
    }
    if (!o_.quiet) {
      std::cout << "session " << started_msg_.session_id() << ": model " << o_.model << ", scene "
                << started_msg_.scene_name() << ", " << started_msg_.tasks_size() << " tasks, "
                << (client_mode() ? "client-ticked (deterministic)" : "timed, real-time")
                << ", tick " << started_msg_.tick_period() << " s, seed " << started_msg_.seed();
      if (started_msg_.resumed_poses() > 0) {
        std::cout << ", resumed with " << started_msg_.resumed_poses() << " poses";
      }
      std::cout << "\n";
    }
    return grpc::Status::OK;
  }

  // Sends `r` with the next seq; false when the stream is broken.
  // Seqs number the inputs of the whole replay, across resumed sessions (each session's are
  // increasing, as the protocol asks). A message whose write fails is not counted as sent.
  bool Send(v1::SessionRequest r) {
    std::lock_guard<std::mutex> lock(write_mutex_);
    r.set_seq(sent_.size() + 1);
    {
      std::lock_guard<std::mutex> state(state_mutex_);
      sent_.push_back({r, Clock::now()});
    }
    if (stream_->Write(r)) return true;
    std::lock_guard<std::mutex> state(state_mutex_);
    sent_.pop_back();
    return false;
  }

  bool SendPose(int i) {
    v1::SessionRequest r;
    r.mutable_pose()->set_time(motion_.time(i));
    for (int d = 0; d < motion::kHumanDof; ++d) r.mutable_pose()->add_positions(motion_.q(d, i));
    return Send(std::move(r));
  }

  double end_time() const { return motion_.time(motion_.size() - 1) + o_.tail; }

  // TICK_MODE_CLIENT: for every tick period of motion time, the poses up to it, a TickRequest,
  // then wait for its tick.
  // A session resumed midway continues with the tick it was waiting for (the poses sent before
  // are in its resume history).
  void StreamLockstep() {
    const double t0 = motion_.time(0);
    const double period =
        started_msg_.tick_period() > 0 ? started_msg_.tick_period() : o_.tick_period;
    for (;; ++next_tick_) {
      const double t = t0 + next_tick_ * period;
      while (next_pose_ < motion_.size() && motion_.time(next_pose_) <= t + 1e-9) {
        // A pose whose write failed never reached the server: it goes out again.
        if (!SendPose(next_pose_)) return;
        ++next_pose_;
      }
      if (need_keyframe_) {
        v1::SessionRequest r;
        r.mutable_keyframe();
        if (!Send(std::move(r))) return;
        need_keyframe_ = false;
      }
      v1::SessionRequest r;
      r.mutable_tick()->set_time(t);
      if (!Send(std::move(r))) return;
      const Clock::time_point asked = sent_.back().when;
      if (!ReadUntilTick(asked)) return;
      if (t >= end_time() - 1e-9) break;
    }
    finished_ = true;
    stream_->WritesDone();
    v1::SessionResponse rest;
    while (stream_->Read(&rest)) Handle(rest, std::nullopt);
  }

  // Reads until the next tick (true) or the end of the stream (false).
  bool ReadUntilTick(Clock::time_point asked) {
    v1::SessionResponse r;
    while (stream_->Read(&r)) {
      if (Handle(r, asked)) return true;
    }
    return false;
  }

  // TICK_MODE_TIMED: a writer thread sends the poses at their recorded pace; this thread reads
  // every tick the server sends until the call ends.
  void StreamTimed() {
    std::atomic<bool> ended{false};
    // Sleeps until `t` unless the call ends first (false).
    const auto sleep_until = [&ended](Clock::time_point t) {
      while (!ended && Clock::now() < t) {
        std::this_thread::sleep_for(
            std::min<Clock::duration>(t - Clock::now(), std::chrono::milliseconds(20)));
      }
      return !ended;
    };
    const auto at = [](Clock::time_point start, double seconds) {
      return start +
             std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    };
    // The motion keeps its pace across resumed sessions: pose i is due at session_start_ plus its
    // recorded time.
    std::thread writer([&] {
      const double t0 = motion_.time(0);
      const Clock::time_point start = session_start_;
      for (; next_pose_ < motion_.size(); ++next_pose_) {
        if (!sleep_until(at(start, motion_.time(next_pose_) - t0)) || !SendPose(next_pose_)) {
          return;
        }
        if (need_keyframe_.exchange(false)) {
          v1::SessionRequest r;
          r.mutable_keyframe();
          if (!Send(std::move(r))) return;
        }
      }
      if (!sleep_until(at(start, end_time() - t0))) return;
      finished_ = true;
      std::lock_guard<std::mutex> lock(write_mutex_);
      stream_->WritesDone();
    });
    try {
      v1::SessionResponse r;
      while (stream_->Read(&r)) Handle(r, std::nullopt);
    } catch (...) {
      ended = true;
      context_->TryCancel();
      writer.join();
      throw;
    }
    ended = true;
    writer.join();
  }

  // Records one response; true for a tick. `asked`: when its TickRequest was sent (client mode).
  bool Handle(const v1::SessionResponse& r, std::optional<Clock::time_point> asked) {
    const Clock::time_point now = Clock::now();
    if (r.has_diagnostic()) {
      std::cerr << DescribeDiagnostic(r.diagnostic()) << "\n";
      pending_diagnostics_.push_back(r.diagnostic());
      return false;
    }
    if (!r.has_tick()) return false;
    if (lost_at_) {
      resume_first_ticks_.push_back(Seconds(now - *lost_at_));
      lost_at_.reset();
    }
    Received rec;
    rec.tick = r.tick();
    rec.when = now;
    rec.diagnostics = std::move(pending_diagnostics_);
    pending_diagnostics_.clear();
    rec.first_seq = received_.empty() ? 1 : received_.back().tick.last_seq() + 1;
    {
      std::lock_guard<std::mutex> state(state_mutex_);
      if (asked) {
        rec.latency = Seconds(now - *asked);
      } else if (rec.tick.last_seq() > 0 && rec.tick.last_seq() <= sent_.size()) {
        // Timed: from sending the newest input folded in to receiving its tick.
        rec.latency = Seconds(now - sent_[rec.tick.last_seq() - 1].when);
      }
    }
    if (rec.tick.has_occupancy() && !occupancy_.Apply(rec.tick.occupancy())) need_keyframe_ = true;
    LogTick(rec);
    ReportTick rt = ToReportTick(rec);
    PrintTick(rec, rt);
    report_ticks_.push_back(std::move(rt));
    received_.push_back(std::move(rec));
    return true;
  }

  // The latest pose folded into a tick (empty when none).
  Eigen::VectorXd PoseAt(uint64_t last_seq) {
    std::lock_guard<std::mutex> state(state_mutex_);
    for (uint64_t s = std::min<uint64_t>(last_seq, sent_.size()); s >= 1; --s) {
      const v1::SessionRequest& r = sent_[s - 1].request;
      if (r.has_pose()) {
        Eigen::VectorXd q(r.pose().positions_size());
        for (int d = 0; d < q.size(); ++d) q(d) = r.pose().positions(d);
        return q;
      }
    }
    return {};
  }

  void LogTick(const Received& rec) {
    nlohmann::json line;
    line["tick"] = ToJson(rec.tick);
    nlohmann::json inputs = nlohmann::json::array();
    {
      std::lock_guard<std::mutex> state(state_mutex_);
      for (uint64_t s = rec.first_seq; s <= rec.tick.last_seq() && s <= sent_.size(); ++s) {
        inputs.push_back(ToJson(sent_[s - 1].request));
      }
    }
    line["inputs"] = std::move(inputs);
    nlohmann::json diagnostics = nlohmann::json::array();
    for (const v1::Diagnostic& d : rec.diagnostics) diagnostics.push_back(ToJson(d));
    line["diagnostics"] = std::move(diagnostics);
    // Timing fields (differ between runs): received, latency, tick.timings.
    line["received"] = Seconds(rec.when - session_start_);
    line["latency"] = rec.latency;
    ticks_log_ << line.dump() << "\n";
    ticks_log_.flush();
  }

  ReportTick ToReportTick(const Received& rec) {
    const v1::TickUpdate& t = rec.tick;
    ReportTick rt;
    rt.tick = static_cast<int>(t.tick());
    rt.time = t.time();
    rt.pose = PoseAt(t.last_seq());
    if (rt.pose.size() != motion::kHumanDof) rt.pose.resize(0);
    rt.robot.resize(t.robot_state().positions_size());
    for (int j = 0; j < rt.robot.size(); ++j) rt.robot(j) = t.robot_state().positions(j);
    const int dof = static_cast<int>(scene_.scene.start.size());
    if (rt.robot.size() != dof) rt.robot = scene_.scene.start;
    if (t.has_best()) {
      rt.best_task = t.best().task_index();
      const auto& points = t.best().trajectory().points();
      rt.best_trajectory.resize(dof, points.size());
      for (int c = 0; c < points.size(); ++c) {
        if (points[c].positions_size() != dof) {
          rt.best_trajectory.resize(dof, 0);
          break;
        }
        for (int j = 0; j < dof; ++j) rt.best_trajectory(j, c) = points[c].positions(j);
      }
    }
    rt.task_costs.assign(static_cast<size_t>(started_msg_.tasks_size()), std::nan(""));
    for (const v1::TaskCost& c : t.task_costs()) {
      if (c.task_index() >= 0 && c.task_index() < started_msg_.tasks_size()) {
        rt.task_costs[static_cast<size_t>(c.task_index())] = c.total();
      }
    }
    rt.class_probabilities.assign(t.class_probabilities().begin(), t.class_probabilities().end());
    rt.voxels = occupancy_.Voxels();
    rt.latency = rec.latency;
    return rt;
  }

  std::string ClassName(int k) const {
    return k >= 0 && k < started_msg_.model().classes_size()
               ? started_msg_.model().classes(k).name()
               : "class " + std::to_string(k);
  }
  std::string TaskName(int k) const {
    return k >= 0 && k < started_msg_.tasks_size() ? started_msg_.tasks(k).name() : "none";
  }

  void PrintTick(const Received& rec, const ReportTick& rt) const {
    if (o_.quiet) return;
    int top = -1;
    for (size_t k = 0; k < rt.class_probabilities.size(); ++k) {
      if (top < 0 || rt.class_probabilities[k] > rt.class_probabilities[static_cast<size_t>(top)]) {
        top = static_cast<int>(k);
      }
    }
    char line[256];
    const double cost = rt.best_task >= 0 && rt.best_task < static_cast<int>(rt.task_costs.size())
                            ? rt.task_costs[static_cast<size_t>(rt.best_task)]
                            : std::nan("");
    std::snprintf(line, sizeof line,
                  "tick %4d  t %6.2f s  %-10s %5.3f  best %-8s cost %10.4g  latency %7.1f ms%s",
                  rt.tick, rt.time, top >= 0 ? ClassName(top).c_str() : "-",
                  top >= 0 ? rt.class_probabilities[static_cast<size_t>(top)] : 0.0,
                  TaskName(rt.best_task).c_str(), cost, 1e3 * rec.latency,
                  rec.tick.skipped_ticks() > 0 ? "  (skipped ticks so far: " : "");
    std::cout << line;
    if (rec.tick.skipped_ticks() > 0) std::cout << rec.tick.skipped_ticks() << ")";
    std::cout << "\n";
  }

  nlohmann::json Summary(const grpc::Status& status) const {
    nlohmann::json s;
    s["model"] = o_.model;
    s["scene"] = started_msg_.scene_name();
    s["seed"] = started_msg_.seed();
    s["session_id"] = first_session_id_;
    s["mode"] = client_mode() ? "client (deterministic)" : "timed (real time)";
    s["tick_period"] = started_msg_.tick_period();
    s["motion"] = o_.motion;
    s["trajectory"] = o_.trajectory;
    s["poses"] = motion_.size();
    s["ticks"] = received_.size();
    s["status"] = status.ok() ? "OK" : CodeName(status.error_code());
    // Task chosen: the last tick's best; switch tick: where that choice was last taken up.
    int chosen = -1;
    int switch_tick = 0;
    int switches = 0;
    int previous = -2;
    double occupancy_cost = 0.0;
    double min_clearance = std::numeric_limits<double>::infinity();
    int contact_ticks = 0;
    std::vector<double> latencies;
    for (size_t i = 0; i < received_.size(); ++i) {
      const v1::TickUpdate& t = received_[i].tick;
      const int best = t.has_best() ? t.best().task_index() : -1;
      if (best != previous) {
        if (previous != -2) ++switches;
        switch_tick = static_cast<int>(t.tick());
        previous = best;
      }
      chosen = best;
      for (const v1::TaskCost& c : t.task_costs()) {
        if (c.task_index() == best) occupancy_cost += c.occupancy();
      }
      const ReportTick& rt = report_ticks_[i];
      if (rt.pose.size() == motion::kHumanDof) {
        const double clearance = geometry_.Clearance(rt.robot, rt.pose);
        min_clearance = std::min(min_clearance, clearance);
        if (clearance < 0.0) ++contact_ticks;
      }
      latencies.push_back(1e3 * received_[i].latency);
    }
    s["task_chosen"] = TaskName(chosen);
    s["switch_tick"] = switch_tick;
    s["task_switches"] = switches;
    s["interference"] = {
        {"best_occupancy_cost_sum", occupancy_cost},
        {"min_clearance_m",
         std::isfinite(min_clearance) ? nlohmann::json(min_clearance) : nlohmann::json()},
        {"ticks_in_contact", contact_ticks}};
    s["latency_ms"] = {{"p50", common::Percentile(latencies, 0.5)},
                       {"p90", common::Percentile(latencies, 0.9)},
                       {"p99", common::Percentile(latencies, 0.99)},
                       {"max", common::Percentile(latencies, 1.0)}};
    if (!received_.empty()) {
      const v1::TickUpdate& last = received_.back().tick;
      int top = -1;
      for (int k = 0; k < last.class_probabilities_size(); ++k) {
        if (top < 0 || last.class_probabilities(k) > last.class_probabilities(top)) top = k;
      }
      if (top >= 0)
        s["final_class"] = {{"name", ClassName(top)},
                            {"probability", last.class_probabilities(top)}};
      s["skipped_ticks"] = last.skipped_ticks();
      s["overrun_ticks"] = last.overrun_ticks();
      if (last.has_occupancy()) s["occupancy_threshold"] = last.occupancy().threshold();
    }
    s["resumes"] = resumed_;
    s["resumed_sessions"] = session_ids_;
    s["resume_gaps_s"] = resume_gaps_;
    s["resume_first_tick_s"] = resume_first_ticks_;
    s["started"] = ToJson(started_msg_);
    return s;
  }

  void WriteSummary(const grpc::Status& status) {
    summary_ = Summary(status);
    const std::string path = (std::filesystem::path(o_.out) / "summary.json").string();
    std::ofstream out(path);
    out << summary_.dump(2) << "\n";
    if (!out) throw std::runtime_error(path + ": write failed");
    if (!o_.quiet) {
      char line[200];
      std::snprintf(
          line, sizeof line, "task chosen: %s (since tick %d), latency p50 %.1f ms, p99 %.1f ms",
          summary_["task_chosen"].get<std::string>().c_str(), summary_["switch_tick"].get<int>(),
          summary_["latency_ms"]["p50"].get<double>(), summary_["latency_ms"]["p99"].get<double>());
      std::cout << line << "\n";
      std::cout << "wrote " << o_.out << "/ticks.jsonl and " << o_.out << "/summary.json\n";
    }
  }

  void WriteHtml() {
    ReportInput in;
    in.title = "Foresight replay: " + std::filesystem::path(o_.motion).filename().string() +
               " / model " + o_.model + " / " + started_msg_.scene_name();
    const v1::GridSpec& g = started_msg_.model().grid();
    in.grid.origin = Eigen::Vector3d(g.origin().x(), g.origin().y(), g.origin().z());
    in.grid.dims = Eigen::Vector3i(g.nx(), g.ny(), g.nz());
    in.grid.voxel_size = g.voxel_size();
    for (const auto& c : started_msg_.model().classes()) in.class_names.push_back(c.name());
    for (const auto& t : started_msg_.tasks()) in.task_names.push_back(t.name());
    in.ticks = report_ticks_;
    in.summary = summary_;
    in.summary.erase("started");
    WriteReport(in, geometry_, o_.out);
    if (!o_.quiet) std::cout << "report: " << o_.out << "/report.html\n";
  }

  ReplayOptions o_;
  motion::Trajectory motion_;
  SceneChoice scene_;
  SceneGeometry geometry_;
  std::ofstream ticks_log_;

  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::PlanningService::Stub> stub_;
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::SessionRequest, v1::SessionResponse>> stream_;
  bool started_ = false;
  v1::SessionStarted started_msg_;
  Clock::time_point session_start_;

  std::mutex write_mutex_;  // one Write at a time
  std::mutex state_mutex_;  // sent_ (the writer thread appends, the reader looks up)
  std::vector<Sent> sent_;
  std::atomic<bool> need_keyframe_{false};
  // Progress through the motion, kept across resumed sessions.
  int next_pose_ = 0;                  // next pose of motion_ to send
  int next_tick_ = 1;                  // client mode: next tick period to ask for
  std::atomic<bool> finished_{false};  // the whole motion was sent and the stream half-closed
  int resumed_ = 0;
  std::string first_session_id_;
  std::vector<std::string> session_ids_;      // the sessions after the first, in order
  std::vector<double> resume_gaps_;           // s from each loss to its resumed session's start
  std::vector<double> resume_first_ticks_;    // s from each loss to the resumed session's 1st tick
  std::optional<Clock::time_point> lost_at_;  // the last loss, until a tick arrives
  std::vector<v1::Diagnostic> pending_diagnostics_;
  std::vector<Received> received_;
  std::vector<ReportTick> report_ticks_;
  HeldOccupancy occupancy_;
  nlohmann::json summary_;
};

int RunReplay(const ReplayOptions& o) {
  try {
    motion::Trajectory motion = LoadMotion(o);
    SceneChoice scene = ResolveScene(o);
    Replay replay(o, std::move(motion), std::move(scene));
    return replay.Run();
  } catch (const ExitError& e) {
    std::cerr << "error: " << e.what() << "\n";
    return e.code;
  }
}

}  // namespace

CommandRunner RegisterReplay(CLI::App& app) {
  auto o = std::make_shared<ReplayOptions>();
  CLI::App* cmd = app.add_subcommand(
      "replay",
      "Stream a recorded human motion through a planning session (PlanningService.Session) and "
      "write DIR/ticks.jsonl (every tick the server sent, with the inputs folded into it), "
      "DIR/summary.json and DIR/report.html (3-D scene, occupancy and plans per tick; open it "
      "from disk). --speed 1 plays the motion at its recorded pace on the server's clock; "
      "--speed max asks for each tick (deterministic: same inputs and seed, same ticks).\n"
      "Exit codes: 0 done; 1 bad input (missing or malformed motion or scene file, cannot write "
      "DIR); 2 bad command line; 3 server unreachable or unavailable (after --tries tries with "
      "exponential backoff); 4 the server refused or ended the session with an error (status and "
      "field violations printed).");
  cmd->add_option("--server", o->server, "Server address, HOST:PORT")->capture_default_str();
  AddRpcChannelOptions(cmd, &o->channel);
  cmd->add_option("--model", o->model, "Model id on the server")->required();
  cmd->add_option("--motion", o->motion,
                  "Motion file: a raw timestamped CSV (header t,dt,<DoF names>) or a 13-column "
                  "compound library file (see --trajectory)")
      ->required();
  cmd->add_option("--trajectory", o->trajectory,
                  "Trajectory of a compound file to play, 0-based (raw files: 0)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  AddRobotPathOption(cmd, &o->robot_path);
  cmd->add_option("--scene", o->scene,
                  "Scene: a scene JSON file (sent inline) or the id of <scenes-dir>/<id>.json "
                  "(sent as an id; the server must hold it too)")
      ->capture_default_str();
  cmd->add_option("--scenes-dir", o->scenes_dir, "Where scene ids are looked up locally")
      ->envname("FORESIGHT_SCENES")
      ->capture_default_str();
  cmd->add_option("--speed", o->speed,
                  "1: real time (TICK_MODE_TIMED); max: client-ticked, as fast as the server plans")
      ->capture_default_str()
      ->check(CLI::IsMember({"1", "max"}));
  cmd->add_option("--seed", o->seed, "Seed of the session's random draws")->capture_default_str();
  cmd->add_option("--out", o->out, "Output directory")->capture_default_str();
  cmd->add_option("--tick-period", o->tick_period, "Replanning period, s")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 10.0));
  cmd->add_option("--tail", o->tail, "Keep replanning this long after the last pose, s")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 60.0));
  cmd->add_option("--sample-period", o->sample_period,
                  "Seconds between the postures of a compound-file trajectory (index-timed)")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 1.0));
  cmd->add_option("--tries", o->tries,
                  "Attempts to open the session while the server is UNAVAILABLE")
      ->capture_default_str()
      ->check(CLI::Range(1, 20));
  cmd->add_option("--backoff", o->backoff,
                  "Wait before the second attempt, s (doubles per attempt, at most 8 s)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 10.0));
  cmd->add_option("--resumes", o->resumes,
                  "Sessions the server drains or loses midway that are continued in a new "
                  "session (through a balancer: on another replica), seeded with every pose "
                  "sent so far; 0 = end with the error instead")
      ->capture_default_str()
      ->check(CLI::Range(0, 100));
  cmd->add_option("--waypoints", o->waypoints, "Planner waypoints (0: the server's default)")
      ->check(CLI::Range(0, 1000));
  cmd->add_option("--iterations", o->iterations,
                  "Planner iterations per task per tick (0: the server's default)")
      ->check(CLI::Range(0, 10000));
  cmd->add_option("--rollouts", o->rollouts,
                  "Planner rollouts per iteration (0: the server's default)")
      ->check(CLI::Range(0, 1000));
  cmd->add_flag("!--no-report", o->report, "Do not write report.html");
  cmd->add_flag("--quiet", o->quiet, "No per-tick lines");
  return [o] { return RunReplay(*o); };
}

}  // namespace foresight::client
