#pragma once
// `candump -l` log lines (can-utils' log format, readable by canplayer, log2asc and cantools):
//   (1700000000.123456) vcan0 123#DEADBEEF
// Timestamp in seconds with microseconds, the interface name, the id as 3 hex digits (8 for an error frame,
// with CAN_ERR_FLAG 0x20000000 set, as candump writes it), '#', the data bytes as uppercase hex pairs.
// Both directions are real-time safe: the formatter writes into a caller-provided buffer, the parser returns
// views into its input; neither allocates nor throws.
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"

namespace lancio::can {

// Enough for any line formatted here: "(" + 20-digit seconds + "." + 6 + ") " + 15-char interface name
// (IFNAMSIZ - 1) + " " + 8-digit id + "#" + 16 hex digits + "\n" + NUL, rounded up.
inline constexpr std::size_t kCandumpLineMax = 96;
inline constexpr std::uint32_t kCanErrFlag = kErrorFrameFlag;  // linux/can.h CAN_ERR_FLAG (frame.hpp)

// Formats one log line, ending in '\n' and followed by a NUL (not counted), into out. Returns the number of
// characters written. Errors (nothing is written then): invalid_argument for a negative timestamp, an empty
// interface name or one with whitespace, '#', '(' or ')' in it, or an out buffer too small (kCandumpLineMax
// always suffices for names up to 15 characters); out_of_range for frame.len > 8, or a data frame's id above
// 0x7FF. A frame is logged as an error frame when error_frame is set (RxMeta::error_frame: id holds the
// CAN_ERR_* bits) or its id carries kErrorFrameFlag (a frame to send). timestamp_ns is CLOCK_REALTIME in ns
// (RxMeta::timestamp_ns), or any clock the caller picks; it is truncated to us. Real-time safe.
Result<std::size_t> format_candump_line(std::span<char> out, std::int64_t timestamp_ns,
                                        std::string_view iface, const Frame& frame, bool error_frame = false);

// One parsed log line. iface views the parsed text: it lives as long as that text.
struct CandumpLine {
  std::int64_t timestamp_ns = 0;
  std::string_view iface;
  Frame frame;
  bool error_frame = false;  // the id had CAN_ERR_FLAG; frame.id then holds the CAN_ERR_* class bits
};

// Parses one log line (a trailing "\n" or "\r\n" is accepted). Accepts what candump -l writes for classic
// CAN: standard 3-digit ids, 8-digit error-frame ids, optional '.' between data bytes, 1..9 fraction digits.
// Errors: invalid_argument for malformed text; out_of_range for an extended (29-bit) id, an RTR frame or a
// CAN FD frame ("##"), which lancio does not use; bad_length for more than 8 data bytes. Real-time safe.
Result<CandumpLine> parse_candump_line(std::string_view line);

}  // namespace lancio::can
