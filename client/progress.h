#pragma once

#include <string>

namespace foresight::client {

// A one-line progress bar on stderr when stderr is a terminal; silent otherwise (logs and pipes
// get the final summary only).
class ProgressBar {
 public:
  explicit ProgressBar(std::string label);
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  // Redraws the bar at done/total with a short note (e.g. the item just finished).
  void Update(int done, int total, const std::string& note);
  // Ends the bar's line (also done by the destructor).
  void Finish();

 private:
  std::string label_;
  bool tty_ = false;
  bool active_ = false;
};

}  // namespace foresight::client
