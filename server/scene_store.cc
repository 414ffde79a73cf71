#include "server/scene_store.h"

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <utility>
#include <vector>

#include "core/planning/scene.h"
#include "server/errors.h"
#include "server/model_store.h"

namespace foresight::server {
namespace {

// What an inline scene may ask of the server: 4M distance-field nodes (16 MB of floats, far more
// than a table-top cell needs at a few centimetres), 2000 obstacles and 2e8 primitive-node
// evaluations (about two seconds of one core; the repository's scenes need about 1e6).
constexpr int64_t kMaxInlineNodes = int64_t{4} * 1024 * 1024;
constexpr int64_t kMaxInlineObstacles = 2000;
constexpr double kMaxInlineWork = 2e8;

}  // namespace

SceneStore::SceneStore(std::string dir, planning::RobotLoadOptions robots, size_t max_inline)
    : dir_(std::move(dir)), robots_(std::move(robots)), max_inline_(max_inline) {}

template <class Build>
std::shared_ptr<const session::PlanningWorld> SceneStore::GetOrBuild(const std::string& key,
                                                                     bool is_inline,
                                                                     const Build& build) {
  std::shared_ptr<Entry> entry;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::shared_ptr<Entry>& slot = entries_[key];
    if (!slot) {
      slot = std::make_shared<Entry>();
      slot->order = next_order_++;
    }
    entry = slot;
    if (is_inline) {
      // Keep at most max_inline_ inline scenes: drop the oldest others.
      std::vector<std::map<std::string, std::shared_ptr<Entry>>::iterator> inline_entries;
      for (auto it = entries_.begin(); it != entries_.end(); ++it) {
        if (it->first.rfind("json:", 0) == 0 && it->second != entry) inline_entries.push_back(it);
      }
      while (inline_entries.size() + 1 > max_inline_ && !inline_entries.empty()) {
        auto oldest = inline_entries.begin();
        for (auto it = inline_entries.begin(); it != inline_entries.end(); ++it) {
          if ((*it)->second->order < (*oldest)->second->order) oldest = it;
        }
        entries_.erase(*oldest);
        inline_entries.erase(oldest);
      }
    }
  }
  // Sessions of the same scene wait here for one build; other scenes are not held up.
  std::lock_guard<std::mutex> build_lock(entry->build_mutex);
  if (!entry->world) entry->world = build();
  return entry->world;
}

std::string SceneStore::PathOf(const std::string& id) const {
  if (!ModelStore::IsValidId(id)) {
    throw std::invalid_argument(Quoted(id) +
                                " is not a valid scene id ([A-Za-z0-9][A-Za-z0-9._-]{0,63})");
  }
  if (dir_.empty()) {
    throw std::invalid_argument("the server has no scenes directory (--scenes): send scene_json");
  }
  const std::string file = id + ".json";
  std::string path = (std::filesystem::path(dir_) / file).string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    // Named as the client names it, not by its path on the server.
    throw SceneNotFound("unknown scene '" + id + "' (no " + file + " in the scenes directory)");
  }
  return path;
}

std::shared_ptr<const session::PlanningWorld> SceneStore::FromId(const std::string& id,
                                                                 const std::atomic<bool>* cancel) {
  const std::string path = PathOf(id);
  // Messages name the file as the client does, not by its path on the server.
  return GetOrBuild("id:" + id, false, [&] {
    return session::BuildPlanningWorld(planning::LoadScene(path, robots_, id + ".json"), cancel);
  });
}

std::shared_ptr<const session::PlanningWorld> SceneStore::Built(
    const std::string& scene_id, const std::string& scene_json) const {
  const std::string key = scene_id.empty() ? "json:" + scene_json : "id:" + scene_id;
  std::shared_ptr<Entry> entry;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = entries_.find(key);
    if (it == entries_.end()) return nullptr;
    entry = it->second;
  }
  std::unique_lock<std::mutex> build_lock(entry->build_mutex, std::try_to_lock);
  return build_lock.owns_lock() ? entry->world : nullptr;
}

std::vector<std::string> SceneStore::ListIds() const {
  std::vector<std::string> ids;
  std::error_code ec;
  if (dir_.empty() || !std::filesystem::is_directory(dir_, ec)) return ids;
  for (const std::filesystem::directory_entry& entry :
       std::filesystem::directory_iterator(dir_, ec)) {
    const std::filesystem::path& p = entry.path();
    std::error_code file_ec;
    if (p.extension() != ".json" || !entry.is_regular_file(file_ec)) continue;
    const std::string id = p.stem().string();
    if (ModelStore::IsValidId(id)) ids.push_back(id);
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

SceneStore::SceneFile SceneStore::Load(const std::string& id) const {
  const std::string path = PathOf(id);
  const std::string file_name = id + ".json";
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(file_name + ": cannot open scene file");
  std::ostringstream text;
  text << in.rdbuf();
  SceneFile file;
  file.json = text.str();
  file.scene = planning::ParseScene(file.json, file_name, dir_, robots_, "the scenes directory");
  file.scene.path = path;
  return file;
}

std::shared_ptr<const session::PlanningWorld> SceneStore::FromJson(
    const std::string& json, const std::string& source, const std::atomic<bool>* cancel) {
  // An inline scene's octree files resolve inside the scenes directory (none without one).
  return GetOrBuild("json:" + json, true, [&] {
    planning::Scene scene =
        planning::ParseScene(json, source, dir_, robots_, "the scenes directory");
    // A client's scene must not make the server build a huge distance field.
    planning::DistanceFieldParams& field = scene.distance_field;
    field.max_nodes = std::min(field.max_nodes, kMaxInlineNodes);
    field.max_obstacles = std::min(field.max_obstacles, kMaxInlineObstacles);
    field.max_work = std::min(field.max_work, kMaxInlineWork);
    return session::BuildPlanningWorld(std::move(scene), cancel);
  });
}

}  // namespace foresight::server
