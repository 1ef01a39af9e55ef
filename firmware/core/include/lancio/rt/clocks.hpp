#pragma once
// The clocks the core is given by its caller: the core reads none itself. The tick's time is an argument of
// Controller::tick; these two serve start-up's waits and the stamps of the --log-can lines. lancio-rt passes
// CLOCK_MONOTONIC and CLOCK_REALTIME; a test may pass its own.
#include <cstdint>

namespace lancio::rt {

struct Clocks {
  // Nanoseconds of a steady clock: the deadlines of discovery (the listen for another master, the wait for
  // the boards' replies). Required for discover().
  std::int64_t (*monotonic_ns)() = nullptr;
  // Wall-clock nanoseconds: the stamps of the frames sent (and received without a kernel stamp) in the
  // --log-can ring. Real-time safe (a vDSO clock read). Null: stamped 0.
  std::int64_t (*realtime_ns)() = nullptr;

  std::int64_t wall_ns() const { return realtime_ns != nullptr ? realtime_ns() : 0; }
};

}  // namespace lancio::rt
