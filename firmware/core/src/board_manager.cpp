#include "lancio/rt/board_manager.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <variant>

namespace lancio::rt {

namespace {
const char* type_name(can::BoardType t) {
  switch (t) {
    case can::BoardType::bll:
      return "BLL";
    case can::BoardType::dc4:
      return "4DC";
    case can::BoardType::foc2:
      return "2FOC";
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

bool is_master_frame(const can::Frame& f) {
  if (f.id > 0x7FF) return false;
  if (f.id == can::kTickId || f.id == can::kSimResetId) return true;
  const can::MsgClass c = can::id_class(f.id);
  const bool request_class = c == can::MsgClass::polling_motor || c == can::MsgClass::polling_analog ||
                             c == can::MsgClass::bootloader;
  return request_class && can::id_src(f.id) == can::kHostAddress;
}

void describe_master_frame(const can::Frame& f, std::span<char> out) {
  if (out.empty()) return;
  out[0] = '\0';
  const unsigned id = f.id, board = can::id_low(f.id);
  switch (f.id == can::kTickId || f.id == can::kSimResetId ? can::MsgClass::hil : can::id_class(f.id)) {
    case can::MsgClass::hil:
      std::snprintf(out.data(), out.size(), "%s (0x%03x)", f.id == can::kTickId ? "TICK" : "SIM_RESET", id);
      return;
    case can::MsgClass::polling_motor:
      if (f.len > 0)
        std::snprintf(out.data(), out.size(), "command %u to board %u (0x%03x)", f.data[0] & 0x7Fu, board,
                      id);
      else
        std::snprintf(out.data(), out.size(), "empty command to board %u (0x%03x)", board, id);
      return;
    case can::MsgClass::bootloader:
      std::snprintf(out.data(), out.size(), "bootloader request to board %u (0x%03x)", board, id);
      return;
    default:
      std::snprintf(out.data(), out.size(), "host request 0x%03x", id);
      return;
  }
}

Status BoardManager::discover(can::Bus& bus, std::span<char> why, CanLogRing* log) {
  if (!why.empty()) why[0] = '\0';
  discovery_foreign_ = false;
  for (auto& b : boards_) b.discovered = false;
  const std::uint64_t foreign_before = counts_.foreign_frames;
  // Another master's frames: whoever drives these boards now sends commands or TICKs. Before ours go out.
  if (clocks_.monotonic_ns == nullptr) {
    append(why, "internal: discovery needs the caller's monotonic clock (BoardManager::set_clocks)");
    return Errc::invalid_argument;
  }
  if (config_.foreign_master_listen_ms > 0) {
    const std::int64_t until =
        clocks_.monotonic_ns() + static_cast<std::int64_t>(config_.foreign_master_listen_ms) * 1000000;
    for (;;) {
      const std::int64_t left = left_until(until);
      if (left <= 0 || counts_.foreign_frames > foreign_before) break;
      const auto readable = bus.wait_readable(left);
      if (!readable.ok()) {
        append(why, "listening for another bus master: %s",
               std::string_view(to_string(readable.error())).data());
        return readable.error();
      }
      if (readable.value()) drain(bus, log);
    }
  }
  auto foreign = [&](const char* when) {
    char what[64];
    describe_master_frame(events_.foreign_frame, what);
    append(why,
           "another bus master is driving this bus: received %s%s %s; lancio-rt must be the only master "
           "(address 0): "
           "stop the other one first",
           what, counts_.foreign_frames - foreign_before > 1 ? " and more master frames" : "", when);
    discovery_foreign_ = true;
    return Status{Errc::bus_error};
  };
  if (counts_.foreign_frames > foreign_before) {
    char when[48];
    std::snprintf(when, sizeof when, "in %d ms of listening before discovery",
                  config_.foreign_master_listen_ms);
    return foreign(when);
  }
  // A board counts once it answered with its expected type; one that answered otherwise is asked again (a
  // corrupted reply must not stop the start; a board of the wrong type answers the same every time).
  auto answered = [&](std::uint8_t b) {
    const BoardState& s = boards_[b - 1];
    return s.discovered && (!config_.check_board_types || s.info.type == can::expected_board_type(b));
  };
  for (int attempt = 0; attempt < config_.discovery_tries; ++attempt) {
    std::array<can::Frame, can::kBoards> requests{};
    std::size_t n = 0;
    for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b)
      if (!answered(b)) requests[n++] = can::encode(can::BoardInfoRequest{b});
    if (n == 0) break;
    const auto sent = bus.send(std::span<const can::Frame>(requests.data(), n));
    if (log)
      for (std::size_t i = 0; i < n; ++i) (void)log->push({clocks_.wall_ns(), requests[i], true, false});
    if (!sent.ok()) {
      append(why, "could not send the board-info requests: %s",
             std::string_view(to_string(sent.error())).data());
      return sent.error();
    }
    const std::int64_t deadline =
        clocks_.monotonic_ns() + static_cast<std::int64_t>(config_.discovery_timeout_ms) * 1000000;
    for (;;) {
      bool all = true;
      for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) all = all && answered(b);
      if (all) break;
      const std::int64_t left = left_until(deadline);
      if (left <= 0) break;
      const auto readable = bus.wait_readable(left);
      if (!readable.ok()) {
        append(why, "waiting for board-info replies: %s",
               std::string_view(to_string(readable.error())).data());
        return readable.error();
      }
      if (readable.value()) drain(bus, log);
    }
  }
  if (counts_.foreign_frames > foreign_before) return foreign("during discovery");
  bool ok = true;
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    const BoardState& s = boards_[b - 1];
    const int j0 = can::joint_of(b, 0);
    if (!s.discovered) {
      append(why,
             "%sboard %u (%s, joints %d-%d) did not answer the bootloader board-info request (%d x %d ms)",
             ok ? "" : "; ", b, type_name(can::expected_board_type(b)), j0, j0 + 1, config_.discovery_tries,
             config_.discovery_timeout_ms);
      ok = false;
    } else if (!answered(b)) {
      append(why, "%sboard %u answered as %s (type %u), expected %s (type %u)", ok ? "" : "; ", b,
             type_name(s.info.type), static_cast<unsigned>(s.info.type),
             type_name(can::expected_board_type(b)), static_cast<unsigned>(can::expected_board_type(b)));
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

void BoardManager::relearn_readings() {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    joints_[j].position_known = false;
    joints_[j].implausible_streak = 0;
    candidate_valid_[j] = false;
  }
  palm_valid_ = palm_candidate_valid_ = false;
  palm_streak_ = 0;
  for (auto& b : boards_) b.status_streak = 0;
}

bool BoardManager::reported_bus_off(std::uint8_t board) const {
  constexpr std::uint8_t kBoardCanBusOff = 0x04;  // STATUS can_status
  return status_raw_valid_[board - 1] && (status_raw_[board - 1].can_status & kBoardCanBusOff) != 0;
}

void BoardManager::drain(can::Bus& bus, CanLogRing* log) {
  for (int batch = 0; batch < 64; ++batch) {  // bounded: at most 4096 frames per call
    const auto got = bus.receive(std::span<can::Frame>(rx_), std::span<can::RxMeta>(rx_meta_));
    if (!got.ok()) {
      if (got.error() != Errc::would_block && events_.receive_error == Errc::ok)
        events_.receive_error = got.error();
      return;
    }
    const std::size_t n = got.value();
    for (std::size_t i = 0; i < n; ++i) {
      ingest(rx_[i], rx_meta_[i]);
      if (log) {
        const std::int64_t ts = rx_meta_[i].timestamp_ns != 0 ? rx_meta_[i].timestamp_ns : clocks_.wall_ns();
        (void)log->push({ts, rx_[i], false, rx_meta_[i].error_frame});
      }
    }
    if (n < rx_.size()) return;
  }
}

double BoardManager::seconds_between(std::uint64_t earlier_tick) const {
  const std::uint64_t ticks = stamp_tick_ > earlier_tick ? stamp_tick_ - earlier_tick : 1;
  return static_cast<double>(ticks) * config_.dt_us * 1e-6;
}

void BoardManager::ingest_position(const can::PositionFrame& p) {
  BoardState& b = boards_[p.board - 1];
  // The board is not silent, whatever its readings are worth.
  b.position_seen = true;
  b.last_position_tick = stamp_tick_;
  for (std::uint8_t a = 0; a < 2; ++a) {
    const int j = can::joint_of(p.board, a);
    JointState& js = joints_[j];
    const double deg = can::ticks_to_degrees(p.position[a]);
    auto take = [&] {
      js.position_known = true;
      js.position_ticks = p.position[a];
      js.position_deg = deg;
      js.position_tick = stamp_tick_;
      js.implausible_streak = 0;
    };
    if (j >= robot::kArmJoints) {  // hand joints: kinematic, not supervised
      take();
      continue;
    }
    const bool have_ref = js.position_known || candidate_valid_[j];
    const double ref = js.position_known ? js.position_deg : candidate_deg_[j];
    const std::uint64_t ref_tick = js.position_known ? js.position_tick : candidate_tick_[j];
    const double allowed =
        config_.reading_speed_factor * config_.max_velocity_deg_s[j] * seconds_between(ref_tick) +
        config_.reading_slack_deg;
    if (have_ref && std::fabs(deg - ref) <= allowed) {
      take();
      candidate_valid_[j] = false;
      continue;
    }
    if (have_ref) {
      ++js.implausible_streak;
      js.implausible_deg = deg;
      ++counts_.implausible_joint;
    }
    // Dropped. Until a first reading is confirmed, the newest one is the candidate.
    if (!js.position_known) {
      candidate_valid_[j] = true;
      candidate_deg_[j] = deg;
      candidate_tick_[j] = stamp_tick_;
    }
  }
}

void BoardManager::ingest_status(const can::StatusFrame& s) {
  const std::size_t i = s.board - 1;
  BoardState& b = boards_[i];
  auto same = [](const can::StatusFrame& x, const can::StatusFrame& y) {
    return x.axis[0] == y.axis[0] && x.axis[1] == y.axis[1] && x.can_status == y.can_status;
  };
  const bool agrees_with_last = status_raw_valid_[i] && same(s, status_raw_[i]);
  const bool last_was_change =
      status_raw_valid_[i] && !(b.status_seen && same(status_raw_[i], status_confirmed_[i]));
  if (last_was_change && !agrees_with_last) {  // the board did not confirm what its last STATUS said
    ++b.status_streak;
    ++counts_.unconfirmed_status;
  }
  if (agrees_with_last) {
    b.status_seen = true;
    b.can_status = s.can_status;
    b.status_streak = 0;
    status_confirmed_[i] = s;
    for (std::uint8_t a = 0; a < 2; ++a) {
      JointState& js = joints_[can::joint_of(s.board, a)];
      js.status_known = true;
      js.status_tick = stamp_tick_;
      js.mode = s.axis[a].mode;
      js.fault = s.axis[a].fault;
    }
  } else if (b.status_seen && same(s, status_confirmed_[i])) {
    b.status_streak = 0;
  }
  status_raw_[i] = s;
  status_raw_valid_[i] = true;
}

void BoardManager::ingest_palm(const can::PalmFrame& f) {
  const std::array<double, 3> p{can::palm_metres(f.x), can::palm_metres(f.y), can::palm_metres(f.z)};
  const bool have_ref = palm_valid_ || palm_candidate_valid_;
  const std::array<double, 3>& ref = palm_valid_ ? palm_ : palm_candidate_;
  const std::uint64_t ref_tick = palm_valid_ ? palm_tick_ : palm_candidate_tick_;
  const double d = std::sqrt((p[0] - ref[0]) * (p[0] - ref[0]) + (p[1] - ref[1]) * (p[1] - ref[1]) +
                             (p[2] - ref[2]) * (p[2] - ref[2]));
  if (have_ref && d <= config_.palm_max_speed_m_s * seconds_between(ref_tick) + config_.palm_slack_m) {
    palm_ = p;
    palm_valid_ = true;
    last_palm_tick_ = palm_tick_ = stamp_tick_;
    palm_candidate_valid_ = false;
    palm_streak_ = 0;
    return;
  }
  if (have_ref) {
    ++palm_streak_;
    palm_implausible_ = p;
    ++counts_.implausible_palm;
  }
  if (!palm_valid_) {
    palm_candidate_valid_ = true;
    palm_candidate_ = p;
    palm_candidate_tick_ = stamp_tick_;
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
  if (is_master_frame(frame)) {  // never ours: this socket does not receive its own frames
    if (events_.foreign_frames == 0) events_.foreign_frame = frame;
    ++events_.foreign_frames;
    ++counts_.foreign_frames;
    return;
  }
  const auto decoded = can::decode(frame);
  if (!decoded.ok()) {
    ++events_.undecodable;
    return;
  }
  const can::Message& m = decoded.value();
  if (const auto* p = std::get_if<can::PositionFrame>(&m)) {
    ingest_position(*p);
  } else if (const auto* s = std::get_if<can::StatusFrame>(&m)) {
    ingest_status(*s);
  } else if (const auto* v = std::get_if<can::VelocityFrame>(&m)) {
    for (std::uint8_t a = 0; a < 2; ++a)
      joints_[can::joint_of(v->board, a)].velocity_deg_s =
          can::velocity_feedback_from_raw(v->velocity[a]) / can::kTicksPerDegree;
  } else if (const auto* t = std::get_if<can::TorqueFrame>(&m)) {
    for (std::uint8_t a = 0; a < 2; ++a) joints_[can::joint_of(t->board, a)].torque_raw = t->torque[a];
  } else if (const auto* palm = std::get_if<can::PalmFrame>(&m)) {
    ingest_palm(*palm);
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
  // Everything else (replies we did not ask for, TRUTH) is ignored.
}

}  // namespace lancio::rt
