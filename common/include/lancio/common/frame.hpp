#pragma once
// A classic CAN frame as lancio sees it: 11-bit id, 0..8 data bytes. Plain value type, no allocation.
#include <array>
#include <cstdint>

namespace lancio::can {

struct Frame {
  std::uint32_t id = 0;       // 11-bit standard id (bits above 10 must be zero)
  std::uint8_t len = 0;       // data length code, 0..8
  std::array<std::uint8_t, 8> data{};
  bool operator==(const Frame&) const = default;
};

// Where a received frame came from, beyond its bytes. Filled by the bus driver.
struct RxMeta {
  std::int64_t timestamp_ns = 0;  // kernel receive time (CLOCK_REALTIME, SO_TIMESTAMPNS), 0 if unknown
  bool error_frame = false;       // CAN_ERR_FLAG was set; `frame.id` then holds the CAN_ERR_* class bits
};

}  // namespace lancio::can
