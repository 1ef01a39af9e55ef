// A run's candump log read back and the measurements taken from it (experiment.hpp "Tick alignment").
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <variant>

#include "internal.hpp"
#include "lancio/common/candump_log.hpp"
#include "lancio/common/quote.hpp"
#include "lancio/host/experiment.hpp"
#include "lancio/host/throwing.hpp"

namespace lancio::experiment {

namespace {

Vec3 metres(std::int16_t x, std::int16_t y, std::int16_t z) {
  return {can::palm_metres(x), can::palm_metres(y), can::palm_metres(z)};
}

}  // namespace

// Fills the ticks the telemetry did not report: in lockstep (and on a robot, where every tick runs) step k
// runs in the tick of a seen step j plus k - j. Returns an empty vector if no step was seen.
std::vector<std::uint64_t> detail::complete_ticks(const std::vector<std::uint64_t>& step_ticks) {
  std::vector<std::uint64_t> t = step_ticks;
  const auto seen = std::find_if(t.begin(), t.end(), [](std::uint64_t v) { return v != 0; });
  if (seen == t.end()) return {};
  const auto j = static_cast<std::uint64_t>(seen - t.begin());
  const std::uint64_t base = *seen - j;  // the tick step 0 ran in
  for (std::size_t k = 0; k < t.size(); ++k)
    if (t[k] == 0) t[k] = base + k;
  return t;
}

RunLog RunLog::parse(std::string_view text, const std::string& file) {
  RunLog r;
  std::optional<std::uint64_t> last_tick;  // the last TICK frame's tick
  int line_no = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    const std::size_t nl = text.find('\n', pos);
    const std::string_view line =
        text.substr(pos, nl == std::string_view::npos ? std::string_view::npos : nl - pos);
    pos = nl == std::string_view::npos ? text.size() : nl + 1;
    ++line_no;
    if (line.empty() || line == "\r") continue;
    const auto parsed = can::parse_candump_line(line);
    if (!parsed) {
      throw InputError(fmt::format("{}:{}: not a candump -l line ({}): {}", file, line_no,
                                   to_string(parsed.error()), quote_user_text(line)));
    }
    if (parsed->error_frame) continue;
    const auto msg = can::decode(parsed->frame);
    if (!msg) continue;  // a frame lancio does not know: kept in the log, not measured
    if (const auto* t = std::get_if<can::TickFrame>(&msg.value())) {
      last_tick = t->tick;
      ++r.ticks_;
      continue;
    }
    if (!last_tick) continue;                      // before the first TICK: cannot be placed in time
    const std::uint64_t state_tick = *last_tick;   // a state frame after TICK(N): the end of tick N
    const std::uint64_t tx_tick = *last_tick + 1;  // a command after TICK(N): sent in tick N + 1
    if (const auto* t = std::get_if<can::TruthFrame>(&msg.value())) {
      r.truth_[state_tick] = metres(t->x, t->y, t->z);
    } else if (const auto* p = std::get_if<can::PalmFrame>(&msg.value())) {
      r.palm_[state_tick] = metres(p->x, p->y, p->z);
    } else if (const auto* b = std::get_if<can::BallFrame>(&msg.value())) {
      r.ball_.push_back({state_tick, metres(b->x, b->y, b->z), b->state});
    } else if (const auto* m = std::get_if<can::PositionMove>(&msg.value())) {
      const int joint = can::joint_of(m->to.board, m->to.axis);
      if (joint >= 7 && joint < can::kAllJoints)
        r.hand_.push_back({tx_tick, joint, can::ticks_to_degrees(m->position)});
    }
  }
  return r;
}

RunLog RunLog::read(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path + ": cannot open the CAN log");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse(ss.str(), path);
}

std::optional<Vec3> RunLog::truth_at(std::uint64_t tick) const {
  const auto it = truth_.find(tick);
  if (it == truth_.end()) return std::nullopt;
  return it->second;
}

std::optional<Vec3> RunLog::palm_at(std::uint64_t tick) const {
  const auto it = palm_.find(tick);
  if (it == palm_.end()) return std::nullopt;
  return it->second;
}

std::optional<BallSample> RunLog::first_ball(can::BallState state, std::uint64_t from_tick) const {
  for (const auto& b : ball_)
    if (b.tick >= from_tick && b.state == state) return b;
  return std::nullopt;
}

std::vector<HandCommand> RunLog::hand_commands(std::uint64_t from_tick, std::uint64_t to_tick) const {
  std::vector<HandCommand> out;
  for (const auto& h : hand_)
    if (h.tick >= from_tick && h.tick <= to_tick) out.push_back(h);
  return out;
}

ReachMeasurement measure_reach(const RunLog& log, const std::vector<std::uint64_t>& step_ticks,
                               int settle_ticks) {
  ReachMeasurement m;
  const auto ticks = detail::complete_ticks(step_ticks);
  if (ticks.empty()) return m;
  for (const std::uint64_t t : ticks) m.actual.push_back(log.truth_at(t));
  const std::uint64_t last = ticks.back();
  for (int i = 1; i <= settle_ticks; ++i)
    m.actual.push_back(log.truth_at(last + static_cast<std::uint64_t>(i)));
  m.reached = log.truth_at(last);
  m.settled = log.truth_at(last + static_cast<std::uint64_t>(settle_ticks));
  return m;
}

namespace {
// The release instant from the first two flying BALL frames and the palm's TRUTH around them (see
// ThrowMeasurement). Leaves the fields empty when a frame it needs is missing.
void measure_release(const RunLog& log, std::uint64_t first, ThrowMeasurement& m) {
  const std::uint64_t f = *m.flying_tick;
  // The ball's state at the end of tick f, by least squares over up to 10 consecutive flying frames (the
  // frames carry 0.1 mm; two alone would give the velocity to 1 cm/s): x(s) = a + b s, y(s) + g s^2 / 2 = a +
  // b s.
  std::vector<std::pair<double, Vec3>> flight;
  for (const auto& b : log.ball())
    if (b.state == can::BallState::flying && b.tick >= f && b.tick < f + 10 && b.tick == f + flight.size())
      flight.push_back({static_cast<double>(b.tick - f) * kTickS, b.xyz});
  if (flight.size() < 2 || f < first + 2) return;
  Vec3 b1{}, v{};
  {
    const double n = static_cast<double>(flight.size());
    double st = 0, stt = 0;
    for (const auto& [t, x] : flight) st += t, stt += t * t;
    const double det = n * stt - st * st;
    for (std::size_t i = 0; i < 3; ++i) {
      double sx = 0, stx = 0;
      for (const auto& [t, x] : flight) {
        const double xi = x[i] + (i == 1 ? throwing::kGravity * t * t / 2 : 0.0);
        sx += xi, stx += t * xi;
      }
      b1[i] = (stt * sx - st * stx) / det;
      v[i] = (n * stx - st * sx) / det;
    }
  }
  // The palm through TRUTH: sample k is the palm at the end of tick first + k, i.e. plan time (k + 1) dt.
  const std::uint64_t n = f - first + 2;
  throwing::RowMatrix Y(static_cast<Eigen::Index>(n), 3);
  for (std::uint64_t k = 0; k < n; ++k) {
    const auto p = log.truth_at(first + k);
    if (!p) return;
    for (int i = 0; i < 3; ++i) Y(static_cast<Eigen::Index>(k), i) = (*p)[static_cast<std::size_t>(i)];
  }
  const auto y0 = log.truth_at(first - 1);
  if (!y0) return;
  const double t_end = static_cast<double>(f - first + 1) * kTickS;  // plan time of b1
  // The instant: where the ball's velocity (exact from its parabola) meets the palm's (the quadratic through
  // TRUTH). Positions alone cannot tell it: the paths touch there, so their distance grows only with the
  // square of the time off (0.1 mm after 3 ms), below the frames' resolution; the velocities part at the
  // palm's acceleration plus g, 20-40 m/s^2 in a throw (0.1 m/s per 3 ms).
  auto ball_velocity_at = [&](double t) { return Vec3{v[0], v[1] - throwing::kGravity * (t - t_end), v[2]}; };
  double best_t = t_end, best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= 200; ++i) {  // 0.05 ms steps over the flying tick
    const double t = t_end - kTickS + kTickS * i / 200.0;
    const auto palm = throwing::palm_at(Y, *y0, t, kTickS);
    const Vec3 bv = ball_velocity_at(t);
    const double d = std::hypot(bv[0] - palm.v[0], bv[1] - palm.v[1], bv[2] - palm.v[2]);
    if (d < best) best = d, best_t = t;
  }
  const auto palm = throwing::palm_at(Y, *y0, best_t, kTickS);
  m.release_time_s = best_t;
  if (m.hand_open_tick && *m.hand_open_tick >= first)
    m.release_delay_s = best_t - static_cast<double>(*m.hand_open_tick - first) * kTickS;
  const double s = best_t - t_end;
  m.ball_release_velocity = Vec3{v[0], v[1] - throwing::kGravity * s, v[2]};
  m.palm_release_point = palm.p;
  m.palm_release_velocity = palm.v;
}
}  // namespace

ThrowMeasurement measure_throw(const RunLog& log, const std::vector<std::uint64_t>& step_ticks,
                               int release_step, int wait_ticks) {
  ThrowMeasurement m;
  const auto ticks = detail::complete_ticks(step_ticks);
  if (ticks.empty()) return m;
  const std::uint64_t first = ticks.front(), last = ticks.back();
  if (release_step >= 0 && static_cast<std::size_t>(release_step) < ticks.size())
    m.release_step_tick = ticks[static_cast<std::size_t>(release_step)];

  // The hand-open: lancio-rt sends one POSITION_MOVE to each hand joint in one tick of the plan. The setup
  // move before the plan also moves the hand (closing it on the ball), so only the plan's ticks count.
  const auto hand = log.hand_commands(first, last);
  if (!hand.empty()) {
    m.hand_open_tick = hand.front().tick;
    std::vector<int> joints;
    for (const auto& h : hand)
      if (h.tick == *m.hand_open_tick && std::find(joints.begin(), joints.end(), h.joint) == joints.end())
        joints.push_back(h.joint);
    m.hand_open_frames = static_cast<int>(joints.size());
  }
  const std::uint64_t from = m.hand_open_tick.value_or(first);
  if (const auto flying = log.first_ball(can::BallState::flying, from)) {
    m.flying_tick = flying->tick;
    m.ball_release_point = flying->xyz;
  }
  // The landed state after the flight (a ball already on the floor before the plan would be a stale one).
  if (const auto landed = log.first_ball(can::BallState::landed, m.flying_tick.value_or(from))) {
    m.landed_tick = landed->tick;
    m.landing = landed->xyz;
  }
  std::uint64_t end = last + static_cast<std::uint64_t>(wait_ticks);
  if (m.landed_tick) end = std::max(last, *m.landed_tick);
  for (std::uint64_t t = first; t <= end; ++t) m.actual.push_back(log.truth_at(t));
  if (m.flying_tick) {
    const std::uint64_t to = m.landed_tick.value_or(end);
    for (const auto& b : log.ball())
      if (b.tick >= *m.flying_tick && b.tick <= to) m.ball_path.push_back(b.xyz);
    measure_release(log, first, m);
  }
  return m;
}

std::optional<ArmTiming> arm_timing(const std::vector<std::optional<Vec3>>& actual, const Vec3& y0,
                                    double hand_open_s, const throwing::ReleaseDelay& delay,
                                    const Vec3& target, double tolerance_m, int nodes) {
  const auto q = delay.nodes(nodes);
  // The samples palm_at reads for the earliest and the latest instant must all have been measured.
  const int last = static_cast<int>(std::ceil((hand_open_s + delay.max_s) / kTickS)) + 1;
  const int first = std::max(0, static_cast<int>(std::floor((hand_open_s + delay.min_s) / kTickS)) - 3);
  if (!(hand_open_s >= 0) || last >= static_cast<int>(actual.size())) return std::nullopt;
  throwing::RowMatrix Y(last + 1, 3);
  for (int k = 0; k <= last; ++k) {
    const auto& p = actual[static_cast<std::size_t>(k)];
    if (!p) {
      if (k >= first) return std::nullopt;
      Y.row(k).setZero();  // before the window: never read
      continue;
    }
    for (int a = 0; a < 3; ++a) Y(k, a) = (*p)[static_cast<std::size_t>(a)];
  }
  double mx = 0, mz = 0, m2 = 0, within = 0;
  for (const auto& [d, w] : q) {
    const throwing::PalmAt at = throwing::palm_at(Y, y0, hand_open_s + d, kTickS);
    const throwing::Landing l = throwing::land(at.p, at.v, target[1]);
    mx += w * l.point[0], mz += w * l.point[2];
    m2 += w * (l.point[0] * l.point[0] + l.point[2] * l.point[2]);
    if (std::hypot(l.point[0] - target[0], l.point[2] - target[2]) <= tolerance_m) within += w;
  }
  return ArmTiming{std::sqrt(std::max(0.0, m2 - mx * mx - mz * mz)), within};
}

}  // namespace lancio::experiment
