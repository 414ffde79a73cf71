#pragma once

#include <atomic>
#include <cstddef>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/planning/scene.h"
#include "core/session/session.h"

namespace foresight::server {

// A scene id without a file in the scenes directory.
class SceneNotFound : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// The planning worlds (scene + robot + signed distance field) of the server's sessions, built
// once and shared: by scene id, from <dir>/<id>.json, and by content for scenes sent inline
// (at most `max_inline` of those are kept; the oldest is dropped first). A world is built by the
// first caller that needs it; concurrent callers of the same scene wait for that build instead of
// repeating it. Thread-safe.
class SceneStore {
 public:
  // `dir` may be empty (no scene files: only inline scenes work). Scenes' robots are loaded from
  // `robots` (search path and caps).
  explicit SceneStore(std::string dir, planning::RobotLoadOptions robots = {},
                      size_t max_inline = 8);

  const std::string& dir() const { return dir_; }

  // The world of scene file <dir>/<id>.json. Throws std::invalid_argument for an id that is not
  // [A-Za-z0-9][A-Za-z0-9._-]{0,63}, a missing directory or file, or a file LoadScene or
  // BuildPlanningWorld rejects (the message names the file and field). A failed build is not
  // cached: a fixed file is picked up by the next call.
  // A build that reads `cancel` (may be null) true throws foresight::Cancelled and caches nothing.
  [[nodiscard]] std::shared_ptr<const session::PlanningWorld> FromId(
      const std::string& id, const std::atomic<bool>* cancel = nullptr);

  // The ids of the directory's scene files (<id>.json with a valid id), sorted; empty without a
  // directory.
  [[nodiscard]] std::vector<std::string> ListIds() const;

  // A scene file of the directory, loaded (no distance field is built) with its text.
  struct SceneFile {
    planning::Scene scene;
    std::string json;
  };
  // The file <dir>/<id>.json. Throws SceneNotFound for an id without a file, and
  // std::invalid_argument as FromId does for a malformed id or a file LoadScene rejects.
  [[nodiscard]] SceneFile Load(const std::string& id) const;

  // The world of a whole scene file's JSON text. Throws std::invalid_argument as ParseScene and
  // BuildPlanningWorld do; `source` names the scene in messages.
  [[nodiscard]] std::shared_ptr<const session::PlanningWorld> FromJson(
      const std::string& json, const std::string& source,
      const std::atomic<bool>* cancel = nullptr);

  // The world FromId(scene_id) (scene_id not empty) or FromJson(scene_json) would return when it
  // is built already and no build of it runs now; null otherwise. Never blocks, never builds.
  [[nodiscard]] std::shared_ptr<const session::PlanningWorld> Built(
      const std::string& scene_id, const std::string& scene_json) const;

 private:
  // One cache slot: built once under its own mutex.
  struct Entry {
    std::mutex build_mutex;
    std::shared_ptr<const session::PlanningWorld> world;
    uint64_t order = 0;  // insertion order, for evicting inline scenes
  };
  // The path of scene `id`; throws as FromId for a malformed id or a missing directory.
  [[nodiscard]] std::string PathOf(const std::string& id) const;

  template <class Build>
  std::shared_ptr<const session::PlanningWorld> GetOrBuild(const std::string& key, bool is_inline,
                                                           const Build& build);

  const std::string dir_;
  const planning::RobotLoadOptions robots_;
  const size_t max_inline_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<Entry>> entries_;  // "id:<id>" or "json:<hash>"
  uint64_t next_order_ = 0;
};

}  // namespace foresight::server
