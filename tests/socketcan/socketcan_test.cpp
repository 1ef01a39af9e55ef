// SocketCanBus on a real vcan interface. Runs inside hil/with-vcan (ctest label hil): $LANCIO_CAN (default
// vcan0) exists and is up. Tests that take an interface down create their own (and skip if they cannot).
#include <gtest/gtest.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdlib>
#include <string>
#include <vector>

#include "lancio/socketcan/socketcan_bus.hpp"

namespace {

using lancio::Errc;
using lancio::can::Frame;
using lancio::can::RxMeta;
using lancio::socketcan::Filter;
using lancio::socketcan::Options;
using lancio::socketcan::SocketCanBus;

std::string can_name() {
  const char* n = std::getenv("LANCIO_CAN");
  return n != nullptr && *n != '\0' ? n : "vcan0";
}

std::unique_ptr<SocketCanBus> open_or_die(const std::string& name, const Options& options = {}) {
  auto r = SocketCanBus::open(name, options);
  if (!r) {
    ADD_FAILURE() << "open(" << name << "): " << lancio::to_string(r.error()) << ": "
                  << SocketCanBus::last_open_error() << " (run through hil/with-vcan)";
    return nullptr;
  }
  return std::move(r.value());
}

Frame make(std::uint32_t id, std::uint8_t len, std::uint8_t seed) {
  Frame f;
  f.id = id;
  f.len = len;
  for (std::uint8_t i = 0; i < len; ++i) f.data[i] = static_cast<std::uint8_t>(seed * 7 + i);
  return f;
}

std::int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Receives until `want` frames arrived or `timeout_ms` passed.
std::size_t receive_n(SocketCanBus& bus, std::vector<Frame>& frames, std::vector<RxMeta>& meta,
                      std::size_t want, int timeout_ms = 5000) {
  frames.resize(want);
  meta.resize(want);
  std::size_t got = 0;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (got < want && std::chrono::steady_clock::now() < end) {
    auto w = bus.wait_readable(100'000'000);
    if (!w.ok()) {
      ADD_FAILURE() << "wait_readable: " << lancio::to_string(w.error());
      break;
    }
    if (!w.value()) continue;
    auto r = bus.receive(std::span(frames).subspan(got), std::span(meta).subspan(got));
    if (!r.ok()) {
      ADD_FAILURE() << "receive: " << lancio::to_string(r.error());
      break;
    }
    got += r.value();
  }
  frames.resize(got);
  meta.resize(got);
  return got;
}

bool run(const std::string& cmd) {
  return std::system((cmd + " >/dev/null 2>&1").c_str()) == 0;
}

// A vcan interface of our own, to take down and up without disturbing anyone on $LANCIO_CAN.
class OwnInterface {
 public:
  OwnInterface() : name_("lcdn" + std::to_string(::getpid() % 100000)) {
    ok_ = run("ip link add dev " + name_ + " type vcan") && run("ip link set up " + name_);
  }
  ~OwnInterface() {
    if (ok_) run("ip link del dev " + name_);
  }
  OwnInterface(const OwnInterface&) = delete;
  OwnInterface& operator=(const OwnInterface&) = delete;
  bool ok() const { return ok_; }
  const std::string& name() const { return name_; }
  bool down() { return run("ip link set down " + name_); }
  bool up() { return run("ip link set up " + name_); }

 private:
  std::string name_;
  bool ok_ = false;
};

TEST(SocketCan, MissingInterfaceIsNamed) {
  auto r = SocketCanBus::open("lancionope0");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error(), Errc::interface_missing);
  EXPECT_NE(SocketCanBus::last_open_error().find("lancionope0"), std::string_view::npos)
      << SocketCanBus::last_open_error();
}

TEST(SocketCan, BadNames) {
  EXPECT_EQ(SocketCanBus::open("").error(), Errc::invalid_argument);
  EXPECT_EQ(SocketCanBus::open("a-name-that-is-too-long").error(), Errc::invalid_argument);
  EXPECT_NE(SocketCanBus::last_open_error().find("a-name-that-is-too-long"), std::string_view::npos);
  // lo exists but is not a CAN interface.
  EXPECT_EQ(SocketCanBus::open("lo").error(), Errc::invalid_argument);
  EXPECT_NE(SocketCanBus::last_open_error().find("'lo'"), std::string_view::npos);
}

TEST(SocketCan, RoundTripOfABatchOf100) {
  auto tx = open_or_die(can_name());
  auto rx = open_or_die(can_name());
  ASSERT_TRUE(tx && rx);
  EXPECT_EQ(tx->name(), can_name());
  EXPECT_GT(tx->interface_index(), 0);

  std::vector<Frame> sent;
  for (std::uint32_t i = 0; i < 100; ++i)
    sent.push_back(make(i * 17 % 0x800, static_cast<std::uint8_t>(i % 9), static_cast<std::uint8_t>(i)));
  const std::int64_t before = realtime_ns();
  auto s = tx->send(sent);  // more than kMaxBatch: two sendmmsg calls
  ASSERT_TRUE(s.ok()) << lancio::to_string(s.error());
  ASSERT_EQ(s.value(), sent.size());

  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  ASSERT_EQ(receive_n(*rx, got, meta, sent.size()), sent.size());
  const std::int64_t after = realtime_ns();
  for (std::size_t i = 0; i < sent.size(); ++i) {
    EXPECT_EQ(got[i].id, sent[i].id) << i;
    EXPECT_EQ(got[i].len, sent[i].len) << i;
    for (std::size_t b = 0; b < sent[i].len; ++b) EXPECT_EQ(got[i].data[b], sent[i].data[b]) << i << ":" << b;
    EXPECT_FALSE(meta[i].error_frame);
    EXPECT_GE(meta[i].timestamp_ns, before - 1'000'000) << i;  // 1 ms slack for clock granularity
    EXPECT_LE(meta[i].timestamp_ns, after + 1'000'000) << i;
    if (i > 0) {
      EXPECT_GE(meta[i].timestamp_ns, meta[i - 1].timestamp_ns) << i;
    }
  }
  EXPECT_GT(meta.back().timestamp_ns, meta.front().timestamp_ns);
  EXPECT_EQ(rx->rx_dropped(), 0u);

  // Own frames are off by default: the sender saw nothing.
  std::array<Frame, 4> none{};
  auto own = tx->receive(none, {});
  ASSERT_TRUE(own.ok());
  EXPECT_EQ(own.value(), 0u);
}

TEST(SocketCan, ReceiveOwnFramesAndLoopbackOff) {
  Options own_opts;
  own_opts.receive_own_frames = true;
  auto own = open_or_die(can_name(), own_opts);
  Options quiet_opts;
  quiet_opts.loopback = false;  // nobody on this host sees these
  auto quiet = open_or_die(can_name(), quiet_opts);
  ASSERT_TRUE(own && quiet);

  const Frame f = make(0x321, 8, 3);
  ASSERT_EQ(quiet->send(std::span(&f, 1)).value(), 1u);  // not looped back: own must not see it
  const Frame g = make(0x322, 8, 4);
  ASSERT_EQ(own->send(std::span(&g, 1)).value(), 1u);  // looped back to itself

  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  ASSERT_EQ(receive_n(*own, got, meta, 1), 1u);
  EXPECT_EQ(got[0], g);
  EXPECT_EQ(receive_n(*own, got, meta, 1, 200), 0u);
}

TEST(SocketCan, FiltersDropOtherIds) {
  const std::array<Filter, 2> filters{Filter{0x100, 0x7F0}, Filter{0x7FF, 0x7FF}};
  Options opts;
  opts.filters = filters;
  auto rx = open_or_die(can_name(), opts);
  auto tx = open_or_die(can_name());
  ASSERT_TRUE(rx && tx);

  const std::array<Frame, 7> frames{make(0x100, 1, 0), make(0x200, 1, 1), make(0x105, 1, 2),
                                    make(0x7FE, 1, 3), make(0x7FF, 1, 4), make(0x110, 1, 5),
                                    make(0x10F, 1, 6)};
  ASSERT_EQ(tx->send(frames).value(), frames.size());
  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  ASSERT_EQ(receive_n(*rx, got, meta, 4), 4u);
  EXPECT_EQ(got[0].id, 0x100u);
  EXPECT_EQ(got[1].id, 0x105u);
  EXPECT_EQ(got[2].id, 0x7FFu);
  EXPECT_EQ(got[3].id, 0x10Fu);  // the last frame sent passed: everything before it was delivered or dropped
  EXPECT_EQ(receive_n(*rx, got, meta, 1, 100), 0u);

  // Replaced at configure time; an inverted filter passes everything but 0x200.
  const std::array<Filter, 1> inverted{Filter{0x200, 0x7FF, true}};
  ASSERT_TRUE(rx->set_filters(inverted).ok());
  ASSERT_EQ(tx->send(std::span(frames).first(3)).value(), 3u);
  ASSERT_EQ(receive_n(*rx, got, meta, 2), 2u);
  EXPECT_EQ(got[0].id, 0x100u);
  EXPECT_EQ(got[1].id, 0x105u);
}

TEST(SocketCan, InvalidFramesSendNothing) {
  auto tx = open_or_die(can_name());
  auto rx = open_or_die(can_name());
  ASSERT_TRUE(tx && rx);
  std::array<Frame, 2> bad{make(0x10, 2, 0), make(0x800, 2, 0)};
  EXPECT_EQ(tx->send(bad).error(), Errc::invalid_argument);
  bad[1] = make(0x11, 2, 0);
  bad[1].len = 9;
  EXPECT_EQ(tx->send(bad).error(), Errc::invalid_argument);
  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  EXPECT_EQ(receive_n(*rx, got, meta, 1, 100), 0u);
  // meta shorter than out is a caller error.
  std::array<Frame, 4> out{};
  std::array<RxMeta, 2> short_meta{};
  EXPECT_EQ(rx->receive(out, short_meta).error(), Errc::invalid_argument);
}

TEST(SocketCan, ErrorFramesAreDeliveredAndDecoded) {
  // vcan has no controller; inject an error frame as a driver would, through a raw socket of our own.
  auto rx = open_or_die(can_name());
  Options no_err;
  no_err.error_frames = false;
  auto deaf = open_or_die(can_name(), no_err);
  ASSERT_TRUE(rx && deaf);

  const int s = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  ASSERT_GE(s, 0);
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = rx->interface_index();
  ASSERT_EQ(::bind(s, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  can_frame k{};
  k.can_id = CAN_ERR_FLAG | CAN_ERR_CRTL | CAN_ERR_CNT;
  k.can_dlc = CAN_ERR_DLC;
  k.data[1] = CAN_ERR_CRTL_TX_PASSIVE;
  k.data[6] = 140;
  k.data[7] = 3;
  ASSERT_EQ(::write(s, &k, sizeof k), static_cast<ssize_t>(sizeof k));
  const Frame data = make(0x42, 2, 9);  // then a data frame, to know when everything arrived
  ASSERT_EQ(rx->send(std::span(&data, 1)).value(), 1u);
  ::close(s);

  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  ASSERT_EQ(receive_n(*rx, got, meta, 1), 1u);
  ASSERT_TRUE(meta[0].error_frame);
  EXPECT_EQ(got[0].id, CAN_ERR_CRTL | CAN_ERR_CNT);
  const auto e = lancio::socketcan::decode_error_frame(got[0]);
  EXPECT_TRUE(e.tx_passive);
  EXPECT_EQ(e.tx_error_count, 140);
  EXPECT_EQ(e.state, lancio::socketcan::ControllerState::error_passive);

  ASSERT_EQ(receive_n(*deaf, got, meta, 1), 1u);  // the data frame only
  EXPECT_FALSE(meta[0].error_frame);
  EXPECT_EQ(got[0], data);
}

TEST(SocketCan, SendsErrorFramesMarkedWithTheErrorFlag) {
  // The HIL sim injects bus-off this way: Frame::id = kErrorFrameFlag | CAN_ERR_* class bits.
  auto tx = open_or_die(can_name());
  auto rx = open_or_die(can_name());
  ASSERT_TRUE(tx && rx);
  Frame busoff;
  busoff.id = lancio::can::kErrorFrameFlag | CAN_ERR_BUSOFF;
  busoff.len = CAN_ERR_DLC;
  ASSERT_EQ(tx->send(std::span(&busoff, 1)).value(), 1u);
  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  ASSERT_EQ(receive_n(*rx, got, meta, 1), 1u);
  ASSERT_TRUE(meta[0].error_frame);
  EXPECT_EQ(got[0].id, static_cast<std::uint32_t>(CAN_ERR_BUSOFF));
  EXPECT_TRUE(lancio::socketcan::decode_error_frame(got[0]).bus_off);
  // An extended id without the error flag is still refused.
  Frame extended = make(0x12345, 1, 0);
  EXPECT_EQ(tx->send(std::span(&extended, 1)).error(), Errc::invalid_argument);
}

TEST(SocketCan, DownInterfaceAtOpen) {
  OwnInterface own;
  if (!own.ok()) GTEST_SKIP() << "cannot create a vcan interface here (not root?)";
  ASSERT_TRUE(own.down());
  auto r = SocketCanBus::open(own.name());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error(), Errc::interface_down);
  EXPECT_NE(SocketCanBus::last_open_error().find(own.name()), std::string_view::npos);
}

TEST(SocketCan, InterfaceGoesDownAndComesBack) {
  OwnInterface own;
  if (!own.ok()) GTEST_SKIP() << "cannot create a vcan interface here (not root?)";
  auto tx = open_or_die(own.name());
  auto rx = open_or_die(own.name());
  ASSERT_TRUE(tx && rx);
  const Frame f = make(0x123, 4, 1);
  std::vector<Frame> got;
  std::vector<RxMeta> meta;
  ASSERT_EQ(tx->send(std::span(&f, 1)).value(), 1u);
  ASSERT_EQ(receive_n(*rx, got, meta, 1), 1u);

  ASSERT_TRUE(own.down());
  auto s = tx->send(std::span(&f, 1));
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error(), Errc::interface_down);
  EXPECT_EQ(tx->last_errno(), ENETDOWN);
  // The receiver is told once (a pending socket error), then sees no frames; nothing crashes.
  std::array<Frame, 8> out{};
  std::array<RxMeta, 8> out_meta{};
  auto w = rx->wait_readable(50'000'000);
  if (!w.ok()) {
    EXPECT_EQ(w.error(), Errc::interface_down);
  }
  auto r = rx->receive(out, out_meta);
  if (!r.ok()) {
    EXPECT_EQ(r.error(), Errc::interface_down);
  } else {
    EXPECT_EQ(r.value(), 0u);
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(tx->send(std::span(&f, 1)).error(), Errc::interface_down);
    auto again = rx->receive(out, out_meta);
    EXPECT_TRUE(again.ok() ? again.value() == 0 : again.error() == Errc::interface_down);
  }

  ASSERT_TRUE(own.up());
  const Frame g = make(0x124, 8, 2);
  auto s2 = tx->send(std::span(&g, 1));
  ASSERT_TRUE(s2.ok()) << lancio::to_string(s2.error());
  EXPECT_EQ(s2.value(), 1u);
  ASSERT_EQ(receive_n(*rx, got, meta, 1), 1u);
  EXPECT_EQ(got[0], g);
}

TEST(SocketCan, WaitReadableTimesOut) {
  auto rx = open_or_die(can_name());
  ASSERT_TRUE(rx);
  const std::array<Filter, 1> nothing{Filter{0x5A5, 0x7FF}};  // nobody sends 0x5A5 here
  ASSERT_TRUE(rx->set_filters(nothing).ok());
  ASSERT_TRUE(rx->set_error_mask(0).ok());
  auto w = rx->wait_readable(20'000'000);
  ASSERT_TRUE(w.ok());
  EXPECT_FALSE(w.value());
  auto now = rx->wait_readable(0);
  ASSERT_TRUE(now.ok());
  EXPECT_FALSE(now.value());
}

}  // namespace
