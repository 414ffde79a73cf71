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
#include "server/model_store.h"

namespace foresight::server {
namespace {

// Distance-field nodes an inline scene may ask for: 4M floats = 16 MB, far more than a
// table-top cell needs at a few centimetres.
constexpr int64_t kMaxInlineNodes = int64_t{4} * 1024 * 1024;

}  // namespace

SceneStore::SceneStore(std::string dir, size_t max_inline)
    : dir_(std::move(dir)), max_inline_(max_inline) {}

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
    throw std::invalid_argument("'" + id +
                                "' is not a valid scene id ([A-Za-z0-9][A-Za-z0-9._-]{0,63})");
  }
  if (dir_.empty()) {
    throw std::invalid_argument("the server has no scenes directory (--scenes): send scene_json");
  }
  const std::string path = (std::filesystem::path(dir_) / (id + ".json")).string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw SceneNotFound("unknown scene '" + id + "' (no " + path + ")");
  }
  return path;
}

std::shared_ptr<const session::PlanningWorld> SceneStore::FromId(const std::string& id) {
  const std::string path = PathOf(id);
  return GetOrBuild("id:" + id, false,
                    [&] { return session::BuildPlanningWorld(planning::LoadScene(path)); });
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
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open scene file");
  std::ostringstream text;
  text << in.rdbuf();
  SceneFile file;
  file.json = text.str();
  file.scene = planning::ParseScene(file.json, path, dir_);
  file.scene.path = path;
  return file;
}

std::shared_ptr<const session::PlanningWorld> SceneStore::FromJson(const std::string& json,
                                                                   const std::string& source) {
  // Relative octree paths of an inline scene resolve against the scenes directory.
  const std::string base = dir_.empty() ? std::string(".") : dir_;
  return GetOrBuild("json:" + json, true, [&] {
    planning::Scene scene = planning::ParseScene(json, source, base);
    // A client's scene must not make the server build a huge distance field.
    scene.distance_field.max_nodes = std::min(scene.distance_field.max_nodes, kMaxInlineNodes);
    return session::BuildPlanningWorld(std::move(scene));
  });
}

}  // namespace foresight::server
