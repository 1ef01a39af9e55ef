// The babbling trial generator and the telemetry -> Trial assembly (babble.hpp). Pure, deterministic.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <stdexcept>

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "lancio/host/babble.hpp"
#include "lancio/host/planio.hpp"

namespace lancio::babble {

namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// U[lo, hi) from 53 random bits: the same numbers on every platform (std:: distributions are not specified).
double uniform(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

double fade(double t, double fade_in_s) {
  if (fade_in_s <= 0 || t >= fade_in_s) return 1.0;
  if (t <= 0) return 0.0;
  return 0.5 - 0.5 * std::cos(std::numbers::pi * t / fade_in_s);
}

}  // namespace

void check(const GeneratorConfig& c) {
  auto bad = [](const std::string& what) { throw std::invalid_argument(what); };
  if (c.trials < 1) bad("--trials: at least 1");
  if (c.steps < 1 || c.steps > plan::kMaxSteps) bad(fmt::format("--steps: 1..{}", plan::kMaxSteps));
  if (c.dt_us == 0) bad("dt: must be positive");
  if (!(c.max_amplitude_deg_s > 0)) bad("--max-amplitude-deg-s: must be positive");
  if (!(c.max_amplitude_nm > 0)) bad("--max-amplitude-nm: must be positive");
  if (!(c.freq_min_hz > 0) || !(c.freq_max_hz >= c.freq_min_hz))
    bad("--freq-min/--freq-max: need 0 < freq-min <= freq-max");
  const double nyquist = 0.5e6 / c.dt_us;
  if (c.freq_max_hz >= nyquist)
    bad(fmt::format("--freq-max: below the Nyquist frequency of the plan step ({} Hz)", nyquist));
  if (!(c.joint_margin_deg >= 0)) bad("--joint-margin-deg: must be >= 0");
  if (!(c.fade_in_s >= 0)) bad("fade-in: must be >= 0");
  for (int j = 0; j < robot::kArmJoints; ++j)
    if (!(c.soft_min_deg[j] < c.setup_deg[j] && c.setup_deg[j] < c.soft_max_deg[j]))
      bad(fmt::format("joint {}: the setup posture {} deg is not inside the soft limits [{}, {}]", j,
                      c.setup_deg[j], c.soft_min_deg[j], c.soft_max_deg[j]));
  for (double o : c.torque_offset_nm)
    if (!std::isfinite(o)) bad("--torque-offset-nm: not finite");
  if (c.regime != "sinusoids" && c.regime != "throws") bad("--regime: sinusoids or throws");
  if (c.throws()) {
    if (!(c.throw_speed_min > 0 && c.throw_speed_min <= c.throw_speed_max && c.throw_speed_max <= 1))
      bad("--throw-speed: need 0 < MIN <= MAX <= 1 (shares of the speed limits)");
    if (c.torque_shoulders) bad("--regime throws: bursts are velocity commands (drop --torque-shoulders)");
    if (c.throw_burst_steps_min < 4 || c.throw_burst_steps_max < c.throw_burst_steps_min)
      bad("throw burst steps: need 4 <= min <= max");
    if (c.throw_max_shapes < 1 || c.throw_max_shapes > 4) bad("--throw-shapes: 1..4");
  }
}

double JointReference::amplitude_sum() const {
  double s = 0;
  for (const auto& x : sinusoids) s += std::fabs(x.amplitude);
  return s;
}

double JointReference::excursion_bound_deg() const {
  double s = 0;
  for (const auto& x : sinusoids) s += std::fabs(x.amplitude) / (std::numbers::pi * x.freq_hz);
  return s;
}

double TrialReference::value(int joint, double t) const {
  const JointReference& r = joints[static_cast<std::size_t>(joint)];
  double v = 0;
  for (const auto& s : r.sinusoids) v += s.amplitude * std::sin(kTwoPi * s.freq_hz * t + s.phase_rad);
  return r.offset + fade(t, fade_in_s) * v;
}

std::uint64_t trial_seed(std::uint64_t session_seed, std::uint32_t index) {
  return splitmix64(splitmix64(session_seed) ^
                    (0x632be59bd9b4e019ull * (static_cast<std::uint64_t>(index) + 1)));
}

int sinusoids_for(std::uint32_t index, std::uint32_t trials) {
  if (trials == 0) return 1;
  const std::uint64_t n = 1 + (static_cast<std::uint64_t>(kMaxSinusoids) * index) / trials;
  return static_cast<int>(std::min<std::uint64_t>(n, kMaxSinusoids));
}

TrialReference make_reference(const GeneratorConfig& c, std::uint32_t index) {
  TrialReference r;
  r.index = index;
  r.seed = trial_seed(c.seed, index);
  r.sinusoids = sinusoids_for(index, c.trials);
  r.fade_in_s = c.fade_in_s;
  std::mt19937_64 rng(r.seed);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    JointReference& jr = r.joints[static_cast<std::size_t>(j)];
    jr.mode = c.mode(j);
    const bool torque = jr.mode == plan::JointMode::torque;
    jr.offset = torque ? c.torque_offset_nm[static_cast<std::size_t>(j)] : 0.0;
    double weights = 0;
    for (int i = 0; i < r.sinusoids; ++i) {
      Sinusoid s;
      s.freq_hz = uniform(rng, c.freq_min_hz, c.freq_max_hz);
      s.phase_rad = uniform(rng, 0.0, kTwoPi);
      s.amplitude = uniform(rng, 0.2, 1.0);
      weights += s.amplitude;
      jr.sinusoids.push_back(s);
    }
    const double bound = torque ? c.max_amplitude_nm : c.max_amplitude_deg_s;
    double scale = bound * uniform(rng, 0.5, 1.0) / weights;
    for (auto& s : jr.sinusoids) s.amplitude *= scale;
    if (!torque) {
      const double room = std::min(c.setup_deg[j] - c.soft_min_deg[j], c.soft_max_deg[j] - c.setup_deg[j]) -
                          c.joint_margin_deg - c.tracking_slack_deg;
      const double excursion = jr.excursion_bound_deg();
      if (room <= 0) {
        for (auto& s : jr.sinusoids) s.amplitude = 0;
      } else if (excursion > room) {
        scale = room / excursion;
        for (auto& s : jr.sinusoids) s.amplitude *= scale;
      }
    }
  }
  return r;
}

std::unique_ptr<plan::Plan> make_plan(const GeneratorConfig& c, const TrialReference& r) {
  auto p = std::make_unique<plan::Plan>();
  p->dt_us = c.dt_us;
  p->steps = static_cast<std::uint16_t>(c.steps);
  for (int j = 0; j < robot::kArmJoints; ++j)
    p->modes[static_cast<std::size_t>(j)] = r.joints[static_cast<std::size_t>(j)].mode;
  const double dt = c.dt_us * 1e-6;
  for (int k = 0; k < c.steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j)
      p->commands[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] = r.value(j, k * dt);
    p->predicted_palm[static_cast<std::size_t>(k)] = robot::kSetupPalm;
  }
  p->target = robot::kSetupPalm;
  p->release_step = -1;
  p->model_fingerprint = 0;
  return p;
}

std::string describe(const GeneratorConfig& c) {
  nlohmann::json j;
  j["source"] = "lancio babble";
  j["seed"] = c.seed;
  j["trials"] = c.trials;
  j["steps"] = c.steps;
  j["dt_us"] = c.dt_us;
  j["max_amplitude_deg_s"] = c.max_amplitude_deg_s;
  j["max_amplitude_nm"] = c.max_amplitude_nm;
  j["freq_min_hz"] = c.freq_min_hz;
  j["freq_max_hz"] = c.freq_max_hz;
  j["fade_in_s"] = c.fade_in_s;
  j["torque_shoulders"] = c.torque_shoulders;
  j["torque_offset_nm"] = c.torque_offset_nm;
  j["setup_deg"] = c.setup_deg;
  j["soft_min_deg"] = c.soft_min_deg;
  j["soft_max_deg"] = c.soft_max_deg;
  j["joint_margin_deg"] = c.joint_margin_deg;
  j["tracking_slack_deg"] = c.tracking_slack_deg;
  j["regime"] = c.regime;
  if (c.throws()) {
    j["throw_speed_min"] = c.throw_speed_min;
    j["throw_speed_max"] = c.throw_speed_max;
    j["throw_runup_deg"] = c.throw_runup_deg;
    j["throw_burst_steps_min"] = c.throw_burst_steps_min;
    j["throw_burst_steps_max"] = c.throw_burst_steps_max;
    j["throw_max_shapes"] = c.throw_max_shapes;
    j["throw_release"] = c.throw_release;
    j["max_velocity_deg_s"] = c.max_velocity_deg_s;
    j["release_delay_mean_s"] = c.release_delay_mean_s;
  }
  return j.dump();
}

GeneratorConfig parse_description(const std::string& text) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const std::exception&) {
    throw std::invalid_argument("the dataset's description is not JSON: not made by `lancio babble`");
  }
  if (!j.is_object() || j.value("source", std::string()) != "lancio babble")
    throw std::invalid_argument(
        "the dataset was not made by `lancio babble` (its description has no \"source\": \"lancio babble\")");
  GeneratorConfig c;
  try {
    c.seed = j.at("seed").get<std::uint64_t>();
    c.trials = j.at("trials").get<std::uint32_t>();
    c.steps = j.at("steps").get<int>();
    c.dt_us = j.at("dt_us").get<std::uint32_t>();
    c.max_amplitude_deg_s = j.at("max_amplitude_deg_s").get<double>();
    c.max_amplitude_nm = j.at("max_amplitude_nm").get<double>();
    c.freq_min_hz = j.at("freq_min_hz").get<double>();
    c.freq_max_hz = j.at("freq_max_hz").get<double>();
    c.fade_in_s = j.at("fade_in_s").get<double>();
    c.torque_shoulders = j.at("torque_shoulders").get<bool>();
    c.torque_offset_nm = j.at("torque_offset_nm").get<std::array<double, kTorqueShoulderJoints>>();
    c.setup_deg = j.at("setup_deg").get<robot::PerArmJoint<double>>();
    c.soft_min_deg = j.at("soft_min_deg").get<robot::PerArmJoint<double>>();
    c.soft_max_deg = j.at("soft_max_deg").get<robot::PerArmJoint<double>>();
    c.joint_margin_deg = j.at("joint_margin_deg").get<double>();
    c.tracking_slack_deg = j.at("tracking_slack_deg").get<double>();
    c.regime = j.value("regime", std::string("sinusoids"));  // sessions before the throws regime
    if (c.throws()) {
      c.throw_speed_min = j.at("throw_speed_min").get<double>();
      c.throw_speed_max = j.at("throw_speed_max").get<double>();
      c.throw_runup_deg = j.at("throw_runup_deg").get<double>();
      c.throw_burst_steps_min = j.at("throw_burst_steps_min").get<int>();
      c.throw_burst_steps_max = j.at("throw_burst_steps_max").get<int>();
      c.throw_max_shapes = j.at("throw_max_shapes").get<int>();
      c.throw_release = j.at("throw_release").get<double>();
      c.max_velocity_deg_s = j.at("max_velocity_deg_s").get<robot::PerArmJoint<double>>();
      c.release_delay_mean_s = j.at("release_delay_mean_s").get<double>();
    }
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("the dataset's babbling parameters are incomplete: ") + e.what());
  }
  return c;
}

// ---- telemetry -> Trial
// ------------------------------------------------------------------------------------------

Limits limits_of(const GeneratorConfig& c, double zone_margin_m, double lookahead_s) {
  Limits l;
  l.lookahead_s = lookahead_s;
  l.dt_s = c.dt_us * 1e-6;
  l.soft_min_deg = c.soft_min_deg;
  l.soft_max_deg = c.soft_max_deg;
  l.joint_margin_deg = c.joint_margin_deg;
  l.zone_margin_m = zone_margin_m;
  return l;
}

namespace {
std::string zone_reason(double y, const Limits& l) {
  return y < 0.5 * (l.zone_y_min + l.zone_y_max)
             ? fmt::format("left the safety zone (Y below {:.2f} m)", l.zone_y_min)
             : fmt::format("left the safety zone (Y above {:.2f} m)", l.zone_y_max);
}
std::string joint_reason(int j) {
  return fmt::format("near the limit of joint {}", j);
}
}  // namespace

TrialAssembler::TrialAssembler(const dataset::TrialMeta& meta, int steps, const Limits& limits,
                               std::uint64_t after_tick, std::uint64_t dropped_before)
    : steps_(steps), limits_(limits), after_tick_(after_tick), dropped_before_(dropped_before) {
  trial_.meta = meta;
  trial_.steps.reserve(static_cast<std::size_t>(steps));
}

TrialAssembler::Verdict TrialAssembler::feed(const command::TelemetrySample& s) {
  if (s.dropped > dropped_before_) {
    reason_ = fmt::format("{} telemetry records lost", s.dropped - dropped_before_);
    return Verdict::lost;
  }
  if (s.tick <= after_tick_) return Verdict::pending;
  if (s.fault != 0) {
    reason_ = "fault";
    return Verdict::fault;
  }
  const bool sent = s.plan_step >= 0 && (s.flags & command::telemetry_flag::commands_sent) != 0;
  if (!sent) {
    // Before the first step: the setup move. After it: the plan left before its last step.
    if (executing_) {
      reason_ = fmt::format("the plan stopped after {} of {} steps", trial_.steps.size(), steps_);
      return Verdict::ended_early;
    }
    return Verdict::pending;
  }
  if (static_cast<std::size_t>(s.plan_step) != trial_.steps.size()) {
    reason_ = fmt::format("telemetry step {} where {} was expected", s.plan_step, trial_.steps.size());
    return Verdict::lost;
  }
  if (!executing_) first_tick_ = s.tick;
  executing_ = true;
  last_tick_ = s.tick;
  dataset::Step st;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    st.command[static_cast<std::size_t>(j)] = s.commands[static_cast<std::size_t>(j)];
    st.joints[static_cast<std::size_t>(j)] = s.joint_deg[static_cast<std::size_t>(j)];
  }
  st.palm = s.measured_palm;
  trial_.steps.push_back(st);

  // Interruptions: the palm near the zone's bounds, a joint near its soft limits, now or extrapolated by the
  // last step's velocity over the lookahead (steps are one tick apart: dt of the ticks' time stamps).
  const dataset::Step* prev = trial_.steps.size() >= 2 ? &trial_.steps[trial_.steps.size() - 2] : nullptr;
  const double ahead = prev && s.tick > prev_tick_
                           ? limits_.lookahead_s / (static_cast<double>(s.tick - prev_tick_) * limits_.dt_s)
                           : 0.0;
  prev_tick_ = s.tick;
  auto extrapolated = [&](double now, double before) { return prev ? now + (now - before) * ahead : now; };
  const double y = s.measured_palm[1];
  if (!std::isfinite(y) || (s.flags & command::telemetry_flag::palm_valid) == 0) {
    reason_ = fmt::format("no palm measurement at step {}", s.plan_step);
    return Verdict::lost;
  }
  const double y_ahead = prev ? extrapolated(y, prev->palm[1]) : y;
  const double y_lo = std::min(y, y_ahead), y_hi = std::max(y, y_ahead);
  if (y_lo < limits_.zone_y_min + limits_.zone_margin_m ||
      y_hi > limits_.zone_y_max - limits_.zone_margin_m) {
    reason_ = zone_reason(y_lo < limits_.zone_y_min + limits_.zone_margin_m ? y_lo : y_hi, limits_);
    return Verdict::discard;
  }
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const double q = st.joints[static_cast<std::size_t>(j)];
    if (!std::isfinite(q)) {
      reason_ = fmt::format("no position of joint {} at step {}", j, s.plan_step);
      return Verdict::lost;
    }
    const double q_ahead = prev ? extrapolated(q, prev->joints[static_cast<std::size_t>(j)]) : q;
    if (std::min(q, q_ahead) < limits_.soft_min_deg[static_cast<std::size_t>(j)] + limits_.joint_margin_deg ||
        std::max(q, q_ahead) > limits_.soft_max_deg[static_cast<std::size_t>(j)] - limits_.joint_margin_deg) {
      reason_ = joint_reason(j);
      return Verdict::discard;
    }
  }
  if (static_cast<int>(trial_.steps.size()) == steps_) return Verdict::complete;
  return Verdict::pending;
}

std::optional<std::string> classify_fault(std::string_view fault_name, const std::string& fault_reason,
                                          const std::array<double, 3>& palm, const Limits& limits) {
  if (fault_name == "safety_zone_measured") return zone_reason(palm[1], limits);
  if (fault_name == "joint_limit") {
    // "joint %d at ..." (supervisor.cpp)
    int j = -1;
    if (std::sscanf(fault_reason.c_str(), "joint %d", &j) == 1 && j >= 0 && j < robot::kArmJoints)
      return joint_reason(j);
    return std::string("near the limit of a joint");
  }
  return std::nullopt;
}

}  // namespace lancio::babble
