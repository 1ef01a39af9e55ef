#pragma once
// lancio::can::Bus on Linux SocketCAN (CAN_RAW). The only code in lancio that calls the socket API.
//
//   auto opened = lancio::socketcan::SocketCanBus::open("vcan0");
//   if (!opened) { fprintf(stderr, "%s\n", SocketCanBus::last_open_error().data()); ... }
//   lancio::can::Bus& bus = *opened.value();
//
// Configure time (may allocate, may fail): open(), set_filters(), set_error_mask(). Loop (real-time safe:
// no heap, no locks, no exceptions; one system call per batch of up to kMaxBatch frames): send(), receive(),
// wait_readable(), and the small accessors.
#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string_view>

#include "lancio/common/bus.hpp"
#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"
#include "lancio/socketcan/error_frame.hpp"

namespace lancio::socketcan {

// Frames per recvmmsg / sendmmsg call. Longer spans are handled in several calls.
inline constexpr std::size_t kMaxBatch = 64;
// Receive filters per socket.
inline constexpr std::size_t kMaxFilters = 32;

// A receive filter on the 11-bit id: a frame passes when (frame.id & mask) == (id & mask).
// With no filters every standard data frame passes. Extended (29-bit) and RTR frames never pass.
struct Filter {
  std::uint32_t id = 0;
  std::uint32_t mask = 0x7FF;
  bool invert = false;  // pass the frames that do NOT match (CAN_INV_FILTER)
};

struct Options {
  std::span<const Filter> filters{};  // at most kMaxFilters; empty = receive every standard frame
  bool error_frames = true;           // deliver error frames (CAN_RAW_ERR_FILTER) with RxMeta::error_frame
  std::uint32_t error_mask = CAN_ERR_MASK;  // CAN_ERR_* classes to deliver; every class
  bool loopback = true;                     // other sockets on this host see our frames (CAN_RAW_LOOPBACK)
  bool receive_own_frames = false;          // this socket sees its own frames (CAN_RAW_RECV_OWN_MSGS)
  int receive_buffer_bytes = 0;             // SO_RCVBUF, 0 = kernel default
  int send_buffer_bytes = 0;                // SO_SNDBUF, 0 = kernel default
};

class SocketCanBus final : public can::Bus {
 public:
  // Configure time. Opens a non-blocking CAN_RAW socket bound to `ifname`, with kernel receive timestamps.
  // Errors: interface_missing (no such interface, or no SocketCAN in this kernel), interface_down (exists but
  // is not up), invalid_argument (bad name, not a CAN interface, too many filters), bus_error (other).
  // On error last_open_error() says what happened, naming the interface.
  static Result<std::unique_ptr<SocketCanBus>> open(std::string_view ifname, const Options& options = {});
  // The message of this thread's last failed open() ("" if none). Valid until the next open() on this thread.
  static std::string_view last_open_error();

  ~SocketCanBus() override;
  SocketCanBus(const SocketCanBus&) = delete;
  SocketCanBus& operator=(const SocketCanBus&) = delete;

  // Real-time safe. Sends the frames in order, up to kMaxBatch per sendmmsg. Returns how many the kernel
  // queued (fewer than frames.size() when its queue filled up). Errors, when nothing was queued: would_block
  // (queue full: ENOBUFS / EAGAIN), interface_down (ENETDOWN, ENXIO), interface_missing (ENODEV), bus_error
  // (other, see last_errno()), invalid_argument (a frame with id > 0x7FF or len > 8: nothing is sent).
  Result<std::size_t> send(std::span<const can::Frame> frames) override;

  // Real-time safe. Receives up to out.size() frames that are waiting (0 when none), up to kMaxBatch per
  // recvmmsg. meta (empty, or at least out.size() long) gets the kernel receive time (SO_TIMESTAMPNS,
  // CLOCK_REALTIME) and the error-frame flag; decode error frames with decode_error_frame().
  // Errors, when nothing was received: interface_down (ENETDOWN: the interface went down since the last call;
  // reported once), interface_missing (ENODEV: it was deleted), bus_error, invalid_argument (meta too short).
  Result<std::size_t> receive(std::span<can::Frame> out, std::span<can::RxMeta> meta) override;

  // Real-time safe. Waits up to timeout_ns (< 0: forever, 0: just looks) for a frame to be readable (ppoll).
  // false on timeout or when a signal interrupted the wait. A pending socket error (the interface went down)
  // is reported as its error code.
  Result<bool> wait_readable(std::int64_t timeout_ns) override;

  // Configure time (one setsockopt; no heap). Replaces the receive filters; empty = every standard frame.
  Status set_filters(std::span<const Filter> filters);
  // Configure time. Which error classes are delivered (CAN_ERR_* class bits; 0 = none).
  Status set_error_mask(std::uint32_t mask);

  // Real-time safe accessors.
  std::string_view name() const { return std::string_view(name_.data()); }
  int interface_index() const { return ifindex_; }
  int last_errno() const { return last_errno_; }  // errno of the last failed call, 0 if none
  // Frames the kernel dropped for this socket because its receive queue was full (SO_RXQ_OVFL), as of the
  // last receive(). Cumulative since open.
  std::uint32_t rx_dropped() const { return rx_dropped_; }
  // The socket's file descriptor, for callers that multiplex it with other descriptors (poll/epoll).
  int native_handle() const { return fd_; }

 private:
  SocketCanBus() = default;
  Errc map_errno(int e);
  Status apply_filters(std::span<const Filter> filters);
  struct Buffers;

  int fd_ = -1;
  int ifindex_ = 0;
  int last_errno_ = 0;
  std::uint32_t rx_dropped_ = 0;
  std::array<char, 16> name_{};    // IFNAMSIZ
  std::unique_ptr<Buffers> bufs_;  // the mmsghdr / iovec / frame / control arrays, allocated at open
};

}  // namespace lancio::socketcan
