#include "client/progress.h"

#include <unistd.h>

#include <cstdio>

namespace foresight::client {

ProgressBar::ProgressBar(std::string label)
    : label_(std::move(label)), tty_(isatty(STDERR_FILENO) == 1) {}

ProgressBar::~ProgressBar() { Finish(); }

void ProgressBar::Update(int done, int total, const std::string& note) {
  if (!tty_ || total <= 0) return;
  constexpr int kWidth = 30;
  const int filled = done * kWidth / total;
  std::string bar(static_cast<size_t>(filled), '#');
  bar.append(static_cast<size_t>(kWidth - filled), '.');
  std::fprintf(stderr, "\r\033[K%s [%s] %d/%d %s", label_.c_str(), bar.c_str(), done, total,
               note.c_str());
  std::fflush(stderr);
  active_ = true;
}

void ProgressBar::Finish() {
  if (active_) {
    std::fprintf(stderr, "\n");
    std::fflush(stderr);
    active_ = false;
  }
}

}  // namespace foresight::client
