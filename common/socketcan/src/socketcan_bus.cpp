#include "lancio/socketcan/socketcan_bus.hpp"

#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>  // glibc's if.h, never linux/if.h: the two must not both be included
#include <net/if_arp.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>
#include <utility>

namespace lancio::socketcan {

namespace {

static_assert(sizeof(can_frame) == CAN_MTU);
static_assert(kMaxFilters > 0 && kMaxBatch > 0);

thread_local std::array<char, 256> t_open_error{};

template <typename... Args>
void set_open_error(const char* fmt, Args... args) {
  std::snprintf(t_open_error.data(), t_open_error.size(), fmt, args...);
}

// Space for the ancillary data of one received frame: the timestamp and the drop counter.
constexpr std::size_t kControlBytes = CMSG_SPACE(sizeof(timespec)) + CMSG_SPACE(sizeof(std::uint32_t));

can_filter to_kernel(const Filter& f) {
  can_filter k{};
  k.can_id = f.id & CAN_SFF_MASK;
  // EFF and RTR in the mask: only standard data frames match.
  k.can_mask = (f.mask & CAN_SFF_MASK) | CAN_EFF_FLAG | CAN_RTR_FLAG;
  if (f.invert) k.can_id |= CAN_INV_FILTER;
  return k;
}

class Fd {  // closes on scope exit unless released
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }
  int release() { return std::exchange(fd_, -1); }

 private:
  int fd_;
};

}  // namespace

struct SocketCanBus::Buffers {
  std::array<can_frame, kMaxBatch> tx{};
  std::array<iovec, kMaxBatch> tx_iov{};
  std::array<mmsghdr, kMaxBatch> tx_msg{};
  std::array<can_frame, kMaxBatch> rx{};
  std::array<iovec, kMaxBatch> rx_iov{};
  std::array<mmsghdr, kMaxBatch> rx_msg{};
  alignas(cmsghdr) std::array<std::array<unsigned char, kControlBytes>, kMaxBatch> rx_control{};

  Buffers() {
    for (std::size_t i = 0; i < kMaxBatch; ++i) {
      tx_iov[i] = {&tx[i], sizeof(can_frame)};
      tx_msg[i].msg_hdr.msg_iov = &tx_iov[i];
      tx_msg[i].msg_hdr.msg_iovlen = 1;
      rx_iov[i] = {&rx[i], sizeof(can_frame)};
      rx_msg[i].msg_hdr.msg_iov = &rx_iov[i];
      rx_msg[i].msg_hdr.msg_iovlen = 1;
      rx_msg[i].msg_hdr.msg_control = rx_control[i].data();
    }
  }
};

std::string_view SocketCanBus::last_open_error() {
  return std::string_view(t_open_error.data());
}

Result<std::unique_ptr<SocketCanBus>> SocketCanBus::open(std::string_view ifname, const Options& options) {
  t_open_error[0] = '\0';
  const int name_len = static_cast<int>(std::min<std::size_t>(ifname.size(), 64));
  if (ifname.empty() || ifname.size() >= IFNAMSIZ || ifname.find('\0') != std::string_view::npos) {
    set_open_error("bad CAN interface name '%.*s' (1 to %d characters)", name_len, ifname.data(),
                   IFNAMSIZ - 1);
    return Errc::invalid_argument;
  }
  if (options.filters.size() > kMaxFilters) {
    set_open_error("%s: %zu receive filters, at most %zu", std::string(ifname).c_str(),
                   options.filters.size(), kMaxFilters);
    return Errc::invalid_argument;
  }
  std::array<char, IFNAMSIZ> name{};
  std::memcpy(name.data(), ifname.data(), ifname.size());

  Fd fd(::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW));
  if (fd.get() < 0) {
    const int e = errno;
    if (e == EAFNOSUPPORT || e == EPROTONOSUPPORT) {
      set_open_error(
          "CAN interface '%s' does not exist: this kernel has no SocketCAN (%s); run under hil/with-vcan",
          name.data(), std::strerror(e));
      return Errc::interface_missing;
    }
    set_open_error("CAN interface '%s': socket(PF_CAN, CAN_RAW) failed: %s", name.data(), std::strerror(e));
    return Errc::bus_error;
  }

  ifreq ifr{};
  std::memcpy(ifr.ifr_name, name.data(), IFNAMSIZ);
  if (::ioctl(fd.get(), SIOCGIFINDEX, &ifr) < 0) {
    const int e = errno;
    if (e == ENODEV || e == ENXIO) {
      set_open_error("CAN interface '%s' does not exist", name.data());
      return Errc::interface_missing;
    }
    set_open_error("CAN interface '%s': SIOCGIFINDEX failed: %s", name.data(), std::strerror(e));
    return Errc::bus_error;
  }
  const int ifindex = ifr.ifr_ifindex;
  if (::ioctl(fd.get(), SIOCGIFHWADDR, &ifr) == 0 && ifr.ifr_hwaddr.sa_family != ARPHRD_CAN) {
    set_open_error("interface '%s' is not a CAN interface", name.data());
    return Errc::invalid_argument;
  }
  if (::ioctl(fd.get(), SIOCGIFFLAGS, &ifr) < 0) {
    set_open_error("CAN interface '%s': SIOCGIFFLAGS failed: %s", name.data(), std::strerror(errno));
    return Errc::bus_error;
  }
  if ((ifr.ifr_flags & IFF_UP) == 0) {
    set_open_error("CAN interface '%s' is down (ip link set up %s)", name.data(), name.data());
    return Errc::interface_down;
  }

  auto setopt = [&](int level, int opt, const void* value, socklen_t size, const char* what) -> bool {
    if (::setsockopt(fd.get(), level, opt, value, size) == 0) return true;
    set_open_error("CAN interface '%s': setsockopt(%s) failed: %s", name.data(), what, std::strerror(errno));
    return false;
  };
  const int one = 1;
  const int loopback = options.loopback ? 1 : 0;
  const int own = options.receive_own_frames ? 1 : 0;
  const can_err_mask_t err_mask = options.error_frames ? (options.error_mask & CAN_ERR_MASK) : 0;
  if (!setopt(SOL_CAN_RAW, CAN_RAW_LOOPBACK, &loopback, sizeof loopback, "CAN_RAW_LOOPBACK") ||
      !setopt(SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &own, sizeof own, "CAN_RAW_RECV_OWN_MSGS") ||
      !setopt(SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask, "CAN_RAW_ERR_FILTER") ||
      !setopt(SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one, "SO_TIMESTAMPNS") ||
      !setopt(SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one, "SO_RXQ_OVFL")) {
    return Errc::bus_error;
  }
  if (options.receive_buffer_bytes > 0 &&
      !setopt(SOL_SOCKET, SO_RCVBUF, &options.receive_buffer_bytes, sizeof(int), "SO_RCVBUF")) {
    return Errc::bus_error;
  }
  if (options.send_buffer_bytes > 0 &&
      !setopt(SOL_SOCKET, SO_SNDBUF, &options.send_buffer_bytes, sizeof(int), "SO_SNDBUF")) {
    return Errc::bus_error;
  }

  std::unique_ptr<SocketCanBus> bus(new SocketCanBus());
  bus->bufs_ = std::make_unique<Buffers>();
  bus->fd_ = fd.get();
  bus->ifindex_ = ifindex;
  bus->name_ = name;
  if (const Status s = bus->apply_filters(options.filters); !s) {
    bus->fd_ = -1;
    set_open_error("CAN interface '%s': setsockopt(CAN_RAW_FILTER) failed: %s", name.data(),
                   std::strerror(bus->last_errno_));
    return s.error();
  }

  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifindex;
  if (::bind(fd.get(), reinterpret_cast<const sockaddr*>(&addr), sizeof addr) < 0) {
    const int e = errno;
    bus->fd_ = -1;
    if (e == ENODEV) {
      set_open_error("CAN interface '%s' does not exist (it vanished while opening)", name.data());
      return Errc::interface_missing;
    }
    if (e == ENETDOWN) {
      set_open_error("CAN interface '%s' is down (ip link set up %s)", name.data(), name.data());
      return Errc::interface_down;
    }
    set_open_error("CAN interface '%s': bind failed: %s", name.data(), std::strerror(e));
    return Errc::bus_error;
  }
  fd.release();
  return bus;
}

SocketCanBus::~SocketCanBus() {
  if (fd_ >= 0) ::close(fd_);
}

Errc SocketCanBus::map_errno(int e) {
  last_errno_ = e;
  switch (e) {
    case EAGAIN:
#if EWOULDBLOCK != EAGAIN
    case EWOULDBLOCK:
#endif
    case ENOBUFS:
      return Errc::would_block;
    case ENETDOWN:
    case ENXIO:
      return Errc::interface_down;
    case ENODEV:
      return Errc::interface_missing;
    default:
      return Errc::bus_error;
  }
}

Status SocketCanBus::apply_filters(std::span<const Filter> filters) {
  if (filters.size() > kMaxFilters) return Errc::invalid_argument;
  std::array<can_filter, kMaxFilters> k{};
  std::size_t n = filters.size();
  if (n == 0) {
    k[0] = to_kernel(Filter{0, 0, false});  // every standard data frame
    n = 1;
  } else {
    for (std::size_t i = 0; i < n; ++i) k[i] = to_kernel(filters[i]);
  }
  if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FILTER, k.data(),
                   static_cast<socklen_t>(n * sizeof(can_filter))) < 0) {
    last_errno_ = errno;
    return Errc::bus_error;
  }
  return {};
}

Status SocketCanBus::set_filters(std::span<const Filter> filters) {
  return apply_filters(filters);
}

Status SocketCanBus::set_error_mask(std::uint32_t mask) {
  const can_err_mask_t m = mask & CAN_ERR_MASK;
  if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &m, sizeof m) < 0) {
    last_errno_ = errno;
    return Errc::bus_error;
  }
  return {};
}

Result<std::size_t> SocketCanBus::send(std::span<const can::Frame> frames) {
  for (const can::Frame& f : frames) {
    // Standard ids only; an id carrying CAN_ERR_FLAG is an error frame (the HIL sim injects bus-off this
    // way).
    const bool error_frame = (f.id & CAN_ERR_FLAG) != 0 && (f.id & ~(CAN_ERR_FLAG | CAN_ERR_MASK)) == 0;
    if ((f.id > CAN_SFF_MASK && !error_frame) || f.len > CAN_MAX_DLEN) return Errc::invalid_argument;
  }
  Buffers& b = *bufs_;
  std::size_t sent = 0;
  while (sent < frames.size()) {
    const std::size_t n = std::min(kMaxBatch, frames.size() - sent);
    for (std::size_t i = 0; i < n; ++i) {
      const can::Frame& f = frames[sent + i];
      can_frame& k = b.tx[i];
      k = can_frame{};
      k.can_id = f.id;
      k.can_dlc = f.len;
      std::memcpy(k.data, f.data.data(), sizeof k.data);
    }
    const int r = ::sendmmsg(fd_, b.tx_msg.data(), static_cast<unsigned>(n), MSG_DONTWAIT);
    if (r < 0) {
      const int e = errno;
      if (e == EINTR) continue;
      const Errc err = map_errno(e);
      if (sent > 0) return sent;
      return err;
    }
    sent += static_cast<std::size_t>(r);
    if (static_cast<std::size_t>(r) < n) break;  // the queue filled up
  }
  return sent;
}

Result<std::size_t> SocketCanBus::receive(std::span<can::Frame> out, std::span<can::RxMeta> meta) {
  if (!meta.empty() && meta.size() < out.size()) return Errc::invalid_argument;
  Buffers& b = *bufs_;
  std::size_t got = 0;
  while (got < out.size()) {
    const std::size_t n = std::min(kMaxBatch, out.size() - got);
    for (std::size_t i = 0; i < n; ++i) {
      msghdr& h = b.rx_msg[i].msg_hdr;
      h.msg_controllen = kControlBytes;
      h.msg_flags = 0;
    }
    const int r = ::recvmmsg(fd_, b.rx_msg.data(), static_cast<unsigned>(n), MSG_DONTWAIT, nullptr);
    if (r < 0) {
      const int e = errno;
      if (e == EINTR) continue;
      if (e == EAGAIN || e == EWOULDBLOCK) break;
      const Errc err = map_errno(e);
      if (got > 0) return got;
      return err;
    }
    for (int i = 0; i < r; ++i) {
      const mmsghdr& m = b.rx_msg[static_cast<std::size_t>(i)];
      const can_frame& k = b.rx[static_cast<std::size_t>(i)];
      if (m.msg_len != sizeof(can_frame)) continue;  // not a classic frame (CAN FD is never enabled)
      const bool is_error = (k.can_id & CAN_ERR_FLAG) != 0;
      if (!is_error && (k.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG)) != 0) continue;  // filtered anyway
      can::Frame& f = out[got];
      f.id = is_error ? (k.can_id & CAN_ERR_MASK) : (k.can_id & CAN_SFF_MASK);
      f.len = std::min<std::uint8_t>(k.can_dlc, CAN_MAX_DLEN);
      std::memcpy(f.data.data(), k.data, sizeof k.data);
      std::int64_t stamp = 0;
      const msghdr& h = m.msg_hdr;
      for (cmsghdr* c = CMSG_FIRSTHDR(&h); c != nullptr; c = CMSG_NXTHDR(const_cast<msghdr*>(&h), c)) {
        if (c->cmsg_level != SOL_SOCKET) continue;
        if (c->cmsg_type == SCM_TIMESTAMPNS && c->cmsg_len >= CMSG_LEN(sizeof(timespec))) {
          timespec ts;
          std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
          stamp =
              static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + static_cast<std::int64_t>(ts.tv_nsec);
        } else if (c->cmsg_type == SO_RXQ_OVFL && c->cmsg_len >= CMSG_LEN(sizeof(std::uint32_t))) {
          std::memcpy(&rx_dropped_, CMSG_DATA(c), sizeof rx_dropped_);
        }
      }
      if (!meta.empty()) meta[got] = can::RxMeta{stamp, is_error};
      ++got;
    }
    if (static_cast<std::size_t>(r) < n) break;  // nothing more waiting
  }
  return got;
}

Result<bool> SocketCanBus::wait_readable(std::int64_t timeout_ns) {
  pollfd p{fd_, POLLIN, 0};
  timespec ts{};
  timespec* tsp = nullptr;
  if (timeout_ns >= 0) {
    ts.tv_sec = static_cast<time_t>(timeout_ns / 1'000'000'000);
    ts.tv_nsec = static_cast<long>(timeout_ns % 1'000'000'000);
    tsp = &ts;
  }
  const int r = ::ppoll(&p, 1, tsp, nullptr);
  if (r < 0) {
    if (errno == EINTR) return false;
    return map_errno(errno);
  }
  if (r == 0) return false;
  if ((p.revents & POLLIN) != 0) return true;
  if ((p.revents & (POLLERR | POLLHUP | POLLNVAL)) != 0) {
    int so_error = 0;
    socklen_t len = sizeof so_error;
    if ((p.revents & POLLNVAL) != 0) return map_errno(EBADF);
    if (::getsockopt(fd_, SOL_SOCKET, SO_ERROR, &so_error, &len) == 0 && so_error != 0)
      return map_errno(so_error);
    return map_errno(EIO);
  }
  return false;
}

}  // namespace lancio::socketcan
