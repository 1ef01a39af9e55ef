// What the one-stack session and the --stacks coordinator share (internal.hpp).
#include "internal.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>

namespace lancio::babble::detail {

void append_synced(const std::string& path, const std::string& text) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
  const ssize_t w = ::write(fd, text.data(), text.size());
  const int e = errno;
  const bool ok = w == static_cast<ssize_t>(text.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok) throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(e)));
}

void Progress::start(std::size_t total, std::size_t done, std::size_t kept, std::size_t discarded,
                     const std::string& what) {
  total_ = total;
  done_ = done;
  kept_ = kept;
  discarded_ = discarded;
  run_ = 0;
  t0_ = std::chrono::steady_clock::now();
  if (!out_) return;
  *out_ << fmt::format("babble: {} of {} trials to run ({} in the file){}\n", total_ - done_, total_, done_,
                       what);
  out_->flush();
}

void Progress::line(const std::string& text) {
  if (!out_) return;
  if (tty_ && bar_shown_) *out_ << "\r\033[K";
  *out_ << "babble: " << text << '\n';
  bar_shown_ = false;
  if (tty_) draw_bar();
  out_->flush();
}

std::string Progress::rate_text() const {
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  const double per_min = wall > 0 ? 60.0 * static_cast<double>(run_) / wall : 0.0;
  std::string eta = "--:--";
  if (run_ > 0 && done_ < total_) {
    const double left = static_cast<double>(total_ - done_) * wall / static_cast<double>(run_);
    const long s = std::lround(left);
    eta = s >= 3600 ? fmt::format("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
                    : fmt::format("{:02}:{:02}", s / 60, s % 60);
  } else if (done_ >= total_) {
    eta = "00:00";
  }
  return fmt::format("{:.1f} trials/min, ETA {}", per_min, eta);
}

void Progress::draw_bar() {
  constexpr int kWidth = 30;
  const int filled = total_ ? static_cast<int>(kWidth * done_ / total_) : kWidth;
  *out_ << fmt::format("\r\033[K[{}{}] {}/{}  kept {}  discarded {}  {}",
                       std::string(static_cast<std::size_t>(filled), '#'),
                       std::string(static_cast<std::size_t>(kWidth - filled), '.'), done_, total_, kept_,
                       discarded_, rate_text());
  bar_shown_ = true;
}

void Progress::trial(const dataset::Trial& t) {
  ++done_, ++run_;
  (t.meta.kept ? kept_ : discarded_) += 1;
  if (!out_) return;
  if (tty_) {
    if (!t.meta.kept) {
      line(fmt::format("trial {} discarded after {} steps: {}", t.meta.index, t.steps.size(), t.meta.reason));
      return;
    }
    draw_bar();
  } else {
    *out_ << fmt::format(
        "babble: trial {}/{} (index {}, {} sinusoids) {}: kept {}, discarded {}, {}\n", done_, total_,
        t.meta.index, static_cast<int>(t.meta.sinusoids),
        t.meta.kept ? "kept" : fmt::format("discarded after {} steps: {}", t.steps.size(), t.meta.reason),
        kept_, discarded_, rate_text());
  }
  out_->flush();
}

void Progress::end() {
  if (out_ && tty_ && bar_shown_) {
    *out_ << '\n';
    out_->flush();
    bar_shown_ = false;
  }
}

}  // namespace lancio::babble::detail
