#include "server/session_stream.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <exception>
#include <stdexcept>
#include <utility>
#include <vector>

#include "core/common/cancel.h"
#include "core/common/clock.h"
#include "core/common/demand.h"
#include "server/errors.h"
#include "server/log.h"
#include "server/planning_service.h"
#include "server/session_resume.h"

namespace foresight::server {
namespace {

using Clock = common::SteadyClock;

// Diagnostics one session may send; later ones are only logged (a client that keeps sending
// ignorable messages must not grow the reliable queue without bound).
constexpr int kMaxDiagnostics = 1000;

const char* TickModeName(v1::TickMode mode) {
  return mode == v1::TICK_MODE_CLIENT ? "client" : "timed";
}

Eigen::VectorXd ToVector(const google::protobuf::RepeatedField<double>& values) {
  return Eigen::Map<const Eigen::VectorXd>(values.data(), values.size());
}

}  // namespace

SessionStream::SessionStream(grpc::CallbackServerContext* context, PlanningServiceImpl* service)
    : BidiStream(context),
      service_(service),
      call_(service->calls_.Enter()),
      queue_(service->options_.max_pending_messages) {}

void SessionStream::Fail(const grpc::Status& status) {
  cancel_ = true;
  if (FinishWith(status)) {
    spdlog::info("event=session_failed session_id={} code={} error={}", LogValue(id_or_none()),
                 static_cast<int>(status.error_code()), LogValue(status.error_message()));
  }
}

std::optional<Clock::time_point> SessionStream::OnTimer(Clock::time_point due) {
  if (finishing() || queue_.reads_closed()) return std::nullopt;
  const TimedTickClock::Wake wake = clock_->Advance(due, Clock::now());
  if (queue_.tick_pending()) {
    ++overrun_ticks_;
  } else {
    SessionEvent e;
    e.kind = SessionEvent::Kind::kTick;
    e.received = due;
    e.timed_index = wake.index;
    Enqueue(std::move(e));
  }
  overrun_ticks_ += static_cast<uint64_t>(wake.lost);
  return wake.next_due;
}

void SessionStream::EndAtTickBoundary(const char* reason, const std::string& message) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (end_reason_ != nullptr) return;
    end_reason_ = reason;
    end_message_ = message;
  }
  const bool now = queue_.RequestStop();
  if (!started_) return Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, message));
  if (now) EndResumably();
}

std::optional<SessionStream::OccupancyExport> SessionStream::CurrentOccupancy() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return export_;
}

std::string SessionStream::id_or_none() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return id_.empty() ? std::string("-") : id_;
}

// ---- gRPC threads ----------------------------------------------------------------------------

void SessionStream::OnRequest(const v1::SessionRequest& message) {
  const grpc::Status available = service_->Availability();
  if (!available.ok()) {
    // A live session of a draining server ends resumably whatever arrives meanwhile (the
    // message is dropped: its client sends it again in the resumed session's history).
    if (started_) return EndAtTickBoundary(kSessionDraining, kDrainingMessage);
    return Fail(available);
  }
  const bool is_started = started_.load();
  if (message.request_case() == v1::SessionRequest::kStart) {
    if (is_started)
      return Fail(FailedPrecondition("second start message: start comes once, first"));
    max_seq_ = message.seq();
    return OnStart(message.start());
  }
  if (!is_started) return Fail(FailedPrecondition("the first Session message must be start"));
  if (message.seq() != 0) {
    if (message.seq() <= max_seq_) {
      return Diagnose(message.seq(), grpc::StatusCode::INVALID_ARGUMENT,
                      "seq " + std::to_string(message.seq()) + " is not above the previous " +
                          std::to_string(max_seq_) + "; message ignored",
                      "seq");
    }
    max_seq_ = message.seq();
  }
  SessionEvent e;
  e.seq = message.seq();
  e.received = Clock::now();
  switch (message.request_case()) {
    case v1::SessionRequest::kPose: {
      const v1::HumanPose& pose = message.pose();
      if (pose.keypoints_size() > 0) {
        motion::KeypointFrame frame;
        const grpc::Status valid =
            ToKeypointFrame(pose, settings_.keypoints.joints, "pose", &frame);
        if (!valid.ok()) return Fail(valid);
        e.keypoints = std::move(frame);
      } else {
        const grpc::Status valid = CheckPose(pose, "pose");
        if (!valid.ok()) return Fail(valid);
        e.values = ToVector(pose.positions());
      }
      e.kind = SessionEvent::Kind::kPose;
      e.time = pose.time();
      break;
    }
    case v1::SessionRequest::kRobotState: {
      if (settings_.execution != session::Execution::kReported) {
        return Fail(FailedPrecondition(
            "robot_state needs EXECUTION_MODE_REPORTED (this session simulates the robot)"));
      }
      const grpc::Status valid = CheckRobotState(message.robot_state(), "robot_state");
      if (!valid.ok()) return Fail(valid);
      e.kind = SessionEvent::Kind::kRobotState;
      e.values = ToVector(message.robot_state().positions());
      e.velocities = ToVector(message.robot_state().velocities());
      e.joint_names.assign(message.robot_state().joint_names().begin(),
                           message.robot_state().joint_names().end());
      break;
    }
    case v1::SessionRequest::kTick: {
      if (settings_.tick_mode != v1::TICK_MODE_CLIENT) {
        return Fail(
            FailedPrecondition("tick needs TICK_MODE_CLIENT (this session ticks on the server's "
                               "clock)"));
      }
      if (message.tick().has_time()) {
        const grpc::Status valid = CheckTickTime(message.tick().time(), "tick.time");
        if (!valid.ok()) return Fail(valid);
        e.time = message.tick().time();
      }
      e.kind = SessionEvent::Kind::kTick;
      break;
    }
    case v1::SessionRequest::kKeyframe:
      e.kind = SessionEvent::Kind::kKeyframe;
      break;
    case v1::SessionRequest::kOctomap: {
      const grpc::Status valid =
          ParseOctomapChoice(message.octomap().format(), message.octomap().occupancy_threshold(),
                             "octomap.", &e.octomap);
      if (!valid.ok()) return Fail(valid);
      e.kind = SessionEvent::Kind::kOctomap;
      break;
    }
    default:
      // A newer client's message kind, or an empty envelope: ignorable.
      return Diagnose(message.seq(), grpc::StatusCode::UNIMPLEMENTED,
                      "empty or unknown SessionRequest kind; message ignored", "request");
  }
  Enqueue(std::move(e));
}

void SessionStream::OnStart(const v1::SessionStart& start) {
  SessionSettings settings;
  const grpc::Status valid = ParseSessionStart(start, &settings, service_->options_.max_tick_time,
                                               service_->options_.max_tick_work);
  if (!valid.ok()) return Fail(valid);
  std::optional<StoredModel> model = service_->models_->Find(settings.model_id);
  if (!model) {
    return Fail(InvalidField("start.model_id", "unknown model '" + settings.model_id + "'"));
  }
  std::string key = ResumeKey(model->digest, SceneIdentity(settings.scene_id, settings.scene_json));
  if (start.has_resume()) {
    const grpc::Status resumable = CheckResume(
        start.resume(), key, service_->options_.max_resume_poses, settings.keypoints.joints);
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
    if (settings_.tick_mode == v1::TICK_MODE_TIMED) clock_.emplace(settings_.tick_period);
  }
  // A world built already starts the session at once; any other waits for its build on the
  // scene pool, never on a planning worker.
  world_ = service_->scenes_->Built(settings_.scene_id, settings_.scene_json);
  started_ = true;
  SessionEvent e;
  e.kind = SessionEvent::Kind::kStart;
  e.received = Clock::now();
  Enqueue(std::move(e), /*build_scene_first=*/world_ == nullptr);
}

void SessionStream::OnReadsDone() {
  const bool finish_now = queue_.CloseReads();
  if (!started_) return Fail(FailedPrecondition("the stream closed before its start message"));
  if (finish_now) Complete();
}

void SessionStream::OnCancelled() { cancel_ = true; }

void SessionStream::OnFinished() {
  cancel_ = true;
  queue_.DropWaiting();
  std::string id;
  std::shared_ptr<void> slot;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    id = id_;
    slot = std::move(slot_);
  }
  if (!id.empty()) service_->Unregister(id);
  service_->UnregisterLive(this);
  spdlog::debug("event=session_done session_id={} ticks={}", LogValue(id_or_none()),
                ticks_done_.load());
  call_.Release();
}

void SessionStream::Enqueue(SessionEvent event, bool build_scene_first) {
  switch (queue_.Push(std::move(event))) {
    case SessionEventQueue::PushResult::kQueued:
      return;
    case SessionEventQueue::PushResult::kStartDrain:
      return build_scene_first ? SubmitSceneBuild() : SubmitDrain();
    case SessionEventQueue::PushResult::kFull:
      return Fail(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                               "more than " + std::to_string(queue_.capacity()) +
                                   " messages wait to be folded in: the client sends faster than "
                                   "the session plans"));
  }
}

void SessionStream::SubmitDrain() {
  auto self = std::static_pointer_cast<SessionStream>(shared_from_this());
  if (!service_->planning_pool_->TrySubmit([self] { self->Drain(); })) {
    queue_.DrainNotStarted();
    Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
  }
}

void SessionStream::SubmitSceneBuild() {
  auto self = std::static_pointer_cast<SessionStream>(shared_from_this());
  if (!service_->scene_pool_->TrySubmit([self] { self->BuildWorld(); })) {
    queue_.DrainNotStarted();
    const grpc::Status available = service_->Availability();
    Fail(!available.ok() ? available
                         : grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                        "too many scenes are being built: retry later"));
  }
}

void SessionStream::Diagnose(uint64_t seq, grpc::StatusCode code, const std::string& message,
                             const std::string& field) {
  if (diagnostics_.fetch_add(1) >= kMaxDiagnostics) {
    spdlog::debug("event=diagnostic_dropped session_id={} seq={} error={}", LogValue(id_or_none()),
                  seq, LogValue(message));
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

bool SessionStream::ending() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return end_reason_ != nullptr;
}

void SessionStream::EndResumably() {
  const char* reason = nullptr;
  std::string message;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    reason = end_reason_;
    message = end_message_;
  }
  const uint64_t ticks = static_cast<uint64_t>(ticks_done_.load()) + counters_.tick_offset;
  if (FinishAfterPending(ResumableEnd(reason, message, id_, resume_key_, ticks))) {
    spdlog::info("event=session_handed_off session_id={} reason={} ticks={}",
                 LogValue(id_or_none()), reason, ticks);
  }
}

void SessionStream::Complete() {
  if (FinishAfterPending(grpc::Status::OK)) {
    spdlog::info("event=session_ended session_id={} ticks={} skipped_ticks={} overrun_ticks={}",
                 LogValue(id_or_none()), ticks_done_.load(), skipped_ticks_.load(),
                 overrun_ticks_.load());
  }
}

// ---- the scene pool ----------------------------------------------------------------------

void SessionStream::BuildWorld() {
  const SessionSettings& s = settings_;
  const bool by_id = !s.scene_id.empty();
  if (!finishing() && !cancel_) {
    const Clock::time_point start = Clock::now();
    const std::string scene = by_id ? s.scene_id : std::string("inline");
    spdlog::debug("event=scene_build_started session_id={} scene={}", LogValue(id_or_none()),
                  LogValue(scene));
    try {
      world_ = by_id ? service_->scenes_->FromId(s.scene_id, &cancel_)
                     : service_->scenes_->FromJson(s.scene_json, "start.scene_json", &cancel_);
      spdlog::info("event=scene_built session_id={} scene={} ms={:.0f}", LogValue(id_or_none()),
                   LogValue(scene), common::MillisecondsSince(start));
    } catch (const Cancelled&) {  // the call ended (or the server stops) while it was built
      spdlog::info("event=scene_build_cancelled session_id={} scene={} ms={:.0f}",
                   LogValue(id_or_none()), LogValue(scene), common::MillisecondsSince(start));
      const grpc::Status available = service_->Availability();
      world_error_ = !available.ok()
                         ? available
                         : grpc::Status(grpc::StatusCode::CANCELLED, "scene build cancelled");
    } catch (const InternalError& e) {  // a bug met while building the scene, not bad input
      spdlog::error("event=session_internal_error session_id={} stage=scene error={}",
                    LogValue(id_or_none()), LogValue(e.what()));
      world_error_ = grpc::Status(
          grpc::StatusCode::INTERNAL,
          Bounded("session " + id_or_none() + ": the scene could not be built: " + e.what()));
    } catch (const std::exception& e) {  // LoadScene/ParseScene: invalid_argument; I/O: others
      world_error_ = InvalidField(by_id ? "start.scene_id" : "start.scene_json", e.what());
    }
  }
  // The drain task folds the start in (or ends a session that finished meanwhile).
  SubmitDrain();
}

// ---- the planning pool (one drain task per session at a time) -----------------------------

void SessionStream::Drain() {
  bool ticked = false;
  for (;;) {
    if (finishing()) {
      cancel_ = true;
      queue_.StopDraining();
      return;
    }
    SessionEvent e;
    switch (queue_.Take(ticked, &e)) {
      case SessionEventQueue::TakeResult::kStop:
        EndResumably();
        continue;  // finishing now: stops draining above
      case SessionEventQueue::TakeResult::kEvent:
        break;
      case SessionEventQueue::TakeResult::kYield:  // one tick per task: requeue behind the others
        return SubmitDrain();
      case SessionEventQueue::TakeResult::kIdle:
        return;
      case SessionEventQueue::TakeResult::kComplete:
        return Complete();
    }
    try {
      Process(e);
    } catch (const std::exception& ex) {
      spdlog::error("event=session_internal_error session_id={} seed={} error={}",
                    LogValue(id_or_none()), settings_.seed, LogValue(ex.what()));
      Fail(grpc::Status(grpc::StatusCode::INTERNAL,
                        Bounded("session " + id_or_none() + ": planner failure: " + ex.what())));
      continue;  // finishing now: stops draining above
    }
    if (e.kind == SessionEvent::Kind::kTick) {
      queue_.TickDone();
      ticked = true;
      if (max_age_.count() > 0 && Clock::now() - started_at_ >= max_age_) {
        EndAtTickBoundary(kSessionExpired,
                          "the session reached this server's --max-session-age; resume it");
      }
    }
  }
}

void SessionStream::Process(const SessionEvent& e) {
  switch (e.kind) {
    case SessionEvent::Kind::kStart:
      return RunStart();
    case SessionEvent::Kind::kPose:
      return RunPose(e);
    case SessionEvent::Kind::kRobotState:
      return RunRobotState(e);
    case SessionEvent::Kind::kTick:
      return RunTick(e);
    case SessionEvent::Kind::kKeyframe:
      encoder_->RequestKeyframe();
      counters_.last_seq = std::max(counters_.last_seq, e.seq);
      return;
    case SessionEvent::Kind::kOctomap:
      return RunOctomap(e);
  }
}

void SessionStream::RunStart() {
  const SessionSettings& s = settings_;
  const bool by_id = !s.scene_id.empty();
  const std::shared_ptr<const session::PlanningWorld> world = std::move(world_);
  if (!world) {
    // No build ran: the server began stopping (cancel_ without a finished call) before it.
    const grpc::Status available = service_->Availability();
    return Fail(!world_error_.ok() ? world_error_
                : !available.ok()
                    ? available
                    : grpc::Status(grpc::StatusCode::CANCELLED, "scene build cancelled"));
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
    // The robot is known now: the start state must fit its joints.
    const grpc::Status fits = CheckJointVector(s.start_state, s.start_joint_names,
                                               world->robot->joint_names(), "start.start_state");
    if (!fits.ok()) return Fail(fits);
    const std::string why = world->robot->DescribeLimitViolation(s.start_state);
    if (!why.empty()) v.Add("start.start_state.positions", why);
  }
  if (!v.empty()) return Fail(v.ToStatus());

  session::SessionConfig config;
  config.model = model_.model;
  config.world = world;
  config.tasks = s.tasks;
  config.start = s.start_state;
  config.start_velocity = s.start_velocity;
  config.planner = ToReplannerParams(s);
  config.execution = s.execution;
  // A tick's K STOMPs take the planning workers that are idle, less one kept free for each other
  // live session: a lone session plans its tasks in parallel, and a session's next tick never
  // waits for a helper busy with another session's task (a STOMP run cannot be interrupted).
  config.task_runner = [service = service_](int count, const std::function<void(int)>& job) {
    service->planning_pool_->RunBatch(count, job, std::max(0, service->live_sessions() - 1));
  };
  try {
    session_ = std::make_unique<session::PlanningSession>(std::move(config));
  } catch (const std::invalid_argument& e) {
    return Fail(InvalidField("start", e.what()));
  }
  if (s.tasks.empty()) {  // the scene's goals: their number is known only now
    const grpc::Status work = CheckTickWork(s, static_cast<int>(session_->tasks().size()),
                                            service_->options_.max_tick_work);
    if (!work.ok()) return Fail(work);
  }
  encoder_.emplace(s.occupancy);
  try {
    person_fit_.emplace(motion::HumanModel(), s.keypoints);
  } catch (const std::invalid_argument& e) {
    return Fail(InvalidField("start.keypoints", e.what()));
  }
  scene_name_ = by_id ? s.scene_id : scene.name;
  // A resumed session: the lost one's poses first, as they were streamed.
  const int resumed = resume_.poses_size();
  int folded = 0;
  for (int i = 0; i < resumed; ++i) {
    const v1::HumanPose& pose = resume_.poses(i);
    const std::string field = "start.resume.poses[" + std::to_string(i) + "]";
    std::optional<motion::KeypointFrame> frame;
    if (pose.keypoints_size() > 0) {
      frame.emplace();
      const grpc::Status valid = ToKeypointFrame(pose, s.keypoints.joints, field, &*frame);
      if (!valid.ok()) return Fail(valid);
    }
    // A keypoint pose the lost session ignored is ignored again; anything else is a bad history.
    const std::optional<PoseProblem> problem =
        FoldPose(pose.time(), frame ? Eigen::VectorXd() : ToVector(pose.positions()), frame);
    if (problem && problem->field != "pose.keypoints") {
      return Fail(InvalidField(field, problem->message));
    }
    if (!problem) ++folded;
  }
  counters_.poses_received = static_cast<uint64_t>(folded);
  counters_.tick_offset = resume_.ticks();
  const std::string previous = resume_.previous_session_id();
  resume_.Clear();

  v1::SessionResponse r;
  v1::SessionStarted* started = r.mutable_started();
  FillSessionStarted(id_, model_, scene_name_, scene, *session_->config().world->robot,
                     session_->tasks(), s, started);
  started->set_resume_key(resume_key_);
  started->set_resumed_poses(static_cast<uint64_t>(resumed));
  started->set_max_resume_poses(static_cast<uint64_t>(service_->options_.max_resume_poses));
  service_->Register(id_, std::static_pointer_cast<SessionStream>(shared_from_this()));
  if (!SendReliable(std::move(r))) return;
  spdlog::info(
      "event=session_started session_id={} model_id={} scene={} tick_mode={} "
      "execution={} seed={} tasks={} waypoints={} iterations={} label={} resumed_poses={} "
      "resumes={}",
      LogValue(id_), LogValue(s.model_id), LogValue(scene_name_), TickModeName(s.tick_mode),
      s.execution == session::Execution::kReported ? "reported" : "simulated", s.seed,
      session_->tasks().size(), s.planner.stomp.waypoints, s.planner.stomp.iterations,
      LogValue(s.label), resumed, LogValue(previous.empty() ? std::string("-") : previous));
  if (clock_) {
    service_->ticker_.Schedule(Clock::now() + clock_->period_duration(),
                               std::static_pointer_cast<SessionStream>(shared_from_this()));
  }
}

std::optional<SessionStream::PoseProblem> SessionStream::FoldPose(
    double time, const Eigen::VectorXd& values,
    const std::optional<motion::KeypointFrame>& keypoints) {
  // Checked before the fit, which must not see a frame the session will not take.
  try {
    session_->CheckPoseTime(time);
  } catch (const std::invalid_argument& ex) {
    return PoseProblem{grpc::StatusCode::INVALID_ARGUMENT,
                       std::string(ex.what()) + "; pose ignored", "pose.time"};
  }
  Eigen::VectorXd q = values;
  if (keypoints) {
    std::string why;
    const std::optional<motion::HumanPosture> fit = person_fit_->Fit(time, *keypoints, &why);
    if (!fit) {
      return PoseProblem{grpc::StatusCode::INVALID_ARGUMENT, why + "; pose ignored",
                         "pose.keypoints"};
    }
    q = *fit;
  }
  try {
    (void)session_->AddPose(time, q);
  } catch (const std::invalid_argument& ex) {
    return PoseProblem{grpc::StatusCode::INVALID_ARGUMENT,
                       std::string(ex.what()) + "; pose ignored", "pose.time"};
  }
  return std::nullopt;
}

void SessionStream::RunPose(const SessionEvent& e) {
  if (const std::optional<PoseProblem> problem = FoldPose(*e.time, e.values, e.keypoints)) {
    return Diagnose(e.seq, problem->code, problem->message, problem->field);
  }
  ++counters_.poses_received;
  counters_.last_seq = std::max(counters_.last_seq, e.seq);
}

void SessionStream::RunRobotState(const SessionEvent& e) {
  // A state of another robot (joint count or names) is a client error, not a sensor glitch.
  const grpc::Status fits = CheckJointVector(
      e.values, e.joint_names, session_->config().world->robot->joint_names(), "robot_state");
  if (!fits.ok()) return Fail(fits);
  try {
    session_->ReportRobotState(e.values, e.velocities);
  } catch (const std::invalid_argument& ex) {
    return Diagnose(e.seq, grpc::StatusCode::OUT_OF_RANGE,
                    std::string(ex.what()) + "; robot state ignored", "robot_state.positions");
  }
  counters_.last_seq = std::max(counters_.last_seq, e.seq);
}

void SessionStream::RunTick(const SessionEvent& e) {
  if (cancel_) return;
  const Clock::time_point start = Clock::now();
  const SessionSettings& s = settings_;
  planning::Termination termination;
  termination.deadline = start + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(s.planner.time_limit));
  termination.cancel = &cancel_;
  std::optional<double> time = e.time;
  if (e.timed_index >= 0) {
    if (const std::optional<double> on_grid = clock_->TimeOf(e.timed_index)) time = on_grid;
  }
  session::SessionTick tick;
  try {
    tick = session_->Tick(time, termination);
  } catch (const std::invalid_argument& ex) {
    return Diagnose(e.seq, grpc::StatusCode::INVALID_ARGUMENT,
                    std::string(ex.what()) + "; tick ignored", "tick.time");
  }
  if (cancel_ && ending()) return;  // cut short by a drain: the resumed session recomputes it
  if (e.timed_index >= 0) clock_->Anchor(e.timed_index, tick.time);
  counters_.last_seq = std::max(counters_.last_seq, e.seq);
  ++ticks_done_;

  const Clock::time_point occupancy_start = Clock::now();
  auto snapshot = std::make_shared<const occupancy::OccupancySnapshot>(
      session_->occupancy().Snapshot(s.occupancy.threshold));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    export_ = OccupancyExport{static_cast<uint64_t>(tick.tick) + counters_.tick_offset,
                              session_->model().grid(), snapshot};
  }
  const double snapshot_seconds = common::SecondsSince(occupancy_start);

  v1::SessionResponse r;
  v1::TickUpdate* u = r.mutable_tick();
  FillTickUpdate(tick, counters_, session_->config().world->robot->joint_names(), u);
  if (person_fit_ && person_fit_->any()) person_fit_->Fill(u->mutable_keypoint_fit());
  v1::TickTimings* t = u->mutable_timings();
  t->set_queue(common::Seconds(start - e.received));
  t->set_prediction(tick.prediction_seconds);
  t->set_occupancy(tick.occupancy_seconds + snapshot_seconds);
  t->set_planning(tick.planning_seconds);
  u->set_overrun_ticks(overrun_ticks_.load());
  // Under the stream's lock, knowing whether the previous tick was never sent: the occupancy
  // is encoded against exactly what the client holds.
  (void)SendLatestFinalized(std::move(r), [&](v1::SessionResponse* m, bool replacing) {
    const Clock::time_point delta_start = Clock::now();
    v1::TickUpdate* tu = m->mutable_tick();
    if (replacing) ++skipped_ticks_;
    ToProto(encoder_->Encode(tick.tick, *snapshot, session_->occupancy(), replacing),
            tu->mutable_occupancy());
    tu->set_skipped_ticks(skipped_ticks_.load());
    const Clock::time_point end = Clock::now();
    tu->mutable_timings()->set_occupancy(tu->timings().occupancy() +
                                         common::Seconds(end - delta_start));
    tu->mutable_timings()->set_compute(common::Seconds(end - start));
  });
}

void SessionStream::RunOctomap(const SessionEvent& e) {
  const std::optional<OccupancyExport> current = CurrentOccupancy();
  if (!current) {
    return Diagnose(e.seq, grpc::StatusCode::FAILED_PRECONDITION,
                    "no tick yet: the occupancy exists from the first tick on; request ignored",
                    "octomap");
  }
  v1::SessionResponse r;
  try {
    ExportOctomap(current->grid, *current->snapshot, current->tick, e.octomap, r.mutable_octomap());
  } catch (const std::exception& ex) {
    return Diagnose(e.seq, grpc::StatusCode::INTERNAL,
                    std::string("octomap export failed: ") + ex.what(), "octomap");
  }
  counters_.last_seq = std::max(counters_.last_seq, e.seq);
  (void)SendReliable(std::move(r));
}

}  // namespace foresight::server
