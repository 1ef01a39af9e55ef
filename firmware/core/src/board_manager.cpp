#include "lancio/rt/board_manager.hpp"

#include <chrono>
#include <cstdio>
#include <cstring>
#include <variant>

namespace lancio::rt {

namespace {
const char* type_name(can::BoardType t) {
  switch (t) {
    case can::BoardType::bll: return "BLL";
    case can::BoardType::dc4: return "4DC";
    case can::BoardType::foc2: return "2FOC";
  }
  return "?";
}

// Appends printf-style text to a NUL-terminated buffer, truncating.
template <typename... Args>
void append(std::span<char> out, const char* fmt, Args... args) {
  if (out.empty()) return;
  const std::size_t used = std::strlen(out.data());
  if (used + 1 >= out.size()) return;
  std::snprintf(out.data() + used, out.size() - used, fmt, args...);
}
}  // namespace

Status BoardManager::discover(can::Bus& bus, std::span<char> why, CanLogRing* log) {
  if (!why.empty()) why[0] = '\0';
  for (auto& b : boards_) b.discovered = false;
  for (int attempt = 0; attempt < config_.discovery_tries; ++attempt) {
    std::array<can::Frame, can::kBoards> requests{};
    std::size_t n = 0;
    for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b)
      if (!boards_[b - 1].discovered) requests[n++] = can::encode(can::BoardInfoRequest{b});
    if (n == 0) break;
    const auto sent = bus.send(std::span<const can::Frame>(requests.data(), n));
    if (log)
      for (std::size_t i = 0; i < n; ++i) (void)log->push({realtime_now_ns(), requests[i], true, false});
    if (!sent.ok()) {
      append(why, "could not send the board-info requests: %s", std::string_view(to_string(sent.error())).data());
      return sent.error();
    }
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(config_.discovery_timeout_ms);
    for (;;) {
      bool all = true;
      for (const auto& b : boards_) all = all && b.discovered;
      if (all) break;
      const auto left = std::chrono::duration_cast<std::chrono::nanoseconds>(deadline - std::chrono::steady_clock::now()).count();
      if (left <= 0) break;
      const auto readable = bus.wait_readable(left);
      if (!readable.ok()) {
        append(why, "waiting for board-info replies: %s", std::string_view(to_string(readable.error())).data());
        return readable.error();
      }
      if (readable.value()) drain(bus, log);
    }
  }
  bool ok = true;
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    const BoardState& s = boards_[b - 1];
    const int j0 = can::joint_of(b, 0);
    if (!s.discovered) {
      append(why, "%sboard %u (%s, joints %d-%d) did not answer the bootloader board-info request (%d x %d ms)",
             ok ? "" : "; ", b, type_name(can::expected_board_type(b)), j0, j0 + 1, config_.discovery_tries,
             config_.discovery_timeout_ms);
      ok = false;
    } else if (config_.check_board_types && s.info.type != can::expected_board_type(b)) {
      append(why, "%sboard %u answered as %s (type %u), expected %s (type %u)", ok ? "" : "; ", b, type_name(s.info.type),
             static_cast<unsigned>(s.info.type), type_name(can::expected_board_type(b)),
             static_cast<unsigned>(can::expected_board_type(b)));
      ok = false;
    }
  }
  return ok ? Status{} : Status{Errc::bad_address};
}

void BoardManager::append_configuration(TxBuffer& tx) const {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const can::Axis a{can::board_of_joint(j), can::axis_of_joint(j)};
    tx.push(can::SetMinPosition{a, can::degrees_to_ticks(config_.soft_min_deg[j])});
    tx.push(can::SetMaxPosition{a, can::degrees_to_ticks(config_.soft_max_deg[j])});
    tx.push(can::SetMaxVelocity{a, static_cast<std::int16_t>(config_.max_velocity_deg_s[j] + 0.5)});
    tx.push(can::SetVelTimeout{a, config_.velocity_timeout_ms});
  }
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b)
    tx.push(can::SetBcastPolicy{{b, 0}, config_.bcast_mask});
  for (int j = 0; j < can::kAllJoints; ++j)
    tx.push(can::SetControlMode{{can::board_of_joint(j), can::axis_of_joint(j)}, can::ControlMode::position});
}

void BoardManager::refresh_seen(std::uint64_t tick) {
  for (auto& b : boards_) b.last_position_tick = tick;
  last_palm_tick_ = tick;
}

void BoardManager::drain(can::Bus& bus, CanLogRing* log) {
  for (int batch = 0; batch < 64; ++batch) {  // bounded: at most 4096 frames per call
    const auto got = bus.receive(std::span<can::Frame>(rx_), std::span<can::RxMeta>(rx_meta_));
    if (!got.ok()) {
      if (got.error() != Errc::would_block && events_.receive_error == Errc::ok) events_.receive_error = got.error();
      return;
    }
    const std::size_t n = got.value();
    for (std::size_t i = 0; i < n; ++i) {
      ingest(rx_[i], rx_meta_[i]);
      if (log) {
        const std::int64_t ts = rx_meta_[i].timestamp_ns != 0 ? rx_meta_[i].timestamp_ns : realtime_now_ns();
        (void)log->push({ts, rx_[i], false, rx_meta_[i].error_frame});
      }
    }
    if (n < rx_.size()) return;
  }
}

void BoardManager::ingest(const can::Frame& frame, const can::RxMeta& meta) {
  ++frames_received_;
  if (meta.error_frame) {
    events_.error_classes |= frame.id;
    events_.error_ctrl |= frame.data[1];
    ++events_.error_frames;
    return;
  }
  const auto decoded = can::decode(frame);
  if (!decoded.ok()) {
    ++events_.undecodable;
    return;
  }
  const can::Message& m = decoded.value();
  if (const auto* p = std::get_if<can::PositionFrame>(&m)) {
    BoardState& b = boards_[p->board - 1];
    b.position_seen = true;
    b.last_position_tick = stamp_tick_;
    for (std::uint8_t a = 0; a < 2; ++a) {
      JointState& js = joints_[can::joint_of(p->board, a)];
      js.position_known = true;
      js.position_ticks = p->position[a];
      js.position_deg = can::ticks_to_degrees(p->position[a]);
    }
  } else if (const auto* s = std::get_if<can::StatusFrame>(&m)) {
    BoardState& b = boards_[s->board - 1];
    b.status_seen = true;
    b.can_status = s->can_status;
    for (std::uint8_t a = 0; a < 2; ++a) {
      JointState& js = joints_[can::joint_of(s->board, a)];
      js.status_known = true;
      js.mode = s->axis[a].mode;
      js.fault = s->axis[a].fault;
    }
  } else if (const auto* v = std::get_if<can::VelocityFrame>(&m)) {
    for (std::uint8_t a = 0; a < 2; ++a)
      joints_[can::joint_of(v->board, a)].velocity_deg_s =
          can::velocity_feedback_from_raw(v->velocity[a]) / can::kTicksPerDegree;
  } else if (const auto* t = std::get_if<can::TorqueFrame>(&m)) {
    for (std::uint8_t a = 0; a < 2; ++a) joints_[can::joint_of(t->board, a)].torque_raw = t->torque[a];
  } else if (const auto* palm = std::get_if<can::PalmFrame>(&m)) {
    palm_ = {can::palm_metres(palm->x), can::palm_metres(palm->y), can::palm_metres(palm->z)};
    palm_valid_ = true;
    last_palm_tick_ = stamp_tick_;
  } else if (const auto* ball = std::get_if<can::BallFrame>(&m)) {
    ball_ = {can::palm_metres(ball->x), can::palm_metres(ball->y), can::palm_metres(ball->z)};
    ball_state_ = ball->state;
    ball_known_ = true;
  } else if (const auto* done = std::get_if<can::TickDoneFrame>(&m)) {
    tick_done_valid_ = true;
    last_tick_done_ = done->tick;
  } else if (const auto* info = std::get_if<can::BoardInfoReply>(&m)) {
    BoardState& b = boards_[info->board - 1];
    b.discovered = true;
    b.info = *info;
  }
  // Everything else (our own commands looped back, replies we did not ask for, TRUTH) is ignored.
}

}  // namespace lancio::rt
