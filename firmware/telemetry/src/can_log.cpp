#include "lancio/rt/can_log.hpp"

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <span>
#include <stdexcept>

#include "lancio/common/candump_log.hpp"

namespace lancio::rt {

std::int64_t realtime_now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

CanLogWriter::~CanLogWriter() {
  stop();
}

void CanLogWriter::start(const std::string& path, const std::string& iface, int poll_ms) {
  file_ = std::fopen(path.c_str(), "w");
  if (!file_)
    throw std::runtime_error("CAN log " + path + ": cannot open for writing: " + std::strerror(errno));
  iface_ = iface;
  poll_ms_ = poll_ms;
  running_.store(true);
  thread_ = std::thread([this] {
    while (running_.load()) {
      drain_once();
      std::this_thread::sleep_for(std::chrono::milliseconds(poll_ms_));
    }
    drain_once();
  });
}

void CanLogWriter::stop() {
  if (thread_.joinable()) {
    running_.store(false);
    thread_.join();
  }
  if (file_) {
    drain_once();
    std::fclose(file_);
    file_ = nullptr;
  }
}

void CanLogWriter::drain_once() {
  if (!file_) return;
  char line[can::kCandumpLineMax];
  for (;;) {
    const std::size_t n = ring_.pop(std::span<CanLogEntry>(batch_));
    if (n == 0) break;
    for (std::size_t i = 0; i < n; ++i) {
      const CanLogEntry& e = batch_[i];
      const auto len = can::format_candump_line(line, e.timestamp_ns, iface_, e.frame, e.error_frame);
      if (len.ok()) std::fwrite(line, 1, len.value(), file_);
    }
    written_.fetch_add(n, std::memory_order_relaxed);
  }
  std::fflush(file_);
}

}  // namespace lancio::rt
