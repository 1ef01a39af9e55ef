// The CAN recorder: a listen-only SocketCAN socket and a thread that writes what it receives as candump -l
// lines.
#include <fmt/format.h>

#include <array>
#include <cerrno>
#include <cstring>
#include <variant>

#include "internal.hpp"
#include "lancio/common/candump_log.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/socketcan/socketcan_bus.hpp"

namespace lancio::experiment::detail {

namespace {

// What the measurements need, and nothing else (the bus carries ~40 frames per tick; these are ~8).
std::vector<socketcan::Filter> filters() {
  std::vector<socketcan::Filter> f = {
      {can::kTickId, 0x7FF, false},
      {can::kTruthId, 0x7FF, false},
      {can::kBallId, 0x7FF, false},
      {can::make_id(can::MsgClass::periodic_analog, can::kTrackerAddress, can::kPalmType), 0x7FF, false}};
  // lancio-rt's polling commands to the boards of the hand joints (joint 7 = board 4 axis 1, 8..15 =
  // boards 5..8): the hand-open POSITION_MOVEs are among them (the analysis picks them out by command and
  // axis).
  for (std::uint8_t b = can::board_of_joint(robot::kHandFirstJoint); b <= can::kLastBoard; ++b)
    f.push_back({can::make_id(can::MsgClass::polling_motor, can::kHostAddress, b), 0x7FF, false});
  return f;
}

socketcan::Options listen_options(const std::vector<socketcan::Filter>& f) {
  socketcan::Options o;
  o.filters = f;
  o.error_frames = false;
  o.loopback = true;
  o.receive_buffer_bytes = 4 << 20;  // the loop does not wait for us: a deep queue rides out a slow moment
  return o;
}

}  // namespace

std::string CanRecorder::probe(const std::string& iface) {
  const auto f = filters();
  auto opened = socketcan::SocketCanBus::open(iface, listen_options(f));
  if (!opened) return std::string(socketcan::SocketCanBus::last_open_error());
  return "";
}

CanRecorder::CanRecorder(const std::string& iface, const std::string& log_path) : iface_(iface) {
  const auto f = filters();
  auto opened = socketcan::SocketCanBus::open(iface, listen_options(f));
  if (!opened) throw StackError(std::string(socketcan::SocketCanBus::last_open_error()));
  bus_ = std::move(opened.value());
  file_ = std::fopen(log_path.c_str(), "w");
  if (!file_)
    throw std::runtime_error(fmt::format("{}: cannot open for writing: {}", log_path, std::strerror(errno)));
  thread_ = std::thread([this] { loop(); });
}

CanRecorder::~CanRecorder() {
  stop();
}

void CanRecorder::stop() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
  if (file_) std::fclose(file_);
  file_ = nullptr;
  bus_.reset();
}

std::string CanRecorder::error() const {
  std::lock_guard<std::mutex> lock(error_mutex_);
  return error_;
}

bool CanRecorder::wait_for_tick(std::uint64_t tick, std::chrono::milliseconds timeout) const {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (last_tick_.load() < tick) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

void CanRecorder::loop() {
  std::array<can::Frame, socketcan::kMaxBatch> frames;
  std::array<can::RxMeta, socketcan::kMaxBatch> meta;
  char line[can::kCandumpLineMax];
  for (;;) {
    const bool stopping = stop_.load();
    if (!stopping) (void)bus_->wait_readable(20'000'000);
    const auto got = bus_->receive(frames, meta);
    if (!got.ok()) {
      std::lock_guard<std::mutex> lock(error_mutex_);
      if (error_.empty()) error_ = fmt::format("receiving on {}: {}", iface_, to_string(got.error()));
      if (stopping) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));  // interface down: do not spin
      continue;
    }
    const std::size_t n = got.value();
    for (std::size_t i = 0; i < n; ++i) {
      const auto len =
          can::format_candump_line(line, meta[i].timestamp_ns, iface_, frames[i], meta[i].error_frame);
      if (len) std::fwrite(line, 1, len.value(), file_);
      if (frames[i].id == can::kTickId) {
        const auto msg = can::decode(frames[i]);
        if (msg)
          if (const auto* t = std::get_if<can::TickFrame>(&msg.value()); t && t->tick > last_tick_.load())
            last_tick_.store(t->tick);
      }
    }
    frames_.fetch_add(n);
    dropped_.store(bus_->rx_dropped());
    if (stopping && n == 0) break;  // drained
  }
  std::fflush(file_);
}

}  // namespace lancio::experiment::detail
