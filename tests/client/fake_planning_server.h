#pragma once

// An in-process stand-in for PlanningService.Session, for testing `foresight replay` without the
// real planner: it follows the protocol (started, ticks in both tick modes, keyframe + deltas,
// rich errors) and computes every tick deterministically from the inputs folded in and the seed.

#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/planning/scene.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace foresight::testing {

class FakePlanningService final : public foresight::v1::PlanningService::Service {
 public:
  using Request = foresight::v1::SessionRequest;
  using Response = foresight::v1::SessionResponse;
  static constexpr int kGridSide = 12;

  // Sessions refused with UNAVAILABLE before one is served.
  std::atomic<int> unavailable_first{0};
  std::atomic<int> sessions{0};
  std::atomic<int> poses{0};  // poses received over every session

  grpc::Status Session(grpc::ServerContext* /*context*/,
                       grpc::ServerReaderWriter<Response, Request>* stream) override {
    Request first;
    if (!stream->Read(&first)) return grpc::Status::OK;
    if (sessions++ < unavailable_first) {
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "still loading the models");
    }
    if (!first.has_start()) {
      return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "the first message must be start");
    }
    const foresight::v1::SessionStart& start = first.start();
    if (start.model_id() != "fake") {
      google::rpc::BadRequest bad;
      auto* v = bad.add_field_violations();
      v->set_field("start.model_id");
      v->set_description("unknown model '" + start.model_id() + "'");
      google::rpc::Status details;
      details.set_code(static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
      details.set_message("unknown model");
      details.add_details()->PackFrom(bad);
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "unknown model",
                          details.SerializeAsString());
    }
    planning::Scene scene = start.has_scene_json()
                                ? planning::ParseScene(start.scene_json(), "inline")
                                : planning::LoadScene(std::string(FORESIGHT_SOURCE_DIR) +
                                                      "/scenes/" + start.scene_id() + ".json");
    State st;
    st.seed = start.seed();
    st.period = start.tick_period() > 0 ? start.tick_period() : 0.1;
    st.robot = scene.start;
    for (const auto& g : scene.goals) st.goals.push_back(g.configuration);

    Response r;
    auto* s = r.mutable_started();
    s->set_session_id("fake-" + std::to_string(sessions.load()));
    s->mutable_model()->set_model_id(start.model_id());
    for (int k = 0; k < 3; ++k)
      s->mutable_model()->add_classes()->set_name("class_" + std::to_string(k));
    auto* grid = s->mutable_model()->mutable_grid();
    grid->mutable_origin()->set_x(-0.6);
    grid->mutable_origin()->set_y(-2.2);
    grid->mutable_origin()->set_z(0.3);
    grid->set_nx(kGridSide);
    grid->set_ny(kGridSide);
    grid->set_nz(kGridSide);
    grid->set_voxel_size(0.08);
    s->set_scene_name(scene.name);
    for (const auto& g : scene.goals) s->add_tasks()->set_name(g.name);
    s->set_tick_mode(start.tick_mode() == foresight::v1::TICK_MODE_CLIENT
                         ? foresight::v1::TICK_MODE_CLIENT
                         : foresight::v1::TICK_MODE_TIMED);
    s->set_tick_period(st.period);
    s->set_seed(start.seed());
    if (!stream->Write(r)) return grpc::Status::OK;

    if (s->tick_mode() == foresight::v1::TICK_MODE_CLIENT) {
      Request q;
      while (stream->Read(&q)) {
        if (q.has_pose()) {
          Fold(&st, q);
        } else if (q.has_keyframe()) {
          st.keyframe = true;
          st.last_seq = std::max(st.last_seq, q.seq());
        } else if (q.has_tick()) {
          st.last_seq = std::max(st.last_seq, q.seq());
          if (!stream->Write(
                  Tick(&st, q.tick().has_time() ? q.tick().time() : st.time + st.period)))
            break;
        }
      }
      return grpc::Status::OK;
    }
    // Timed: a reader thread folds the inputs in; this thread ticks every period.
    std::mutex mutex;
    std::atomic<bool> done{false};
    std::thread reader([&] {
      Request q;
      while (stream->Read(&q)) {
        std::lock_guard<std::mutex> lock(mutex);
        if (q.has_pose()) Fold(&st, q);
        if (q.has_keyframe()) st.keyframe = true;
      }
      done = true;
    });
    bool open = true;
    while (open) {
      const bool last = done;
      std::this_thread::sleep_for(std::chrono::duration<double>(st.period));
      Response t;
      {
        std::lock_guard<std::mutex> lock(mutex);
        t = Tick(&st, st.latest_pose_time + 0.0);
      }
      open = stream->Write(t) && !last;
    }
    reader.join();
    return grpc::Status::OK;
  }

 private:
  struct State {
    uint64_t seed = 0;
    double period = 0.1;
    uint64_t tick = 0;
    uint64_t last_seq = 0;
    uint64_t poses = 0;
    double time = 0.0;
    double latest_pose_time = 0.0;
    double pose_sum = 0.0;  // sum of every DoF of every pose (the inputs drive the output)
    bool keyframe = true;
    uint64_t version = 0;
    std::map<uint32_t, float> sent;
    Eigen::VectorXd robot;
    std::vector<Eigen::VectorXd> goals;
  };

  void Fold(State* st, const Request& q) {
    ++poses;
    ++st->poses;
    st->last_seq = std::max(st->last_seq, q.seq());
    st->latest_pose_time = q.pose().time();
    for (double v : q.pose().positions()) st->pose_sum += v;
  }

  static Response Tick(State* st, double time) {
    const auto t0 = std::chrono::steady_clock::now();
    Response r;
    auto* t = r.mutable_tick();
    t->set_tick(++st->tick);
    st->time = std::max(st->time, time);
    t->set_time(st->time);
    t->set_last_seq(st->last_seq);
    t->set_poses_received(st->poses);
    // Posterior: moves from class 0 to class 2 as poses arrive.
    const double f = std::min(2.0, 0.05 * static_cast<double>(st->poses));
    double total = 0.0;
    std::vector<double> p(3);
    for (int k = 0; k < 3; ++k) total += p[k] = std::exp(-2.0 * (k - f) * (k - f));
    for (double v : p) t->add_class_probabilities(v / total);
    // Occupancy: a blob whose place follows the inputs.
    std::map<uint32_t, float> now;
    const int shift = static_cast<int>(st->poses % 5);
    for (int k = 2; k < 8; ++k) {
      for (int j = 2 + shift; j < 6 + shift; ++j) {
        for (int i = 3; i < 8; ++i) {
          const uint32_t index = static_cast<uint32_t>(i + kGridSide * (j + kGridSide * k));
          now[index] = static_cast<float>(0.1 + 0.08 * ((i + j + k + st->poses) % 10));
        }
      }
    }
    auto* occ = t->mutable_occupancy();
    occ->set_threshold(0.05f);
    occ->set_keyframe(st->keyframe);
    occ->set_base_version(st->keyframe ? 0 : st->version);
    occ->set_version(++st->version);
    std::map<uint32_t, float> listed;
    if (st->keyframe) {
      listed = now;
    } else {
      for (const auto& [i, v] : now) {
        auto it = st->sent.find(i);
        if (it == st->sent.end() || std::abs(it->second - v) > 0.01f) listed[i] = v;
      }
      for (const auto& [i, v] : st->sent) {
        if (!now.count(i)) listed[i] = 0.0f;
      }
    }
    for (const auto& [i, v] : listed) {
      occ->add_voxel_indices(i);
      occ->add_probabilities(v);
    }
    st->sent = now;
    st->keyframe = false;
    // Plans: straight lines to every goal; the best switches once the motion is half seen.
    const int best = st->poses > 40 ? 1 : 0;
    for (size_t k = 0; k < st->goals.size(); ++k) {
      auto* c = t->add_task_costs();
      c->set_task_index(static_cast<int>(k));
      c->set_task_name("task" + std::to_string(k));
      c->set_status(foresight::v1::PLAN_STATUS_SOLVED);
      const double d = (st->goals[k] - st->robot).norm();
      c->set_occupancy(
          static_cast<int>(k) == best ? 0.1 : 1.0 + 1e-3 * static_cast<double>(st->seed % 7));
      c->set_smoothness(d);
      c->set_total(c->occupancy() + c->smoothness());
    }
    const Eigen::VectorXd goal = st->goals[static_cast<size_t>(best)];
    auto* plan = t->mutable_best();
    plan->set_task_index(best);
    for (int w = 0; w < 6; ++w) {
      auto* pt = plan->mutable_trajectory()->add_points();
      pt->set_time(st->time + 0.2 * w);
      const Eigen::VectorXd q = st->robot + (goal - st->robot) * (w / 5.0);
      for (int j = 0; j < q.size(); ++j) pt->add_positions(q(j));
    }
    auto* rs = t->mutable_robot_state();
    rs->set_time(st->time);
    for (int j = 0; j < st->robot.size(); ++j) rs->add_positions(st->robot(j));
    st->robot += 0.1 * (goal - st->robot);
    t->mutable_timings()->set_compute(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() + 1e-9);
    return r;
  }
};

// The fake on 127.0.0.1 with a port of its choosing, for the life of the object.
class FakePlanningServer {
 public:
  FakePlanningServer() {
    grpc::ServerBuilder b;
    b.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port_);
    b.RegisterService(&service_);
    server_ = b.BuildAndStart();
  }
  ~FakePlanningServer() {
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  }
  FakePlanningServer(const FakePlanningServer&) = delete;
  FakePlanningServer& operator=(const FakePlanningServer&) = delete;

  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  FakePlanningService& service() { return service_; }

 private:
  FakePlanningService service_;
  int port_ = 0;
  std::unique_ptr<grpc::Server> server_;
};

}  // namespace foresight::testing
