#include "server/planning_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <exception>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <utility>
#include <vector>

#include "core/common/demand.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/octomap_export.h"
#include "core/session/session.h"
#include "server/bidi_stream.h"
#include "server/convert.h"
#include "server/errors.h"
#include "server/log.h"
#include "server/octomap_request.h"
#include "server/session_settings.h"

namespace foresight::server {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsBetween(Clock::time_point from, Clock::time_point to) {
  return std::chrono::duration<double>(to - from).count();
}

// The message of a session ended by a drain.
constexpr char kDrainingMessage[] =
    "server shutting down: resume the session (another replica takes it)";

// Diagnostics one session may send; later ones are only logged (a client that keeps sending
// ignorable messages must not grow the reliable queue without bound).
constexpr int kMaxDiagnostics = 1000;

const char* TickModeName(v1::TickMode mode) {
  return mode == v1::TICK_MODE_CLIENT ? "client" : "timed";
}

grpc::Status Precondition(const std::string& message) {
  return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, message);
}

}  // namespace

// One Session call. Messages are validated on gRPC's threads and queued in arrival order; a
// drain task on the planning pool (at most one per session at a time) folds them into the
// PlanningSession and runs the ticks, so a tick sees exactly the messages received before it.
// Ticks are delivered latest-wins; each tick's occupancy is made a delta against what the client
// last received at the moment it is queued for writing (SendLatestFinalized).
class SessionStream final : public BidiStream<v1::SessionRequest, v1::SessionResponse> {
 public:
  // What GetOccupancy serves: the predicted occupancy of the latest tick.
  struct OccupancyExport {
    uint64_t tick = 0;
    occupancy::GridSpec grid;
    std::shared_ptr<const occupancy::OccupancySnapshot> snapshot;
  };

  SessionStream(grpc::CallbackServerContext* context, PlanningServiceImpl* service)
      : BidiStream(context), service_(service), call_(service->calls_.Enter()) {}

  // Ends the session with `status` and cancels its running tick.
  void Fail(const grpc::Status& status) {
    cancel_ = true;
    if (FinishWith(status)) {
      spdlog::info("event=session_failed session_id={} code={} error={}", LogValue(id_or_none()),
                   static_cast<int>(status.error_code()), LogValue(status.error_message()));
    }
  }

  // Ticker thread (TICK_MODE_TIMED): the tick due at `due`. Returns when the next one is due,
  // or nullopt when the session no longer ticks.
  std::optional<Clock::time_point> OnTimer(Clock::time_point due) {
    if (finishing()) return std::nullopt;
    bool queue_tick = false;
    int64_t index = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (reads_done_) return std::nullopt;
      index = timed_index_++;
      if (tick_pending_) {
        ++overrun_ticks_;
      } else {
        queue_tick = true;
      }
    }
    if (queue_tick) {
      Event e;
      e.kind = EventKind::kTick;
      e.received = due;
      e.timed_index = index;
      Enqueue(std::move(e));
    }
    const auto period = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(settings_.tick_period));
    Clock::time_point next = due + period;
    const Clock::time_point now = Clock::now();
    while (next + period <= now) {  // the ticker fell behind: those ticks are lost
      next += period;
      std::lock_guard<std::mutex> lock(mutex_);
      ++timed_index_;
      ++overrun_ticks_;
    }
    return next;
  }

  // Ends the session resumably (UNAVAILABLE + ErrorInfo `reason`) at its next tick boundary: at
  // once when no message is being processed, else right after the running one (a tick is sent
  // first). Queued messages are dropped: the client sends them again to the session it resumes.
  // A session that has not started yet simply ends with UNAVAILABLE.
  void EndAtTickBoundary(const char* reason, const std::string& message) {
    bool now = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (end_reason_ != nullptr) return;
      end_reason_ = reason;
      end_message_ = message;
      now = !drain_scheduled_;
    }
    if (!started_) return Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, message));
    if (now) EndResumably();
  }

  // Cancels the running tick, if any; it is not sent when the session is ending resumably.
  void CancelTick() { cancel_ = true; }

  // The occupancy of the latest tick; nullopt before the first.
  std::optional<OccupancyExport> CurrentOccupancy() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return export_;
  }

  float threshold() const { return settings_.threshold; }

 private:
  enum class EventKind { kStart, kPose, kRobotState, kTick, kKeyframe, kOctomap };
  struct Event {
    EventKind kind = EventKind::kPose;
    uint64_t seq = 0;
    Clock::time_point received;
    std::optional<double> time;  // pose time; tick time (CLIENT mode, when given)
    Eigen::VectorXd values;      // pose or robot configuration
    int64_t timed_index = -1;    // TIMED ticks: the tick's index on the server clock
    OctomapChoice octomap;       // kOctomap: what to export
  };

  std::string id_or_none() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return id_.empty() ? std::string("-") : id_;
  }

  // ---- gRPC threads ------------------------------------------------------------------------

  void OnRequest(const v1::SessionRequest& message) override {
    const grpc::Status available = service_->Availability();
    if (!available.ok()) {
      // A live session of a draining server ends resumably whatever arrives meanwhile (the
      // message is dropped: its client sends it again in the resumed session's history).
      if (started_) return EndAtTickBoundary(kSessionDraining, kDrainingMessage);
      return Fail(available);
    }
    const bool is_started = started_.load();
    if (message.request_case() == v1::SessionRequest::kStart) {
      if (is_started) return Fail(Precondition("second start message: start comes once, first"));
      max_seq_ = message.seq();
      return OnStart(message.start());
    }
    if (!is_started) {
      return Fail(Precondition("the first Session message must be start"));
    }
    if (message.seq() != 0) {
      if (message.seq() <= max_seq_) {
        return Diagnose(message.seq(), grpc::StatusCode::INVALID_ARGUMENT,
                        "seq " + std::to_string(message.seq()) + " is not above the previous " +
                            std::to_string(max_seq_) + "; message ignored",
                        "seq");
      }
      max_seq_ = message.seq();
    }
    Event e;
    e.seq = message.seq();
    e.received = Clock::now();
    switch (message.request_case()) {
      case v1::SessionRequest::kPose: {
        const grpc::Status valid = CheckPose(message.pose(), "pose");
        if (!valid.ok()) return Fail(valid);
        e.kind = EventKind::kPose;
        e.time = message.pose().time();
        e.values = Eigen::Map<const Eigen::VectorXd>(message.pose().positions().data(),
                                                     message.pose().positions_size());
        break;
      }
      case v1::SessionRequest::kRobotState: {
        if (settings_.execution != session::Execution::kReported) {
          return Fail(Precondition(
              "robot_state needs EXECUTION_MODE_REPORTED (this session simulates the robot)"));
        }
        const grpc::Status valid = CheckRobotState(message.robot_state(), "robot_state");
        if (!valid.ok()) return Fail(valid);
        e.kind = EventKind::kRobotState;
        e.values = Eigen::Map<const Eigen::VectorXd>(message.robot_state().positions().data(),
                                                     message.robot_state().positions_size());
        break;
      }
      case v1::SessionRequest::kTick: {
        if (settings_.tick_mode != v1::TICK_MODE_CLIENT) {
          return Fail(Precondition(
              "tick needs TICK_MODE_CLIENT (this session ticks on the server's clock)"));
        }
        if (message.tick().has_time()) {
          if (!std::isfinite(message.tick().time())) {
            return Fail(InvalidField("tick.time", "must be finite"));
          }
          e.time = message.tick().time();
        }
        e.kind = EventKind::kTick;
        break;
      }
      case v1::SessionRequest::kKeyframe:
        e.kind = EventKind::kKeyframe;
        break;
      case v1::SessionRequest::kOctomap: {
        const grpc::Status valid =
            ParseOctomapChoice(message.octomap().format(), message.octomap().occupancy_threshold(),
                               "octomap.", &e.octomap);
        if (!valid.ok()) return Fail(valid);
        e.kind = EventKind::kOctomap;
        break;
      }
      default:
        // A newer client's message kind, or an empty envelope: ignorable.
        return Diagnose(message.seq(), grpc::StatusCode::UNIMPLEMENTED,
                        "empty or unknown SessionRequest kind; message ignored", "request");
    }
    Enqueue(std::move(e));
  }

  void OnStart(const v1::SessionStart& start) {
    SessionSettings settings;
    const grpc::Status valid =
        ParseSessionStart(start, &settings, service_->options_.max_tick_time);
    if (!valid.ok()) return Fail(valid);
    std::optional<StoredModel> model = service_->models_->Find(settings.model_id);
    if (!model) {
      return Fail(InvalidField("start.model_id", "unknown model '" + settings.model_id + "'"));
    }
    std::string key =
        ResumeKey(model->digest, SceneIdentity(settings.scene_id, settings.scene_json));
    if (start.has_resume()) {
      const grpc::Status resumable =
          CheckResume(start.resume(), key, service_->options_.max_resume_poses);
      if (!resumable.ok()) return Fail(resumable);
    }
    std::shared_ptr<void> slot = service_->AcquireSessionSlot();
    if (!slot) {
      return Fail(ErrorWithReason(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                  "the server already runs its maximum of " +
                                      std::to_string(service_->options_.max_sessions) +
                                      " planning sessions",
                                  "SESSION_CAP_REACHED"));
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      slot_ = std::move(slot);
      settings_ = std::move(settings);
      model_ = std::move(*model);
      id_ = service_->NewSessionId();
      resume_key_ = std::move(key);
      if (start.has_resume()) resume_ = start.resume();
      started_at_ = Clock::now();
      max_age_ = service_->SessionAgeLimit();
    }
    started_ = true;
    Event e;
    e.kind = EventKind::kStart;
    e.received = Clock::now();
    Enqueue(std::move(e));
  }

  void OnReadsDone() override {
    bool finish_now = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      reads_done_ = true;
      finish_now = !drain_scheduled_ && events_.empty();
    }
    if (!started_) return Fail(Precondition("the stream closed before its start message"));
    if (finish_now) Complete();
  }

  void OnCancelled() override { cancel_ = true; }

  void OnFinished() override {
    cancel_ = true;
    std::string id;
    std::shared_ptr<void> slot;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      events_.clear();
      id = id_;
      slot = std::move(slot_);
    }
    if (!id.empty()) service_->Unregister(id);
    service_->UnregisterLive(this);
    spdlog::debug("event=session_done session_id={} ticks={}", LogValue(id_or_none()),
                  ticks_done_.load());
    call_.Release();
  }

  // Queues a message for the session's drain task, starting one if none runs.
  void Enqueue(Event e) {
    bool overflow = false;
    bool submit = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (static_cast<int>(events_.size()) >= service_->options_.max_pending_messages) {
        overflow = true;
      } else {
        if (e.kind == EventKind::kTick) tick_pending_ = true;
        events_.push_back(std::move(e));
        if (!drain_scheduled_) submit = drain_scheduled_ = true;
      }
    }
    if (overflow) {
      return Fail(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                               "more than " +
                                   std::to_string(service_->options_.max_pending_messages) +
                                   " messages wait to be folded in: the client sends faster than "
                                   "the session plans"));
    }
    if (submit) SubmitDrain();
  }

  void SubmitDrain() {
    auto self = std::static_pointer_cast<SessionStream>(shared_from_this());
    if (!service_->planning_pool_->TrySubmit([self] { self->Drain(); })) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        drain_scheduled_ = false;
      }
      Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
    }
  }

  void Diagnose(uint64_t seq, grpc::StatusCode code, const std::string& message,
                const std::string& field) {
    if (diagnostics_.fetch_add(1) >= kMaxDiagnostics) {
      spdlog::debug("event=diagnostic_dropped session_id={} seq={} error={}",
                    LogValue(id_or_none()), seq, LogValue(message));
      return;
    }
    v1::SessionResponse r;
    v1::Diagnostic* d = r.mutable_diagnostic();
    d->set_seq(seq);
    d->set_code(static_cast<int32_t>(code));
    d->set_message(message);
    if (!field.empty()) {
      google::rpc::BadRequest::FieldViolation* v = d->add_field_violations();
      v->set_field(field);
      v->set_description(message);
    }
    spdlog::debug("event=diagnostic session_id={} seq={} code={} error={}", LogValue(id_or_none()),
                  seq, static_cast<int>(code), LogValue(message));
    (void)SendReliable(std::move(r));
  }

  // The client half-closed and everything it sent is done: send what is queued, then OK.
  void Complete() {
    if (FinishAfterPending(grpc::Status::OK)) {
      spdlog::info("event=session_ended session_id={} ticks={} skipped_ticks={} overrun_ticks={}",
                   LogValue(id_or_none()), ticks_done_.load(), skipped_ticks_.load(),
                   overrun_ticks_.load());
    }
  }

  // ---- the planning pool (one drain task per session at a time) ---------------------------

  void Drain() {
    bool ticked = false;
    for (;;) {
      if (finishing()) {
        cancel_ = true;
        std::lock_guard<std::mutex> lock(mutex_);
        events_.clear();
        drain_scheduled_ = false;
        tick_pending_ = false;
        return;
      }
      Event e;
      bool idle = false;
      bool complete = false;
      bool end = false;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        if (end_reason_ != nullptr) {
          end = true;
        } else if (events_.empty()) {
          drain_scheduled_ = false;
          idle = true;
          complete = reads_done_;
        } else if (ticked) {
          break;  // one tick per task: requeue behind the other sessions' work
        } else {
          e = std::move(events_.front());
          events_.pop_front();
        }
      }
      if (end) {
        EndResumably();
        continue;  // finishing now: clears the queue above
      }
      if (idle) {
        if (complete) Complete();
        return;
      }
      try {
        Process(e);
      } catch (const std::exception& ex) {
        spdlog::error("event=session_internal_error session_id={} seed={} error={}",
                      LogValue(id_or_none()), settings_.seed, LogValue(ex.what()));
        Fail(
            grpc::Status(grpc::StatusCode::INTERNAL, std::string("planner failure: ") + ex.what()));
        continue;  // finishing now: clears the queue above
      }
      if (e.kind == EventKind::kTick) {
        std::lock_guard<std::mutex> lock(mutex_);
        tick_pending_ = std::any_of(events_.begin(), events_.end(), [](const Event& later) {
          return later.kind == EventKind::kTick;
        });
        ticked = true;
        if (max_age_.count() > 0 && Clock::now() - started_at_ >= max_age_ &&
            end_reason_ == nullptr) {
          end_reason_ = kSessionExpired;
          end_message_ = "the session reached this server's --max-session-age; resume it";
        }
      }
    }
    SubmitDrain();
  }

  void Process(Event& e) {
    switch (e.kind) {
      case EventKind::kStart:
        return RunStart();
      case EventKind::kPose:
        return RunPose(e);
      case EventKind::kRobotState:
        return RunRobotState(e);
      case EventKind::kTick:
        return RunTick(e);
      case EventKind::kKeyframe:
        force_keyframe_ = true;
        last_seq_ = std::max(last_seq_, e.seq);
        return;
      case EventKind::kOctomap:
        return RunOctomap(e);
    }
  }

  void RunStart() {
    const SessionSettings& s = settings_;
    std::shared_ptr<const session::PlanningWorld> world;
    const bool by_id = !s.scene_id.empty();
    try {
      world = by_id ? service_->scenes_->FromId(s.scene_id)
                    : service_->scenes_->FromJson(s.scene_json, "start.scene_json");
    } catch (const InternalError& e) {  // a bug met while building the scene, not bad input
      spdlog::error("event=session_internal_error session_id={} stage=scene error={}",
                    LogValue(id_or_none()), LogValue(e.what()));
      return Fail(
          grpc::Status(grpc::StatusCode::INTERNAL,
                       "session " + id_or_none() + ": the scene could not be built: " + e.what()));
    } catch (const std::exception& e) {  // LoadScene/ParseScene: invalid_argument; I/O: others
      return Fail(InvalidField(by_id ? "start.scene_id" : "start.scene_json", e.what()));
    }
    const planning::Scene& scene = world->scene;
    FieldViolations v;
    for (size_t k = 0; k < s.tasks.size(); ++k) {
      const std::string field = "start.tasks[" + std::to_string(k) + "]";
      if (s.tasks[k].goal.size() == 0) {
        try {
          (void)scene.GoalIndex(s.tasks[k].name);
        } catch (const std::invalid_argument& e) {
          v.Add(field + ".name", e.what());
        }
      } else {
        const std::string why = world->robot->DescribeLimitViolation(s.tasks[k].goal);
        if (!why.empty()) v.Add(field + ".goal_positions", why);
      }
    }
    if (s.start_state.size() > 0) {
      const std::string why = world->robot->DescribeLimitViolation(s.start_state);
      if (!why.empty()) v.Add("start.start_state.positions", why);
    }
    if (!v.empty()) return Fail(v.ToStatus());

    session::SessionConfig config;
    config.model = model_.model;
    config.world = world;
    config.tasks = s.tasks;
    config.start = s.start_state;
    config.planner = ToReplannerParams(s);
    config.execution = s.execution;
    // A tick's K STOMPs take whatever planning workers are idle: a lone session plans its tasks
    // in parallel, a busy server gives each session one worker.
    config.task_runner = [pool = service_->planning_pool_](int count,
                                                           const std::function<void(int)>& job) {
      pool->RunBatch(count, job);
    };
    try {
      session_ = std::make_unique<session::PlanningSession>(std::move(config));
    } catch (const std::invalid_argument& e) {
      return Fail(InvalidField("start", e.what()));
    }
    scene_name_ = by_id ? s.scene_id : scene.name;
    // A resumed session: the lost one's poses first, as they were streamed.
    const int resumed = resume_.poses_size();
    for (int i = 0; i < resumed; ++i) {
      const v1::HumanPose& pose = resume_.poses(i);
      try {
        (void)session_->AddPose(pose.time(), Eigen::Map<const Eigen::VectorXd>(
                                                 pose.positions().data(), pose.positions_size()));
      } catch (const std::invalid_argument& e) {
        return Fail(InvalidField("start.resume.poses[" + std::to_string(i) + "]", e.what()));
      }
    }
    poses_received_ = static_cast<uint64_t>(resumed);
    tick_offset_ = resume_.ticks();
    const std::string previous = resume_.previous_session_id();
    resume_.Clear();

    v1::SessionResponse r;
    v1::SessionStarted* st = r.mutable_started();
    st->set_session_id(id_);
    ToProto(model_, st->mutable_model());
    st->set_scene_name(scene_name_);
    for (const std::string& name : RobotJointNames()) st->add_robot_joint_names(name);
    for (const planning::ReplannerTask& task : session_->tasks()) {
      v1::RobotTask* t = st->add_tasks();
      t->set_name(task.name);
      for (Eigen::Index j = 0; j < task.goal.size(); ++j) t->add_goal_positions(task.goal[j]);
    }
    st->set_tick_mode(s.tick_mode);
    st->set_tick_period(s.tick_period);
    st->set_execution(s.execution == session::Execution::kReported ? v1::EXECUTION_MODE_REPORTED
                                                                   : v1::EXECUTION_MODE_SIMULATED);
    st->set_seed(s.seed);
    ToProto(s, st->mutable_occupancy());
    ToProto(s.planner, st->mutable_planner());
    st->set_resume_key(resume_key_);
    st->set_resumed_poses(static_cast<uint64_t>(resumed));
    st->set_max_resume_poses(static_cast<uint64_t>(service_->options_.max_resume_poses));

    service_->Register(id_, std::static_pointer_cast<SessionStream>(shared_from_this()));
    if (!SendReliable(std::move(r))) return;
    spdlog::info(
        "event=session_started session_id={} model_id={} scene={} tick_mode={} "
        "execution={} seed={} tasks={} waypoints={} iterations={} label={} resumed_poses={} "
        "resumes={}",
        LogValue(id_), LogValue(s.model_id), LogValue(scene_name_), TickModeName(s.tick_mode),
        s.execution == session::Execution::kReported ? "reported" : "simulated", s.seed,
        session_->tasks().size(), s.planner.waypoints, s.planner.iterations, LogValue(s.label),
        resumed, LogValue(previous.empty() ? std::string("-") : previous));
    if (s.tick_mode == v1::TICK_MODE_TIMED) {
      const auto period =
          std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s.tick_period));
      service_->ticker_.Schedule(Clock::now() + period,
                                 std::static_pointer_cast<SessionStream>(shared_from_this()));
    }
  }

  void RunPose(const Event& e) {
    try {
      (void)session_->AddPose(*e.time, e.values);
    } catch (const std::invalid_argument& ex) {
      return Diagnose(e.seq, grpc::StatusCode::INVALID_ARGUMENT,
                      std::string(ex.what()) + "; pose ignored", "pose.time");
    }
    ++poses_received_;
    last_seq_ = std::max(last_seq_, e.seq);
  }

  void RunRobotState(const Event& e) {
    try {
      session_->ReportRobotState(e.values);
    } catch (const std::invalid_argument& ex) {
      return Diagnose(e.seq, grpc::StatusCode::OUT_OF_RANGE,
                      std::string(ex.what()) + "; robot state ignored", "robot_state.positions");
    }
    last_seq_ = std::max(last_seq_, e.seq);
  }

  void RunTick(const Event& e) {
    if (cancel_) return;
    const Clock::time_point start = Clock::now();
    const SessionSettings& s = settings_;
    planning::Termination termination;
    termination.deadline = start + std::chrono::duration_cast<Clock::duration>(
                                       std::chrono::duration<double>(s.planner.time_limit));
    termination.cancel = &cancel_;
    std::optional<double> time = e.time;
    if (e.timed_index >= 0) {
      if (first_timed_index_ >= 0) {
        time =
            timed_origin_ + static_cast<double>(e.timed_index - first_timed_index_) * s.tick_period;
      }
    }
    session::SessionTick tick;
    try {
      tick = session_->Tick(time, termination);
    } catch (const std::invalid_argument& ex) {
      return Diagnose(e.seq, grpc::StatusCode::INVALID_ARGUMENT,
                      std::string(ex.what()) + "; tick ignored", "tick.time");
    }
    if (cancel_ && ending()) return;  // cut short by a drain: the resumed session recomputes it
    if (e.timed_index >= 0 && first_timed_index_ < 0) {
      first_timed_index_ = e.timed_index;
      timed_origin_ = tick.time;
    }
    last_seq_ = std::max(last_seq_, e.seq);
    ++ticks_done_;

    const Clock::time_point occupancy_start = Clock::now();
    auto snapshot = std::make_shared<const occupancy::OccupancySnapshot>(
        session_->occupancy().Snapshot(s.threshold));
    {
      std::lock_guard<std::mutex> lock(mutex_);
      export_ = OccupancyExport{static_cast<uint64_t>(tick.tick) + tick_offset_,
                                session_->model().grid(), snapshot};
    }
    const double snapshot_seconds = SecondsBetween(occupancy_start, Clock::now());

    v1::SessionResponse r;
    v1::TickUpdate* u = r.mutable_tick();
    FillTick(tick, u);
    v1::TickTimings* t = u->mutable_timings();
    t->set_queue(SecondsBetween(e.received, start));
    t->set_prediction(tick.prediction_seconds);
    t->set_occupancy(tick.occupancy_seconds + snapshot_seconds);
    t->set_planning(tick.planning_seconds);
    u->set_overrun_ticks(overrun_ticks_.load());
    const int64_t tick_number = tick.tick;
    (void)SendLatestFinalized(std::move(r), [&](v1::SessionResponse* m, bool replacing) {
      const Clock::time_point delta_start = Clock::now();
      v1::TickUpdate* tu = m->mutable_tick();
      FillOccupancy(tick_number, *snapshot, replacing, tu->mutable_occupancy());
      tu->set_skipped_ticks(skipped_ticks_.load());
      const Clock::time_point end = Clock::now();
      tu->mutable_timings()->set_occupancy(tu->timings().occupancy() +
                                           SecondsBetween(delta_start, end));
      tu->mutable_timings()->set_compute(SecondsBetween(start, end));
    });
  }

  // Whether EndAtTickBoundary was called (or the session expired).
  bool ending() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return end_reason_ != nullptr;
  }

  // Ends the call, after what is queued for writing (the last tick), with the resumable status.
  void EndResumably() {
    const char* reason = nullptr;
    std::string message;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      reason = end_reason_;
      message = end_message_;
    }
    const uint64_t ticks = static_cast<uint64_t>(ticks_done_.load()) + tick_offset_;
    if (FinishAfterPending(ResumableEnd(reason, message, id_, resume_key_, ticks))) {
      spdlog::info("event=session_handed_off session_id={} reason={} ticks={}",
                   LogValue(id_or_none()), reason, ticks);
    }
  }

  // The latest tick's occupancy as an OctoMap file, on the stream.
  void RunOctomap(const Event& e) {
    const std::optional<OccupancyExport> current = CurrentOccupancy();
    if (!current) {
      return Diagnose(e.seq, grpc::StatusCode::FAILED_PRECONDITION,
                      "no tick yet: the occupancy exists from the first tick on; request ignored",
                      "octomap");
    }
    v1::SessionResponse r;
    try {
      ExportOctomap(current->grid, *current->snapshot, current->tick, e.octomap,
                    r.mutable_octomap());
    } catch (const std::exception& ex) {
      return Diagnose(e.seq, grpc::StatusCode::INTERNAL,
                      std::string("octomap export failed: ") + ex.what(), "octomap");
    }
    last_seq_ = std::max(last_seq_, e.seq);
    (void)SendReliable(std::move(r));
  }

  // Everything of a TickUpdate but the occupancy, skips and timings.
  void FillTick(const session::SessionTick& tick, v1::TickUpdate* u) const {
    const std::vector<std::string> joints = RobotJointNames();
    u->set_tick(static_cast<uint64_t>(tick.tick) + tick_offset_);
    u->set_time(tick.time);
    u->set_last_seq(last_seq_);
    u->set_poses_received(poses_received_);
    for (Eigen::Index c = 0; c < tick.posterior.size(); ++c)
      u->add_class_probabilities(tick.posterior[c]);
    const planning::TickResult& plan = tick.plan;
    for (size_t k = 0; k < plan.tasks.size(); ++k) {
      const planning::TaskPlan& p = plan.tasks[k];
      v1::TaskCost* c = u->add_task_costs();
      c->set_task_index(static_cast<int32_t>(k));
      c->set_task_name(p.name);
      c->set_status(ToPlanStatus(p.result.status));
      c->set_total(p.breakdown.total);
      c->set_occupancy(p.breakdown.interference);
      c->set_obstacle(p.breakdown.obstacle);
      c->set_smoothness(p.breakdown.smoothness);
      c->set_length(p.breakdown.length);
      c->set_iterations(p.result.iterations);
    }
    if (plan.best_task >= 0 && plan.best_task < static_cast<int>(plan.tasks.size())) {
      const planning::TaskPlan& p = plan.tasks[static_cast<size_t>(plan.best_task)];
      const Eigen::MatrixXd& q = p.result.trajectory;
      if (q.cols() >= 2) {
        double dt = p.duration > 0.0 ? p.duration / static_cast<double>(q.cols() - 1) : p.result.dt;
        if (!(dt > 0.0))
          dt = settings_.planner.trajectory_duration / static_cast<double>(q.cols() - 1);
        v1::TaskPlan* best = u->mutable_best();
        best->set_task_index(plan.best_task);
        best->set_task_name(p.name);
        v1::RobotTrajectory* traj = best->mutable_trajectory();
        for (const std::string& j : joints) traj->add_joint_names(j);
        for (Eigen::Index i = 0; i < q.cols(); ++i) {
          v1::TrajectoryPoint* point = traj->add_points();
          point->set_time(tick.time + static_cast<double>(i) * dt);
          for (Eigen::Index j = 0; j < q.rows(); ++j) point->add_positions(q(j, i));
        }
      }
    }
    v1::RobotState* rs = u->mutable_robot_state();
    rs->set_time(tick.time);
    for (Eigen::Index j = 0; j < plan.start.size(); ++j) rs->add_positions(plan.start[j]);
    for (const std::string& j : joints) rs->add_joint_names(j);
  }

  // The tick's occupancy as the client must receive it: a keyframe (first tick, interval,
  // request, or when the replaced unsent tick carried one) or a delta against what the client
  // holds. Runs under the stream's lock, knowing whether the previous tick was never sent.
  void FillOccupancy(int64_t tick, const occupancy::OccupancySnapshot& snapshot, bool replacing,
                     v1::OccupancyUpdate* out) {
    if (replacing) {
      // The replaced tick never reached the client: it still holds what it held before.
      ++skipped_ticks_;
      held_ = std::move(before_last_);
      has_held_ = has_before_last_;
      if (last_was_keyframe_) force_keyframe_ = true;
    }
    before_last_ = held_;
    has_before_last_ = has_held_;
    const bool keyframe =
        !has_held_ || force_keyframe_ || tick - last_keyframe_tick_ >= settings_.keyframe_interval;
    out->set_threshold(snapshot.threshold);
    if (keyframe) {
      out->set_keyframe(true);
      out->set_base_version(0);
      out->set_version(snapshot.version);
      for (const occupancy::VoxelProbability& v : snapshot.voxels) {
        out->add_voxel_indices(static_cast<uint32_t>(v.index));
        out->add_probabilities(v.probability);
      }
      held_ = snapshot;
      last_keyframe_tick_ = tick;
      force_keyframe_ = false;
    } else {
      const occupancy::OccupancyDelta delta = session_->occupancy().Delta(held_, settings_.epsilon);
      out->set_keyframe(false);
      out->set_base_version(delta.from_version);
      out->set_version(delta.to_version);
      for (const occupancy::VoxelProbability& v : delta.changes) {
        out->add_voxel_indices(static_cast<uint32_t>(v.index));
        out->add_probabilities(v.probability);
      }
      occupancy::ApplyDelta(delta, &held_);
    }
    last_was_keyframe_ = keyframe;
    has_held_ = true;
  }

  PlanningServiceImpl* const service_;
  CallCounter::Scope call_;
  std::atomic<bool> cancel_{false};
  std::atomic<bool> started_{false};
  std::atomic<int> diagnostics_{0};
  std::atomic<int64_t> ticks_done_{0};
  std::atomic<uint64_t> overrun_ticks_{0};
  std::atomic<uint64_t> skipped_ticks_{0};

  // Set once by OnStart (before the start event is queued; the drain task reads them after).
  SessionSettings settings_;
  StoredModel model_;
  std::string id_;

  std::string resume_key_;
  v1::SessionResume resume_;  // until RunStart folds it in
  Clock::time_point started_at_;
  Clock::duration max_age_{0};  // 0 = none

  // gRPC threads only (reads are serialised).
  uint64_t max_seq_ = 0;

  // Guarded by mutex_.
  mutable std::mutex mutex_;
  std::shared_ptr<void> slot_;
  std::deque<Event> events_;
  bool drain_scheduled_ = false;
  bool reads_done_ = false;
  bool tick_pending_ = false;  // a tick is queued or running
  int64_t timed_index_ = 0;
  std::optional<OccupancyExport> export_;
  const char* end_reason_ = nullptr;  // set by EndAtTickBoundary or the age limit
  std::string end_message_;

  // The drain task only (one at a time; the queue's mutex orders them).
  std::unique_ptr<session::PlanningSession> session_;
  std::string scene_name_;
  uint64_t last_seq_ = 0;
  uint64_t poses_received_ = 0;
  uint64_t tick_offset_ = 0;  // ticks of the session this one resumes
  int64_t first_timed_index_ = -1;
  double timed_origin_ = 0.0;
  // What the client holds (assuming the tick being written arrives) and held before that.
  occupancy::OccupancySnapshot held_;
  occupancy::OccupancySnapshot before_last_;
  bool has_held_ = false;
  bool has_before_last_ = false;
  bool last_was_keyframe_ = false;
  bool force_keyframe_ = false;
  int64_t last_keyframe_tick_ = 0;
};

// ---- Ticker --------------------------------------------------------------------------------

Ticker::Ticker() : thread_([this] { Run(); }) {}

Ticker::~Ticker() { Stop(); }

void Ticker::Schedule(Clock::time_point due, std::weak_ptr<SessionStream> session) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_) return;
    due_.emplace(due, std::move(session));
  }
  cv_.notify_one();
}

void Ticker::Stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_ && !thread_.joinable()) return;
    stop_ = true;
    due_.clear();
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
}

void Ticker::Run() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    if (due_.empty()) {
      cv_.wait(lock);
      continue;
    }
    const Clock::time_point due = due_.begin()->first;
    if (Clock::now() < due) {
      cv_.wait_until(lock, due);
      continue;
    }
    std::weak_ptr<SessionStream> weak = std::move(due_.begin()->second);
    due_.erase(due_.begin());
    lock.unlock();
    std::optional<Clock::time_point> next;
    if (std::shared_ptr<SessionStream> session = weak.lock()) next = session->OnTimer(due);
    lock.lock();
    if (next && !stop_) due_.emplace(*next, std::move(weak));
  }
}

// ---- PlanningServiceImpl ------------------------------------------------------------------

PlanningServiceImpl::PlanningServiceImpl(ModelStore* models, SceneStore* scenes,
                                         WorkerPool* planning_pool, WorkerPool* io_pool,
                                         PlanningServiceOptions options)
    : models_(models),
      scenes_(scenes),
      planning_pool_(planning_pool),
      io_pool_(io_pool),
      options_(options) {
  std::random_device rd;
  id_salt_ = (static_cast<uint64_t>(rd()) << 32) ^ rd();
}

PlanningServiceImpl::~PlanningServiceImpl() { ticker_.Stop(); }

grpc::Status PlanningServiceImpl::Availability() const {
  if (shutting_down_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down");
  if (!ready_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is loading its models");
  return grpc::Status::OK;
}

std::shared_ptr<void> PlanningServiceImpl::AcquireSessionSlot() {
  return AcquireSlot(sessions_, options_.max_sessions);
}

std::string PlanningServiceImpl::NewSessionId() {
  uint64_t n = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    n = ++id_counter_;
  }
  // A splitmix64 step over salt + counter: unique per process, hard to guess across restarts.
  uint64_t z = id_salt_ + n * 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  z ^= z >> 31;
  char buf[24];
  std::snprintf(buf, sizeof(buf), "s-%016llx", static_cast<unsigned long long>(z));
  return buf;
}

void PlanningServiceImpl::Register(const std::string& id, const std::shared_ptr<SessionStream>& s) {
  std::lock_guard<std::mutex> lock(mutex_);
  by_id_[id] = s;
}

void PlanningServiceImpl::Unregister(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  by_id_.erase(id);
}

void PlanningServiceImpl::UnregisterLive(SessionStream* stream) {
  std::lock_guard<std::mutex> lock(mutex_);
  live_.erase(stream);
}

std::shared_ptr<SessionStream> PlanningServiceImpl::FindSession(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = by_id_.find(id);
  return it == by_id_.end() ? nullptr : it->second.lock();
}

void PlanningServiceImpl::BeginShutdown() {
  shutting_down_ = true;
  std::vector<std::shared_ptr<SessionStream>> live;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [ptr, weak] : live_) {
      if (std::shared_ptr<SessionStream> s = weak.lock()) live.push_back(std::move(s));
    }
  }
  for (const std::shared_ptr<SessionStream>& s : live) {
    s->EndAtTickBoundary(kSessionDraining, kDrainingMessage);
  }
  ticker_.Stop();
}

void PlanningServiceImpl::CancelTicks() {
  std::vector<std::shared_ptr<SessionStream>> live;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [ptr, weak] : live_) {
      if (std::shared_ptr<SessionStream> s = weak.lock()) live.push_back(std::move(s));
    }
  }
  for (const std::shared_ptr<SessionStream>& s : live) s->CancelTick();
  ticker_.Stop();
}

std::chrono::steady_clock::duration PlanningServiceImpl::SessionAgeLimit() {
  if (!(options_.max_session_age > 0.0)) return Clock::duration::zero();
  double jitter = 1.0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::uniform_real_distribution<double> draw(0.9, 1.1);
    jitter = draw(age_rng_);
  }
  return std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.max_session_age * jitter));
}

grpc::ServerBidiReactor<v1::SessionRequest, v1::SessionResponse>* PlanningServiceImpl::Session(
    grpc::CallbackServerContext* context) {
  auto stream = std::make_shared<SessionStream>(context, this);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    live_[stream.get()] = stream;
  }
  if (shutting_down_)
    stream->Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
  return BidiStream<v1::SessionRequest, v1::SessionResponse>::Start(std::move(stream));
}

grpc::ServerUnaryReactor* PlanningServiceImpl::GetOccupancy(grpc::CallbackServerContext* context,
                                                            const v1::GetOccupancyRequest* request,
                                                            v1::GetOccupancyResponse* response) {
  CallCounter::Scope call = calls_.Enter();
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  grpc::Status status = Availability();
  OctomapChoice choice;
  if (status.ok()) {
    status = ParseOctomapChoice(request->format(), request->occupancy_threshold(), "", &choice);
    if (status.ok() && request->session_id().empty())
      status = InvalidField("session_id", "required");
  }
  std::optional<SessionStream::OccupancyExport> current;
  if (status.ok()) {
    std::shared_ptr<SessionStream> session = FindSession(request->session_id());
    if (!session || session->finishing()) {
      status = grpc::Status(grpc::StatusCode::NOT_FOUND,
                            "no live session '" + request->session_id() + "'");
    } else {
      current = session->CurrentOccupancy();
      if (!current)
        status = Precondition("session '" + request->session_id() + "' has not ticked yet");
    }
  }
  if (!status.ok()) {
    reactor->Finish(status);
    return reactor;
  }
  auto held = std::make_shared<CallCounter::Scope>(std::move(call));
  const bool queued = io_pool_->TrySubmit([reactor, response, current, choice, held] {
    grpc::Status result;
    try {
      ExportOctomap(current->grid, *current->snapshot, current->tick, choice, response);
    } catch (const std::exception& e) {
      result = grpc::Status(grpc::StatusCode::INTERNAL,
                            std::string("octomap export failed: ") + e.what());
    }
    reactor->Finish(result);
  });
  if (!queued) {
    reactor->Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                 "server busy: too many uploads or exports in progress"));
  }
  return reactor;
}

}  // namespace foresight::server
