// The babbling trial generator (host/babble): n sinusoids per fifth of the session, bounded amplitude,
// determinism in (seed, i), velocity vs torque modes, the plans it makes.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <set>
#include <sstream>

#include "lancio/common/plan.hpp"
#include "lancio/host/babble.hpp"
#include "lancio/host/planio.hpp"

namespace {
using namespace lancio;
using babble::GeneratorConfig;

TEST(Generator, SinusoidsPerFifth) {
  // 500 trials: 1 for 0..99, 2 for 100..199, ..., 5 for 400..499.
  for (std::uint32_t i = 0; i < 500; ++i)
    EXPECT_EQ(babble::sinusoids_for(i, 500), 1 + static_cast<int>(i / 100)) << i;
  // 6 trials: 1,1,2,3,4,5 (fifths of a count not divisible by 5).
  const int want6[] = {1, 1, 2, 3, 4, 5};
  for (std::uint32_t i = 0; i < 6; ++i) EXPECT_EQ(babble::sinusoids_for(i, 6), want6[i]);
  EXPECT_EQ(babble::sinusoids_for(0, 1), 1);
  // The references carry that many sinusoids on every joint.
  GeneratorConfig c;
  c.trials = 10;
  for (std::uint32_t i = 0; i < 10; ++i) {
    const auto r = babble::make_reference(c, i);
    EXPECT_EQ(r.sinusoids, 1 + static_cast<int>(i / 2));
    for (const auto& j : r.joints) EXPECT_EQ(static_cast<int>(j.sinusoids.size()), r.sinusoids);
  }
}

TEST(Generator, AmplitudeBoundedAndFrequencyInRange) {
  GeneratorConfig c;
  c.trials = 50;
  c.max_amplitude_deg_s = 25;
  c.freq_min_hz = 0.4;
  c.freq_max_hz = 1.7;
  for (std::uint32_t i = 0; i < c.trials; ++i) {
    const auto r = babble::make_reference(c, i);
    const auto p = babble::make_plan(c, r);
    for (int j = 0; j < robot::kArmJoints; ++j) {
      const auto& jr = r.joints[static_cast<std::size_t>(j)];
      EXPECT_LE(jr.amplitude_sum(), c.max_amplitude_deg_s + 1e-12);
      EXPECT_GT(jr.amplitude_sum(), 0.0);
      for (const auto& s : jr.sinusoids) {
        EXPECT_GE(s.freq_hz, c.freq_min_hz);
        EXPECT_LT(s.freq_hz, c.freq_max_hz);
        EXPECT_GE(s.phase_rad, 0.0);
        EXPECT_LT(s.phase_rad, 2 * std::numbers::pi);
      }
      // The excursion bound keeps the joint out of its margin (room minus margin minus slack).
      const double room = std::min(c.setup_deg[j] - c.soft_min_deg[j], c.soft_max_deg[j] - c.setup_deg[j]) -
                          c.joint_margin_deg - c.tracking_slack_deg;
      EXPECT_LE(jr.excursion_bound_deg(), room + 1e-9) << "trial " << i << " joint " << j;
      // The plan's commands stay within the bound, and integrating them stays within the excursion bound.
      double q = 0, qmax = 0;
      for (int k = 0; k < c.steps; ++k) {
        const double u = p->commands[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)];
        EXPECT_LE(std::fabs(u), jr.amplitude_sum() + 1e-12);
        q += u * c.dt_us * 1e-6;
        qmax = std::max(qmax, std::fabs(q));
      }
      EXPECT_LE(qmax, jr.excursion_bound_deg() * 1.05 + 0.05) << "trial " << i << " joint " << j;
    }
  }
}

TEST(Generator, StartsFromRest) {
  GeneratorConfig c;
  const auto r = babble::make_reference(c, 7);
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(r.value(j, 0.0), 0.0);
  const auto p = babble::make_plan(c, r);
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(p->commands[0][static_cast<std::size_t>(j)], 0.0);
  // After the fade-in the reference is the plain sum.
  const double t = 1.0;
  double sum = 0;
  for (const auto& s : r.joints[2].sinusoids)
    sum += s.amplitude * std::sin(2 * std::numbers::pi * s.freq_hz * t + s.phase_rad);
  EXPECT_DOUBLE_EQ(r.value(2, t), sum);
}

TEST(Generator, DeterministicInSeedAndIndex) {
  GeneratorConfig c;
  const auto a = babble::make_plan(c, babble::make_reference(c, 42));
  const auto b = babble::make_plan(c, babble::make_reference(c, 42));
  EXPECT_EQ(host::serialize_plan(*a), host::serialize_plan(*b));
  // Another index, another seed: different plans, different trial seeds.
  const auto other = babble::make_plan(c, babble::make_reference(c, 43));
  EXPECT_NE(host::serialize_plan(*a), host::serialize_plan(*other));
  GeneratorConfig c2 = c;
  c2.seed = 2;
  EXPECT_NE(host::serialize_plan(*a),
            host::serialize_plan(*babble::make_plan(c2, babble::make_reference(c2, 42))));
  std::set<std::uint64_t> seeds;
  for (std::uint32_t i = 0; i < 1000; ++i) seeds.insert(babble::trial_seed(1, i));
  EXPECT_EQ(seeds.size(), 1000u);
  // Pinned values: the sequence must not change silently between versions (datasets resume across them).
  EXPECT_EQ(babble::trial_seed(1, 0), babble::make_reference(c, 0).seed);
  const auto r0 = babble::make_reference(c, 0);
  EXPECT_EQ(r0.seed, 3363498033381887526ull);
}

TEST(Generator, VelocityAndTorqueModes) {
  GeneratorConfig c;
  const auto v = babble::make_plan(c, babble::make_reference(c, 3));
  for (auto m : v->modes) EXPECT_EQ(m, plan::JointMode::velocity);

  c.torque_shoulders = true;
  c.max_amplitude_nm = 1.5;
  c.torque_offset_nm = {0.5, -2.0, 0.25};
  const auto r = babble::make_reference(c, 3);
  const auto t = babble::make_plan(c, r);
  for (int j = 0; j < robot::kArmJoints; ++j)
    EXPECT_EQ(t->modes[static_cast<std::size_t>(j)],
              j < 3 ? plan::JointMode::torque : plan::JointMode::velocity);
  for (int j = 0; j < 3; ++j) {
    const auto& jr = r.joints[static_cast<std::size_t>(j)];
    EXPECT_LE(jr.amplitude_sum(), 1.5 + 1e-12);
    EXPECT_EQ(t->commands[0][static_cast<std::size_t>(j)], c.torque_offset_nm[static_cast<std::size_t>(j)]);
    for (int k = 0; k < c.steps; ++k)
      EXPECT_LE(std::fabs(t->commands[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] - jr.offset),
                jr.amplitude_sum() + 1e-12);
  }
  // The velocity joints of the mixed mode are the same draws as in velocity mode (per-joint draw order).
  const auto rv = babble::make_reference(GeneratorConfig{}, 3);
  for (int j = 3; j < 7; ++j)
    EXPECT_EQ(r.joints[static_cast<std::size_t>(j)].sinusoids[0].freq_hz,
              rv.joints[static_cast<std::size_t>(j)].sinusoids[0].freq_hz);
}

TEST(Generator, PlansPassTheControllersChecks) {
  GeneratorConfig c;
  c.max_amplitude_deg_s = 100;
  c.steps = 1000;
  plan::PlanLimits limits;
  limits.max_velocity_deg_s.fill(100);
  limits.max_torque_nm = {8, 8, 8, 8, 2, 2, 2};
  for (std::uint32_t i = 0; i < 20; ++i) {
    const auto p = babble::make_plan(c, babble::make_reference(c, i * 25));
    const auto bytes = host::serialize_plan(*p);
    auto parsed = std::make_unique<plan::Plan>();
    plan::PlanError e;
    ASSERT_TRUE(plan::parse(bytes, *parsed, e)) << e.field << ": " << e.reason;
    ASSERT_TRUE(plan::validate(*parsed, limits, e)) << e.field << ": " << e.reason;
    EXPECT_EQ(parsed->steps, 1000);
    EXPECT_EQ(parsed->model_fingerprint, 0u);
    EXPECT_FALSE(parsed->has_release());
    for (int k = 0; k < parsed->steps; ++k)
      EXPECT_EQ(parsed->predicted_palm[static_cast<std::size_t>(k)], host::kSetupPalm);
  }
}

TEST(Generator, DescriptionRoundTripAndChecks) {
  GeneratorConfig c;
  c.seed = 77;
  c.trials = 123;
  c.steps = 321;
  c.torque_shoulders = true;
  c.torque_offset_nm = {1, 2, 3};
  c.freq_min_hz = 0.25;
  const auto back = babble::parse_description(babble::describe(c));
  EXPECT_EQ(babble::describe(back), babble::describe(c));
  EXPECT_THROW(babble::parse_description("{\"source\":\"lancio-sim-babble\"}"), std::invalid_argument);
  EXPECT_THROW(babble::parse_description("not json"), std::invalid_argument);

  EXPECT_NO_THROW(babble::check(GeneratorConfig{}));
  GeneratorConfig bad;
  bad.freq_min_hz = 3;
  bad.freq_max_hz = 2;
  EXPECT_THROW(babble::check(bad), std::invalid_argument);
  bad = {};
  bad.steps = 1001;
  EXPECT_THROW(babble::check(bad), std::invalid_argument);
  bad = {};
  bad.freq_max_hz = 60;  // above Nyquist of 10 ms
  EXPECT_THROW(babble::check(bad), std::invalid_argument);
}

// `lancio babble --config FILE`: lancio-rt's file, validated as lancio-rt does, and the session's commands
// held to its command limits; both refused before anything connects or is written.
struct BabbleRun {
  host::ExitCode code = host::ExitCode::ok;
  std::string err;
};
BabbleRun babble_with(const std::string& config_text, double amplitude_deg_s) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("lancio-babble-config-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  babble::BabbleArgs a;
  a.session.out = (dir / "never-written.lncd").string();
  a.session.generator.max_amplitude_deg_s = amplitude_deg_s;
  a.quiet = true;
  if (!config_text.empty()) {
    a.config_path = (dir / "rt.toml").string();
    std::ofstream(a.config_path) << config_text;
  }
  host::Endpoint nowhere;
  nowhere.unix_path = (dir / "no.sock").string();
  std::ostringstream out, err;
  BabbleRun r;
  r.code = babble::run_babble(a, nowhere, false, out, err);
  r.err = err.str();
  EXPECT_FALSE(std::filesystem::exists(a.session.out));
  std::filesystem::remove_all(dir);
  return r;
}

TEST(BabbleConfig, ABadConfigFileIsRefusedNamingTheKey) {
  const BabbleRun r = babble_with("[server]\nlisten = \"tcp:0.0.0.0:99999\"\n", 30);
  EXPECT_EQ(r.code, host::ExitCode::refused);
  EXPECT_NE(r.err.find("server.listen"), std::string::npos) << r.err;
}

TEST(BabbleConfig, AmplitudesAboveTheConfiguredCommandLimitsAreRefused) {
  const BabbleRun r = babble_with("[arm]\nmax_velocity_deg_s = [200, 200, 200, 200, 40, 100, 100]\n", 60);
  EXPECT_EQ(r.code, host::ExitCode::usage);
  EXPECT_NE(r.err.find("joint 4's command limit 40 deg/s (arm.max_velocity_deg_s)"), std::string::npos)
      << r.err;
}

}  // namespace
