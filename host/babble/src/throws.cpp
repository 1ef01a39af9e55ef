// The throws regime of the babbling generator (babble.hpp GeneratorConfig::regime).
#include <algorithm>
#include <cmath>
#include <random>

#include "lancio/host/babble.hpp"

namespace lancio::babble {
throwing::PrimitiveFamily throw_family(const GeneratorConfig& c) {
  throwing::PrimitiveFamily f;
  f.setup_deg = c.setup_deg;
  f.soft_min_deg = c.soft_min_deg;
  f.soft_max_deg = c.soft_max_deg;
  f.max_velocity_deg_s = c.max_velocity_deg_s;
  f.joint_margin_deg = c.joint_margin_deg;
  f.tracking_slack_deg = c.tracking_slack_deg;
  f.speed_min = c.throw_speed_min;
  f.speed_max = c.throw_speed_max;
  f.runup_deg = c.throw_runup_deg;
  f.burst_steps_min = c.throw_burst_steps_min;
  f.burst_steps_max = c.throw_burst_steps_max;
  f.max_shapes = c.throw_max_shapes;
  f.release_share = c.throw_release;
  f.release_delay_mean_s = c.release_delay_mean_s;
  f.dt_s = c.dt_us * 1e-6;
  return f;
}

throwing::Primitive make_throw_primitive(const GeneratorConfig& c, std::uint32_t index) {
  return throwing::random_primitive(throw_family(c), trial_seed(c.seed, index) ^ 0x7468726f77ull);
}

std::unique_ptr<plan::Plan> make_throw_plan(const GeneratorConfig& c, const throwing::Primitive& prim) {
  return throwing::bare_plan(prim, robot::kSetupPalm, c.dt_us);
}

}  // namespace lancio::babble
