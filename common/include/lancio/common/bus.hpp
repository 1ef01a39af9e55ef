#pragma once
// The small bus interface everything above the driver sees. common/socketcan implements it on SocketCAN;
// tests implement it in memory. Real-time safe: implementations must not allocate or lock in these calls.
#include <cstddef>
#include <span>

#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"

namespace lancio::can {

class Bus {
 public:
  virtual ~Bus() = default;
  // Real-time safe. Sends up to frames.size() frames without blocking; returns how many were queued.
  virtual Result<std::size_t> send(std::span<const Frame> frames) = 0;
  // Real-time safe. Receives up to out.size() frames without blocking (0 when none are waiting).
  // meta may be empty or at least out.size() long.
  virtual Result<std::size_t> receive(std::span<Frame> out, std::span<RxMeta> meta) = 0;
  // Real-time safe. Waits up to timeout_ns for a frame to be readable (the only blocking call besides the
  // clock).
  virtual Result<bool> wait_readable(std::int64_t timeout_ns) = 0;
};

}  // namespace lancio::can
