// lancio-sim core (see sim_core.hpp and hil/sim/README.md).
#include "lancio/sim/sim_core.hpp"

#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <span>
#include <stdexcept>
#include <utility>

#include "lancio/common/protocol.hpp"

namespace lancio::sim {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr std::int64_t kControlTickMs = 10;

// Independent random streams per purpose, all derived from --seed.
std::uint64_t stream_seed(std::uint64_t seed, std::uint64_t stream) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                    static_cast<std::uint32_t>(stream), 0x6c616e63u};
  std::uint32_t out[2];
  seq.generate(out, out + 2);
  return static_cast<std::uint64_t>(out[0]) << 32 | out[1];
}
// The streams after a SIM_RESET: from --seed and the reset's variant (lancio-rt: the plan's fingerprint).
std::uint64_t stream_seed(std::uint64_t seed, std::uint64_t stream, std::uint32_t variant) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed),
                    static_cast<std::uint32_t>(seed >> 32),
                    static_cast<std::uint32_t>(stream),
                    0x6c616e63u,
                    variant,
                    1u};
  std::uint32_t out[2];
  seq.generate(out, out + 2);
  return static_cast<std::uint64_t>(out[0]) << 32 | out[1];
}

ArmParams draw_params(const SimConfig& c) {
  ArmParams p;
  p.start_deg = c.setup_deg;
  if (c.profile != Profile::icub) return p;
  std::mt19937_64 rng(stream_seed(c.seed, 1));
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    p.viscous_friction[j] *= std::max(0.5, 1.0 + c.noise.friction_rel_sd * n01(rng));
    p.coulomb_friction[j] *= std::max(0.5, 1.0 + c.noise.friction_rel_sd * n01(rng));
  }
  p.mass_scale = std::max(0.8, 1.0 + c.noise.mass_rel_sd * n01(rng));
  std::bernoulli_distribution coin(0.5);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const double side = coin(rng) ? 1.0 : -1.0;
    p.initial_offset_rad[j] =
        (c.noise.initial_offset_sd_deg[j] * n01(rng) + side * c.noise.backlash_half_deg[j]) * kDeg;
  }
  return p;
}

bool is_hil_frame(const can::Frame& f) {
  return can::id_class(f.id) == can::MsgClass::hil;
}

}  // namespace

std::string_view to_string(RunMode m) {
  return m == RunMode::lockstep ? "lockstep" : "realtime";
}
std::string_view to_string(Profile p) {
  return p == Profile::ideal ? "ideal" : "icub";
}

// The boards' view of ArmWorld: icub adds torque noise and a hidden encoder calibration error (the boards
// believe they are at the setup posture; the true arm is off by initial_offset_rad).
class SimCore::ArmPlant : public Plant {
 public:
  ArmPlant(ArmWorld& world, const SimConfig& c) : world_(world), rng_(stream_seed(c.seed, 2)) {
    const ArmParams& p = world.params();
    for (int j = 0; j < robot::kArmJoints; ++j) {
      offset_[j] = p.initial_offset_rad[j];
      sd_[j] = c.profile == Profile::icub
                   ? (j < 4 ? c.noise.torque_sd_nm_shoulder : c.noise.torque_sd_nm_wrist)
                   : 0.0;
    }
  }
  double joint_position(int joint) const override {
    return world_.position(joint) - (joint < robot::kArmJoints ? offset_[joint] : 0.0);
  }
  double joint_velocity(int joint) const override { return world_.velocity(joint); }
  void apply_torque(int joint, double nm) override {
    world_.set_torque(joint, sd_[joint] > 0 ? nm + sd_[joint] * n01_(rng_) : nm);
  }
  void set_hand_joint(int joint, double rad) override { world_.set_hand_position(joint, rad); }
  const std::array<double, robot::kArmJoints>& offsets() const { return offset_; }
  void reseed(std::uint64_t seed) {
    rng_.seed(seed);
    n01_.reset();
  }

 private:
  ArmWorld& world_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> n01_{0.0, 1.0};
  std::array<double, robot::kArmJoints> offset_{};
  std::array<double, robot::kArmJoints> sd_{};
};

SimCore::SimCore(const SimConfig& config, can::Bus& bus)
    : config_(config),
      bus_(bus),
      boards_([&] {
        BoardsConfig b = config.boards;
        for (int j = 0; j < kJointCount; ++j) {
          b.lower_rad[j] = ArmWorld::lower_limit(j);
          b.upper_rad[j] = ArmWorld::upper_limit(j);
        }
        return b;
      }()),
      fault_rng_(stream_seed(config.seed, 3)),
      release_rng_(stream_seed(config.seed, 4)),
      tracker_rng_(stream_seed(config.seed, 5)) {
  if (config_.delay_ms < 0 || config_.delay_ticks < 0) throw std::invalid_argument("a delay must be >= 0");
  if (config_.mode == RunMode::lockstep && config_.delay_ms > 0)
    throw std::invalid_argument(
        "a delay in ms needs realtime mode; in lockstep, time advances by TICKs: use a delay in "
        "ticks (lancio-sim --delay-ticks N)");
  if (config_.mode == RunMode::realtime && config_.delay_ticks > 0)
    throw std::invalid_argument(
        "a delay in ticks needs lockstep mode; in realtime use a delay in ms (lancio-sim --delay-ms D)");
  world_ = std::make_unique<ArmWorld>(draw_params(config_));
  plant_ = std::make_unique<ArmPlant>(*world_, config_);
  boards_.reset(*plant_, 0.0);
  // Settle: hold the setup posture so the PID integrators carry gravity, then put the arm back exactly at the
  // (true) setup posture at rest. Time 0 starts after this.
  const int settle_ms = static_cast<int>(std::lround(config_.settle_s * 1000));
  for (int i = 0; i < settle_ms; ++i) {
    boards_.step(*plant_, 0.0, ArmWorld::kStep);
    world_->step();
  }
  robot::PerArmJoint<double> q{};
  for (int j = 0; j < robot::kArmJoints; ++j) q[j] = boards_.setpoint(j) + plant_->offsets()[j];
  world_->set_arm_state(q);
  // Time 0, kept for SIM_RESET.
  start_world_ = world_->restart_point();
  start_boards_ = std::make_unique<Boards>(boards_);
  mute_applied_.assign(config_.mutes.size(), false);
  replies_.reserve(256);
  tx_.reserve(256);
  tx_err_.reserve(256);
  last_palm_ = world_->palm();
}

SimCore::~SimCore() = default;

double SimCore::time() const {
  return static_cast<double>(ms_) * 1e-3;
}

bool SimCore::finished() const {
  return config_.duration && time() >= *config_.duration - 1e-9;
}

std::optional<Eigen::Vector3d> SimCore::landing_point() const {
  return world_->landing_point();
}

void SimCore::event(const std::string& message) {
  if (events_) events_(message);
}

void SimCore::apply_timed_events() {
  const double now = time() + 1e-9;
  for (std::size_t i = 0; i < config_.mutes.size(); ++i) {
    if (mute_applied_[i] || now < config_.mutes[i].at_s) continue;
    mute_applied_[i] = true;
    const std::uint8_t a = config_.mutes[i].address;
    if (a == can::kTrackerAddress) {
      tracker_muted_ = true;
    } else {
      boards_.set_muted(a, true);
    }
    char buf[96];
    std::snprintf(buf, sizeof buf, "address %u muted at t=%.3f s", a, time());
    event(buf);
  }
  if (config_.bus_off_at && !bus_off_ && now >= *config_.bus_off_at) {
    // The boards' last words: STATUS with the bus-off state, then the error frame a SocketCAN listener gets
    // for a bus-off controller; then silence on every robot frame (class-6 HIL frames keep flowing).
    boards_.set_can_status(kCanStatusBusOff | kCanStatusPassive | kCanStatusWarning);
    replies_.clear();
    boards_.emit_status(world_time(), replies_);
    for (const can::Frame& f : replies_) put(f);
    replies_.clear();
    can::Frame err;
    err.id = kCanErrBusOff;
    err.len = 8;
    put(err, true);
    bus_off_ = true;
    stats_.suppressed_out += delayed_.size();
    delayed_.clear();
    char buf[64];
    std::snprintf(buf, sizeof buf, "bus-off at t=%.3f s", time());
    event(buf);
  }
}

void SimCore::handle(const can::Frame& frame, bool error_frame) {
  apply_timed_events();
  ++stats_.frames_in;
  if (logger_) logger_(frame, error_frame, Direction::received, time());
  if (error_frame) {
    boards_.count_ignored(Ignore::error_frame);
    return;
  }
  if (frame.id == can::kTickId) {
    on_tick(frame);
    return;
  }
  if (frame.id == can::kSimResetId) {
    on_sim_reset(frame);
    return;
  }
  if (frame.id <= 0x7FF && is_hil_frame(frame)) {
    boards_.count_ignored(Ignore::not_for_boards);
    return;
  }
  if (config_.drop > 0 && std::uniform_real_distribution<double>(0, 1)(fault_rng_) < config_.drop) {
    boards_.count_ignored(Ignore::dropped);
    return;
  }
  if (bus_off_) {
    boards_.count_ignored(Ignore::bus_off);
    return;
  }
  replies_.clear();
  if (boards_.handle(frame, *plant_, world_time(), replies_)) check_hand_open();
  for (const can::Frame& r : replies_) emit(r);
  replies_.clear();
}

void SimCore::check_hand_open() {
  if (boards_.position_moves() == seen_position_moves_) return;
  seen_position_moves_ = boards_.position_moves();
  if (open_time_ || world_->ball_state() != BallState::held) return;
  const double thr = config_.hand_open_threshold_deg * kDeg;
  for (const auto& finger : kGripFingers) {
    if (boards_.position_target(finger[0]) >= thr && boards_.position_target(finger[1]) >= thr) return;
  }
  open_time_ = time();
  double delay = config_.ideal_release_s;
  if (config_.profile == Profile::icub) {
    const NoiseModel& n = config_.noise;
    std::normal_distribution<double> d(n.release_mean_s, n.release_sd_s);
    delay = n.release_mean_s;
    for (int tries = 0; tries < 1000; ++tries) {  // truncated normal by rejection
      const double x = d(release_rng_);
      if (x >= n.release_min_s && x <= n.release_max_s) {
        delay = x;
        break;
      }
    }
  }
  release_due_ms_ = world_ms_ + std::max<std::int64_t>(1, std::llround(delay * 1000));
  char buf[96];
  std::snprintf(buf, sizeof buf, "hand open command at t=%.3f s; ball free in %.3f s", time(), delay);
  event(buf);
}

bool SimCore::fingers_closed() const {
  const double thr = config_.hand_open_threshold_deg * kDeg;
  for (const auto& finger : kGripFingers)
    if (world_->position(finger[0]) < thr && world_->position(finger[1]) < thr) return false;
  return true;
}

void SimCore::check_reload() {
  if (!config_.reload_ball || world_->ball_state() != BallState::landed || !fingers_closed()) return;
  world_->grip_ball();
  open_time_.reset();
  release_time_.reset();
  release_due_ms_.reset();
  landing_reported_ = false;
  ++stats_.reloads;
  char buf[80];
  std::snprintf(buf, sizeof buf, "ball back in the hand at t=%.3f s", time());
  event(buf);
}

void SimCore::on_tick(const can::Frame& frame) {
  const auto decoded = can::decode(frame);
  if (!decoded || !std::holds_alternative<can::TickFrame>(decoded.value())) {
    ++stats_.bad_ticks;
    boards_.count_ignored(decoded ? Ignore::not_for_boards : Ignore::bad_length);
    return;
  }
  if (config_.mode == RunMode::realtime) {
    ++stats_.ticks_ignored;
    return;
  }
  const can::TickFrame tick = std::get<can::TickFrame>(decoded.value());
  ++ticks_seen_;
  advance_ms(static_cast<int>(std::lround(tick.dt_us / 1000.0)));
  release_delayed(ticks_seen_);
  send_state();
  can::TickDoneFrame done;
  done.tick = tick.tick;
  emit_hil(can::encode(done));
  ++stats_.ticks;
  flush();
}

void SimCore::on_sim_reset(const can::Frame& frame) {
  const auto decoded = can::decode(frame);
  if (!decoded || !std::holds_alternative<can::SimResetFrame>(decoded.value())) {
    boards_.count_ignored(decoded ? Ignore::not_for_boards : Ignore::bad_length);
    return;
  }
  if (config_.mode == RunMode::realtime) {  // time does not stop in realtime: no start state to go back to
    ++stats_.resets_ignored;
    return;
  }
  reset_to_start(std::get<can::SimResetFrame>(decoded.value()).variant);
}

void SimCore::reset_to_start(std::uint32_t variant) {
  world_->restart(start_world_);
  boards_.restore_motion(*start_boards_);
  world_ms_ = 0;
  open_time_.reset();
  release_time_.reset();
  release_due_ms_.reset();
  landing_reported_ = false;
  plant_->reseed(stream_seed(config_.seed, 2, variant));
  release_rng_.seed(stream_seed(config_.seed, 4, variant));
  tracker_rng_.seed(stream_seed(config_.seed, 5, variant));
  last_palm_ = world_->palm();
  ++stats_.resets;
  char buf[80];
  std::snprintf(buf, sizeof buf, "arm back at its start state (SIM_RESET) at t=%.3f s", time());
  event(buf);
}

void SimCore::advance_ms(int n) {
  for (int i = 0; i < n; ++i) {
    apply_timed_events();
    boards_.step(*plant_, world_time(), ArmWorld::kStep);
    world_->step();
    ++ms_;
    ++world_ms_;
    if (release_due_ms_ && world_ms_ >= *release_due_ms_) {
      release_due_ms_.reset();
      if (world_->ball_state() == BallState::held) {
        world_->release_ball();
        release_time_ = time();
        char buf[96];
        std::snprintf(buf, sizeof buf, "ball released at t=%.3f s", time());
        event(buf);
      }
    }
    check_reload();
    if (!landing_reported_) {
      if (const auto p = world_->landing_point()) {
        landing_reported_ = true;
        char buf[128];
        std::snprintf(buf, sizeof buf, "ball landed at (%.4f, %.4f, %.4f) m, t=%.3f s", p->x(), p->y(),
                      p->z(), time());
        event(buf);
      }
    }
    if (config_.mode == RunMode::realtime) release_delayed(ms_);
  }
}

void SimCore::release_delayed(std::int64_t now) {
  while (!delayed_.empty() && delayed_.front().due <= now) {
    put(delayed_.front().frame);
    delayed_.pop_front();
  }
}

void SimCore::send_state() {
  replies_.clear();
  boards_.emit_periodic(*plant_, world_time(), replies_);
  for (const can::Frame& f : replies_) emit(f);
  replies_.clear();

  const Eigen::Vector3d truth = world_->palm();
  Eigen::Vector3d meas = truth;
  if (config_.profile == Profile::icub && config_.noise.tracker_sd_m > 0) {
    std::normal_distribution<double> n(0.0, config_.noise.tracker_sd_m);
    for (int k = 0; k < 3; ++k) meas[k] += n(tracker_rng_);
  }
  last_palm_ = meas;
  can::PalmFrame palm{can::palm_units(meas.x()), can::palm_units(meas.y()), can::palm_units(meas.z()),
                      palm_seq_++};
  if (tracker_muted_) {
    ++stats_.suppressed_out;
  } else {
    emit(can::encode(palm));
  }
  emit_hil(can::encode(
      can::TruthFrame{can::palm_units(truth.x()), can::palm_units(truth.y()), can::palm_units(truth.z())}));
  const Eigen::Vector3d b = world_->ball_position();
  emit_hil(can::encode(can::BallFrame{can::palm_units(b.x()), can::palm_units(b.y()), can::palm_units(b.z()),
                                      static_cast<can::BallState>(world_->ball_state())}));
}

void SimCore::emit(const can::Frame& frame) {
  if (bus_off_) {
    ++stats_.suppressed_out;
    return;
  }
  std::uniform_real_distribution<double> u(0, 1);
  if (config_.drop > 0 && u(fault_rng_) < config_.drop) {
    ++stats_.dropped_out;
    return;
  }
  can::Frame f = frame;
  if (config_.corrupt > 0 && f.len > 0 && u(fault_rng_) < config_.corrupt) {
    const int bit = std::uniform_int_distribution<int>(0, f.len * 8 - 1)(fault_rng_);
    f.data[bit / 8] = static_cast<std::uint8_t>(f.data[bit / 8] ^ (1u << (bit % 8)));
    ++stats_.corrupted_out;
  }
  if (config_.delay_ms > 0) {
    delayed_.push_back({ms_ + static_cast<std::int64_t>(std::ceil(config_.delay_ms - 1e-9)), f});
    ++stats_.delayed_out;
    return;
  }
  // Lockstep: before the first TICK no time passes, so a delay in ticks would hold discovery's replies
  // forever.
  if (config_.delay_ticks > 0 && ticks_seen_ > 0) {
    delayed_.push_back({ticks_seen_ + config_.delay_ticks, f});
    ++stats_.delayed_out;
    return;
  }
  put(f);
}

void SimCore::emit_hil(const can::Frame& frame) {
  put(frame);
}

void SimCore::put(const can::Frame& frame, bool error_frame) {
  tx_.push_back(frame);
  tx_err_.push_back(error_frame);
}

void SimCore::flush() {
  std::size_t done = 0;
  int stalls = 0;
  while (done < tx_.size()) {
    // Error frames go one at a time (the driver marks them by the CAN_ERR_FLAG in the id).
    std::size_t n = 1;
    if (!tx_err_[done]) {
      while (done + n < tx_.size() && !tx_err_[done + n]) ++n;
    }
    can::Frame err_frame;
    std::span<const can::Frame> chunk(tx_.data() + done, n);
    if (tx_err_[done]) {
      err_frame = tx_[done];
      err_frame.id |= can::kErrorFrameFlag;
      chunk = std::span<const can::Frame>(&err_frame, 1);
    }
    const auto r = bus_.send(chunk);
    std::size_t sent = 0;
    if (r) {
      sent = r.value();
    } else if (r.error() != Errc::would_block) {
      if (tx_err_[done]) {
        ++stats_.error_frames_refused;  // the bus does not take error frames: give up on this one
        ++done;
        continue;
      }
      ++stats_.bus_errors;
      stats_.tx_overflow += tx_.size() - done;
      break;
    }
    for (std::size_t i = 0; i < sent; ++i) {
      ++stats_.frames_out;
      if (logger_) logger_(tx_[done + i], tx_err_[done + i], Direction::sent, time());
    }
    done += sent;
    if (sent == 0) {
      if (++stalls > 200) {  // ~20 ms of a full queue: drop the rest rather than hang
        stats_.tx_overflow += tx_.size() - done;
        break;
      }
      const timespec ts{0, 100000};
      nanosleep(&ts, nullptr);
    } else {
      stalls = 0;
    }
  }
  tx_.clear();
  tx_err_.clear();
}

void SimCore::pump(std::int64_t timeout_ns) {
  apply_timed_events();
  const auto readable = bus_.wait_readable(timeout_ns);
  if (!readable) {
    if (readable.error() != Errc::would_block && readable.error() != Errc::timeout) ++stats_.bus_errors;
  } else if (readable.value()) {
    for (;;) {
      const auto r = bus_.receive(rx_, rx_meta_);
      if (!r) {
        if (r.error() != Errc::would_block) ++stats_.bus_errors;
        break;
      }
      for (std::size_t i = 0; i < r.value(); ++i) handle(rx_[i], rx_meta_[i].error_frame);
      if (r.value() < rx_.size()) break;
    }
  }
  flush();
}

void SimCore::realtime_advance(std::int64_t due_ms) {
  // The world up to the last state boundary within reach, its state (once), then the rest.
  const std::int64_t boundary = due_ms / kControlTickMs * kControlTickMs;
  if (boundary > ms_) {
    stats_.states_skipped += static_cast<std::uint64_t>((boundary - ms_ - 1) / kControlTickMs);
    advance_ms(static_cast<int>(boundary - ms_));
    send_state();
    ++stats_.ticks;
  }
  if (due_ms > ms_) advance_ms(static_cast<int>(due_ms - ms_));
  for (;;) {
    const auto r = bus_.receive(rx_, rx_meta_);
    if (!r) {
      if (r.error() != Errc::would_block) ++stats_.bus_errors;
      break;
    }
    for (std::size_t i = 0; i < r.value(); ++i) handle(rx_[i], rx_meta_[i].error_frame);
    if (r.value() < rx_.size()) break;
  }
  flush();
}

std::int64_t SimCore::next_wakeup_ms() const {
  const std::int64_t next_state = (ms_ / kControlTickMs + 1) * kControlTickMs;
  return delayed_.empty() ? next_state : std::min(next_state, std::max(delayed_.front().due, ms_ + 1));
}

void SimCore::receive(const can::Frame& frame, bool error_frame) {
  handle(frame, error_frame);
  flush();
}

std::string SimCore::summary() const {
  std::string s;
  char buf[256];
  std::snprintf(
      buf, sizeof buf,
      "lancio-sim: mode=%s profile=%s seed=%llu ticks=%llu sim_time=%.3fs frames_in=%llu frames_out=%llu",
      std::string(to_string(config_.mode)).c_str(), std::string(to_string(config_.profile)).c_str(),
      static_cast<unsigned long long>(config_.seed), static_cast<unsigned long long>(stats_.ticks), time(),
      static_cast<unsigned long long>(stats_.frames_in), static_cast<unsigned long long>(stats_.frames_out));
  s += buf;
  s += " ignored={";
  bool first = true;
  for (int i = 0; i < kIgnoreReasons; ++i) {
    const auto c = boards_.ignored()[i];
    if (c == 0) continue;
    std::snprintf(buf, sizeof buf, "%s%s=%llu", first ? "" : ",",
                  std::string(to_string(static_cast<Ignore>(i))).c_str(), static_cast<unsigned long long>(c));
    s += buf;
    first = false;
  }
  s += "}";
  if (stats_.ticks_ignored) s += " ticks_ignored=" + std::to_string(stats_.ticks_ignored);
  if (stats_.dropped_out || stats_.corrupted_out || stats_.delayed_out || stats_.suppressed_out) {
    std::snprintf(buf, sizeof buf, " out_faults={dropped=%llu,corrupted=%llu,delayed=%llu,suppressed=%llu}",
                  static_cast<unsigned long long>(stats_.dropped_out),
                  static_cast<unsigned long long>(stats_.corrupted_out),
                  static_cast<unsigned long long>(stats_.delayed_out),
                  static_cast<unsigned long long>(stats_.suppressed_out));
    s += buf;
  }
  if (stats_.error_frames_refused)
    s += " error_frames_refused=" + std::to_string(stats_.error_frames_refused);
  if (stats_.reloads) s += " reloads=" + std::to_string(stats_.reloads);
  if (stats_.resets) s += " resets=" + std::to_string(stats_.resets);
  if (stats_.resets_ignored) s += " resets_ignored=" + std::to_string(stats_.resets_ignored);
  if (stats_.tx_overflow || stats_.bus_errors) {
    std::snprintf(buf, sizeof buf, " tx_overflow=%llu bus_errors=%llu",
                  static_cast<unsigned long long>(stats_.tx_overflow),
                  static_cast<unsigned long long>(stats_.bus_errors));
    s += buf;
  }
  if (const auto p = world_->landing_point()) {
    std::snprintf(buf, sizeof buf, " ball=landed(%.4f,%.4f,%.4f)m", p->x(), p->y(), p->z());
  } else {
    std::snprintf(buf, sizeof buf, " ball=%s", world_->ball_state() == BallState::held ? "held" : "flying");
  }
  s += buf;
  return s;
}

}  // namespace lancio::sim
