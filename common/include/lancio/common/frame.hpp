#pragma once
// A classic CAN frame as lancio sees it: 11-bit id, 0..8 data bytes. Plain value type, no allocation.
#include <array>
#include <cstdint>

namespace lancio::can {

// Marks a frame to send as a CAN error frame (SocketCAN's CAN_ERR_FLAG); used only by HIL fault injection.
inline constexpr std::uint32_t kErrorFrameFlag = 0x20000000u;

struct Frame {
  std::uint32_t id = 0;  // 11-bit standard id; on send only, kErrorFrameFlag | CAN_ERR_* bits = error frame

  std::uint8_t len = 0;  // data length code, 0..8
  std::array<std::uint8_t, 8> data{};
  bool operator==(const Frame&) const = default;
};

// Where a received frame came from, beyond its bytes. Filled by the bus driver.
struct RxMeta {
  std::int64_t timestamp_ns = 0;  // kernel receive time (CLOCK_REALTIME, SO_TIMESTAMPNS), 0 if unknown
  bool error_frame = false;       // CAN_ERR_FLAG was set; `frame.id` then holds the CAN_ERR_* class bits
};

}  // namespace lancio::can
