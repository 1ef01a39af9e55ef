#pragma once
// --log-can: every frame lancio-rt sends or receives, in `candump -l` format (common/candump_log.hpp). The
// loop pushes CanLogEntry values into a CanLogRing (never blocks, drops counted); a CanLogWriter thread
// formats and writes them. Files are never written on the loop thread.
#include <array>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <string>
#include <thread>

#include "lancio/common/frame.hpp"
#include "lancio/rt/spsc_ring.hpp"

namespace lancio::rt {

struct CanLogEntry {
  std::int64_t timestamp_ns = 0;  // CLOCK_REALTIME (the kernel timestamp of a received frame when known)
  can::Frame frame;
  bool sent = false;         // true: lancio-rt sent it; false: received
  bool error_frame = false;  // a SocketCAN error frame (frame.id holds the CAN_ERR_* class bits)
};

inline constexpr std::size_t kCanLogCapacity = 16384;  // about 0.5 s of a saturated 1 Mbit/s bus
using CanLogRing = SpscRing<CanLogEntry, kCanLogCapacity>;

// Real-time safe: CLOCK_REALTIME in ns for log timestamps.
std::int64_t realtime_now_ns();

class CanLogWriter {
 public:
  explicit CanLogWriter(CanLogRing& ring) : ring_(ring) {}
  ~CanLogWriter();
  CanLogWriter(const CanLogWriter&) = delete;
  CanLogWriter& operator=(const CanLogWriter&) = delete;

  // Opens path and starts the thread; iface is the interface name written on every line. Throws
  // std::runtime_error naming the file if it cannot be written.
  void start(const std::string& path, const std::string& iface, int poll_ms = 20);
  // Drains, flushes, closes, joins. Idempotent.
  void stop();
  std::uint64_t written() const { return written_.load(std::memory_order_relaxed); }

 private:
  void drain_once();
  CanLogRing& ring_;
  std::FILE* file_ = nullptr;
  std::string iface_;
  int poll_ms_ = 20;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<std::uint64_t> written_{0};
  std::array<CanLogEntry, 512> batch_{};
};

}  // namespace lancio::rt
