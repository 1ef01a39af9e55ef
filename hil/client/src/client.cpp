#include "lancio/hil/client.hpp"

#include "lancio/socketcan/socketcan_bus.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <string>
#include <thread>
#include <type_traits>
#include <variant>

namespace lancio::hil {
namespace {

using Clock = std::chrono::steady_clock;

std::string hex_id(std::uint32_t id) {
  static const char* digits = "0123456789abcdef";
  std::string s = "0x000";
  s[2] = digits[(id >> 8) & 0xF];
  s[3] = digits[(id >> 4) & 0xF];
  s[4] = digits[id & 0xF];
  return s;
}

can::Axis axis_for(int joint) {
  if (joint < 0 || joint >= can::kAllJoints)
    throw HilError("joint " + std::to_string(joint) + " is not 0..15");
  return can::Axis{can::board_of_joint(joint), can::axis_of_joint(joint)};
}

Vec3 metres(std::int16_t x, std::int16_t y, std::int16_t z) {
  return Vec3{can::palm_metres(x), can::palm_metres(y), can::palm_metres(z)};
}

}  // namespace

double distance(const Vec3& a, const Vec3& b) {
  return std::sqrt((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y) + (a.z - b.z) * (a.z - b.z));
}

std::string default_can_interface() {
  const char* env = std::getenv("LANCIO_CAN");
  return env != nullptr && *env != '\0' ? std::string(env) : std::string("vcan0");
}

std::unique_ptr<can::Bus> open_socketcan(const std::string& iface) {
  auto opened = socketcan::SocketCanBus::open(iface);
  if (!opened.ok()) {
    throw HilError("cannot open CAN interface " + iface + ": " +
                   std::string(socketcan::SocketCanBus::last_open_error()) +
                   " (run it through hil/with-vcan)");
  }
  return std::move(opened.value());
}

// What receive_until waits for.
struct Master::Expect {
  enum class Kind { nothing, board_info, ping, control_mode, encoder, tick_done } kind = Kind::nothing;
  std::uint8_t board = 0;
  std::uint8_t axis = 0;
  std::uint32_t tick = 0;
};

Master::Master(can::Bus& bus) : bus_(bus) {
  pending_.reserve(64);
}

Master::~Master() {
  try {
    flush();
  } catch (...) {
  }
}

void Master::send(const can::Frame& frame) {
  pending_.push_back(frame);
}

void Master::flush() {
  std::size_t done = 0;
  auto deadline = Clock::now() + std::chrono::seconds(1);
  while (done < pending_.size()) {
    auto sent = bus_.send(std::span<const can::Frame>(pending_).subspan(done));
    if (sent.ok() && sent.value() > 0) {
      done += sent.value();
      deadline = Clock::now() + std::chrono::seconds(1);
      continue;
    }
    const std::uint32_t id = pending_[done].id;
    if (!sent.ok() && sent.error() != Errc::would_block) {
      pending_.clear();
      throw HilError("sending frame " + hex_id(id) + " failed: " + std::string(to_string(sent.error())));
    }
    if (Clock::now() > deadline) {
      pending_.clear();
      throw HilError("sending frame " + hex_id(id) + ": bus queue full for 1 s");
    }
    std::this_thread::sleep_for(std::chrono::microseconds(100));
  }
  pending_.clear();
}

void Master::send(const can::Message& msg) {
  send(can::encode(msg));
}

void Master::apply(const can::Frame& frame, const Expect* expect, bool& matched) {
  ++state_.frames;
  auto decoded = can::decode(frame);
  if (!decoded.ok()) {
    ++state_.undecodable;
    ++undecodable_total_;
    return;
  }
  const Expect none{};
  const Expect& want = expect != nullptr ? *expect : none;
  using K = Expect::Kind;
  std::visit(
      [&](const auto& m) {
        using T = std::decay_t<decltype(m)>;
        if constexpr (std::is_same_v<T, can::PositionFrame>) {
          ++state_.position_frames;
          for (int a = 0; a < 2; ++a)
            state_.joints[can::joint_of(m.board, static_cast<std::uint8_t>(a))].position_deg =
                can::ticks_to_degrees(m.position[a]);
        } else if constexpr (std::is_same_v<T, can::VelocityFrame>) {
          ++state_.velocity_frames;
          for (int a = 0; a < 2; ++a)
            state_.joints[can::joint_of(m.board, static_cast<std::uint8_t>(a))].velocity_deg_s =
                m.velocity[a] * can::kVelocityFeedbackScale / can::kTicksPerDegree;
        } else if constexpr (std::is_same_v<T, can::TorqueFrame>) {
          ++state_.torque_frames;
          for (int a = 0; a < 2; ++a) {
            const int j = can::joint_of(m.board, static_cast<std::uint8_t>(a));
            if (j < 8) state_.joints[j].torque_nm = can::torque_from_raw(j, m.torque[a]);
          }
        } else if constexpr (std::is_same_v<T, can::StatusFrame>) {
          ++state_.status_frames;
          for (int a = 0; a < 2; ++a) {
            auto& js = state_.joints[can::joint_of(m.board, static_cast<std::uint8_t>(a))];
            js.mode = m.axis[a].mode;
            js.fault = m.axis[a].fault;
          }
        } else if constexpr (std::is_same_v<T, can::PalmFrame>) {
          ++state_.palm_frames;
          state_.palm = metres(m.x, m.y, m.z);
          state_.palm_seq = m.seq;
        } else if constexpr (std::is_same_v<T, can::TruthFrame>) {
          ++state_.truth_frames;
          state_.truth = metres(m.x, m.y, m.z);
        } else if constexpr (std::is_same_v<T, can::BallFrame>) {
          ++state_.ball_frames;
          state_.ball = metres(m.x, m.y, m.z);
          state_.ball_state = m.state;
        } else if constexpr (std::is_same_v<T, can::TickDoneFrame>) {
          if (want.kind == K::tick_done && m.tick == want.tick) matched = true;
        } else if constexpr (std::is_same_v<T, can::BoardInfoReply>) {
          if (m.board >= can::kFirstBoard && m.board <= can::kLastBoard)
            boards_[m.board] = BoardInfo{m.board, m.type, m.fw_major, m.fw_minor, m.build};
          if (want.kind == K::board_info && m.board == want.board) matched = true;
        } else if constexpr (std::is_same_v<T, can::PingReply>) {
          if (want.kind == K::ping && m.board == want.board) matched = true;
        } else if constexpr (std::is_same_v<T, can::ControlModeReply>) {
          if (want.kind == K::control_mode && m.from.board == want.board && m.from.axis == want.axis) {
            last_mode_reply_ = m.mode;
            matched = true;
          }
        } else if constexpr (std::is_same_v<T, can::EncoderPositionReply>) {
          if (want.kind == K::encoder && m.from.board == want.board && m.from.axis == want.axis) {
            last_encoder_reply_ = std::make_pair(can::ticks_to_degrees(m.position), m.speed);
            matched = true;
          }
        }
        // Anything else (commands from another master, TICKs) is counted in `frames` and otherwise ignored.
      },
      decoded.value());
}

bool Master::receive_until(const Clock::time_point& deadline, const Expect& expect) {
  std::array<can::Frame, 64> frames{};
  for (;;) {
    auto got = bus_.receive(frames, {});
    if (!got.ok() && got.error() != Errc::would_block) {
      throw HilError("receiving from the bus failed: " + std::string(to_string(got.error())));
    }
    const std::size_t n = got.ok() ? got.value() : 0;
    bool matched = false;
    for (std::size_t i = 0; i < n; ++i) apply(frames[i], &expect, matched);
    if (matched) return true;
    if (n > 0) continue;
    const auto now = Clock::now();
    if (now >= deadline) return false;
    const auto left = std::chrono::duration_cast<std::chrono::nanoseconds>(deadline - now).count();
    auto readable = bus_.wait_readable(left);
    if (!readable.ok() && readable.error() != Errc::would_block && readable.error() != Errc::timeout) {
      throw HilError("waiting on the bus failed: " + std::string(to_string(readable.error())));
    }
  }
}

int Master::drain(Ms quiet_for) {
  const int before = state_.frames;
  Expect nothing{};
  // receive_until returns false at its deadline; keep going while frames keep arriving.
  for (;;) {
    const int seen = state_.frames;
    (void)receive_until(Clock::now() + quiet_for, nothing);
    if (state_.frames == seen) break;
  }
  return state_.frames - before;
}

std::optional<BoardInfo> Master::board_info(std::uint8_t board, Ms timeout) {
  send(can::BoardInfoRequest{board});
  flush();
  Expect e;
  e.kind = Expect::Kind::board_info;
  e.board = board;
  if (!receive_until(Clock::now() + timeout, e)) return std::nullopt;
  return boards_[board];
}

std::vector<BoardInfo> Master::discover(Ms timeout_per_board) {
  std::vector<BoardInfo> found;
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    if (auto info = board_info(b, timeout_per_board)) found.push_back(*info);
  }
  return found;
}

bool Master::ping(std::uint8_t board, Ms timeout) {
  send(can::PingRequest{board});
  flush();
  Expect e;
  e.kind = Expect::Kind::ping;
  e.board = board;
  return receive_until(Clock::now() + timeout, e);
}

std::optional<can::ControlMode> Master::get_control_mode(int joint, Ms timeout) {
  const auto to = axis_for(joint);
  last_mode_reply_.reset();
  send(can::GetControlMode{to});
  flush();
  Expect e;
  e.kind = Expect::Kind::control_mode;
  e.board = to.board;
  e.axis = to.axis;
  if (!receive_until(Clock::now() + timeout, e)) return std::nullopt;
  return last_mode_reply_;
}

std::optional<std::pair<double, std::int16_t>> Master::get_encoder_position(int joint, Ms timeout) {
  const auto to = axis_for(joint);
  last_encoder_reply_.reset();
  send(can::GetEncoderPosition{to});
  flush();
  Expect e;
  e.kind = Expect::Kind::encoder;
  e.board = to.board;
  e.axis = to.axis;
  if (!receive_until(Clock::now() + timeout, e)) return std::nullopt;
  return last_encoder_reply_;
}

void Master::set_mode(int joint, can::ControlMode mode) {
  send(can::SetControlMode{axis_for(joint), mode});
}

void Master::velocity_move(int joint, double deg_per_s, double acc_deg_per_s2) {
  send(can::VelocityMove{axis_for(joint), can::velocity_move_raw(deg_per_s * can::kTicksPerDegree),
                         can::acceleration_move_raw(acc_deg_per_s2 * can::kTicksPerDegree)});
}

void Master::position_move(int joint, double deg, double speed_deg_per_s) {
  const double tenths = std::clamp(std::round(speed_deg_per_s * 10.0), 0.0, 32767.0);
  send(can::PositionMove{axis_for(joint), can::degrees_to_ticks(deg), static_cast<std::int16_t>(tenths)});
}

void Master::torque(int joint, double newton_metres) {
  if (joint < 0 || joint > 7) throw HilError("torque: joint " + std::to_string(joint) + " is not 0..7");
  send(can::SetDesiredTorque{axis_for(joint), can::torque_raw(joint, newton_metres)});
}

void Master::stop_trajectory(int joint) {
  send(can::StopTrajectory{axis_for(joint)});
}

void Master::set_vel_timeout(int joint, std::int16_t ms) {
  send(can::SetVelTimeout{axis_for(joint), ms});
}

void Master::set_bcast_policy(std::uint8_t board, std::uint32_t mask) {
  send(can::SetBcastPolicy{can::Axis{board, 0}, mask});
}

const TickState& Master::tick(Ms timeout) {
  const std::uint32_t n = next_tick_;
  state_.frames = state_.position_frames = state_.velocity_frames = state_.torque_frames = 0;
  state_.status_frames = state_.palm_frames = state_.truth_frames = state_.ball_frames = 0;
  state_.undecodable = 0;
  send(can::TickFrame{n, kDtUs});
  flush();
  Expect e;
  e.kind = Expect::Kind::tick_done;
  e.tick = n;
  if (!receive_until(Clock::now() + timeout, e)) {
    throw HilError("no TICK_DONE (0x6f2) for tick " + std::to_string(n) + " within " +
                   std::to_string(timeout.count()) + " ms; received " + std::to_string(state_.frames) +
                   " other frames meanwhile (is lancio-sim running with --mode lockstep on this interface?)");
  }
  state_.tick = n;
  ++next_tick_;
  state_.time_s = static_cast<double>(next_tick_) * kDtUs * 1e-6;
  return state_;
}

std::vector<TickState> Master::run(int n, Ms timeout) {
  std::vector<TickState> out;
  out.reserve(static_cast<std::size_t>(std::max(n, 0)));
  for (int i = 0; i < n; ++i) out.push_back(tick(timeout));
  return out;
}

}  // namespace lancio::hil
