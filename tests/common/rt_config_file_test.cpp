// lancio::config: lancio-rt's configuration file, loaded and validated once for every binary.
#include "lancio/config/rt_config_file.hpp"

#include <gtest/gtest.h>

#include <string>

#include "config_cases.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::config {
namespace {

TEST(RtConfigFile, TheExampleIsTheDefaults) {
  const RtConfigFile f = load(LANCIO_EXAMPLE_CONFIG);
  const rt::RtConfig d;
  const rt::RtConfig& c = f.controller;
  EXPECT_EQ(c.dt_us, d.dt_us);
  EXPECT_EQ(c.setup_deg, d.setup_deg);
  EXPECT_EQ(c.setup_palm, d.setup_palm);
  EXPECT_EQ(c.soft_min_deg, d.soft_min_deg);
  EXPECT_EQ(c.soft_max_deg, d.soft_max_deg);
  EXPECT_EQ(c.max_velocity_deg_s, d.max_velocity_deg_s);
  EXPECT_EQ(c.max_torque_nm, d.max_torque_nm);
  EXPECT_EQ(c.acceleration_deg_s2, d.acceleration_deg_s2);
  EXPECT_EQ(c.velocity_timeout_ms, d.velocity_timeout_ms);
  EXPECT_EQ(c.hand_open_deg, d.hand_open_deg);
  EXPECT_EQ(c.hand_open_speed_deg_s, d.hand_open_speed_deg_s);
  EXPECT_EQ(c.zone_y_min, d.zone_y_min);
  EXPECT_EQ(c.zone_y_max, d.zone_y_max);
  EXPECT_EQ(c.zone_x_min, d.zone_x_min);
  EXPECT_EQ(c.zone_z_max, d.zone_z_max);
  EXPECT_EQ(c.silence_ticks, d.silence_ticks);
  EXPECT_EQ(c.model_deviation_m, d.model_deviation_m);
  EXPECT_EQ(c.require_tracker, d.require_tracker);
  EXPECT_EQ(c.tracker_silence_ticks, d.tracker_silence_ticks);
  EXPECT_EQ(c.fault_on_error_warning, d.fault_on_error_warning);
  EXPECT_EQ(c.tx_fail_ticks, d.tx_fail_ticks);
  EXPECT_EQ(c.setup_speed_deg_s, d.setup_speed_deg_s);
  EXPECT_EQ(c.settle_tolerance_deg, d.settle_tolerance_deg);
  EXPECT_EQ(c.settle_ticks, d.settle_ticks);
  EXPECT_EQ(c.setup_timeout_s, d.setup_timeout_s);
  EXPECT_EQ(c.configure_timeout_s, d.configure_timeout_s);
  EXPECT_EQ(c.discovery_timeout_ms, d.discovery_timeout_ms);
  EXPECT_EQ(c.discovery_tries, d.discovery_tries);
  EXPECT_EQ(c.check_board_types, d.check_board_types);
  EXPECT_EQ(c.compensation.enabled, d.compensation.enabled);
  EXPECT_EQ(c.compensation.gain_per_s, d.compensation.gain_per_s);
  EXPECT_EQ(c.compensation.max_correction_deg_s, d.compensation.max_correction_deg_s);
  EXPECT_DOUBLE_EQ(c.compensation.deadband_m, d.compensation.deadband_m);
  EXPECT_DOUBLE_EQ(c.compensation.damping_m_per_deg, d.compensation.damping_m_per_deg);
  EXPECT_EQ(c.compensation.jacobian_steps, d.compensation.jacobian_steps);
  EXPECT_DOUBLE_EQ(c.compensation.target_shift_max_m, d.compensation.target_shift_max_m);
  EXPECT_EQ(c.compensation.joint_margin_deg, d.compensation.joint_margin_deg);
  const RtConfigFile defaults;
  EXPECT_EQ(f.bus.can, defaults.bus.can);
  EXPECT_EQ(f.bus.mode, defaults.bus.mode);
  EXPECT_EQ(f.bus.period_ms, defaults.bus.period_ms);
  EXPECT_EQ(f.realtime.priority, defaults.realtime.priority);
  EXPECT_EQ(f.realtime.cpu, defaults.realtime.cpu);
  // The two the example sets for a robot (the built-in defaults are "none").
  EXPECT_EQ(f.server.socket, "/run/lancio/lancio-rt.sock");
  EXPECT_EQ(f.telemetry.file, "/var/lib/lancio/telemetry.bin");
}

TEST(RtConfigFile, TheArmDefaultsAreTheDescription) {
  const rt::RtConfig d;
  EXPECT_EQ(d.max_velocity_deg_s, (robot::PerArmJoint<double>{200, 200, 200, 200, 100, 100, 100}));
  EXPECT_EQ(d.soft_min_deg, (robot::PerArmJoint<double>{-93.5, 11, -30, 17, -58, -78, -18}));
  EXPECT_EQ(d.soft_max_deg, (robot::PerArmJoint<double>{6, 158, 78, 104, 58, 23, 23}));
  EXPECT_EQ(d.setup_palm, robot::kSetupPalm);
  EXPECT_EQ(d.zone_y_min, 0.47);
  EXPECT_EQ(d.zone_y_max, 0.80);
}

TEST(RtConfigFile, ReadsValuesAndKeepsTheDefaultsOfMissingKeys) {
  test::ConfigDir dir("read");
  const auto path = dir.write("values",
                              "[bus]\ncan = \"can1\"\nperiod_ms = 5\n"
                              "[arm]\nmax_velocity_deg_s = [50, 60, 70, 80, 90, 100, 100]\n"
                              "[safety]\nzone_y = [0.5, 0.75]\nsilence_ticks = 4\n");
  const RtConfigFile f = load(path);
  EXPECT_EQ(f.bus.can, "can1");
  EXPECT_EQ(f.bus.period_ms, 5);
  EXPECT_EQ(f.controller.dt_us, 5000u);
  EXPECT_EQ(f.controller.max_velocity_deg_s, (robot::PerArmJoint<double>{50, 60, 70, 80, 90, 100, 100}));
  EXPECT_EQ(f.controller.zone_y_min, 0.5);
  EXPECT_EQ(f.controller.zone_y_max, 0.75);
  EXPECT_EQ(f.controller.silence_ticks, 4);
  EXPECT_EQ(f.controller.setup_deg, robot::kSetupDeg);
  EXPECT_EQ(f.controller.soft_min_deg, robot::kSoftMinDeg);
  EXPECT_EQ(f.bus.mode, "realtime");
  EXPECT_TRUE(f.controller.compensation.enabled);  // the table left out: its defaults
}

TEST(RtConfigFile, ReadsTheCompensationInTheFilesUnits) {
  test::ConfigDir dir("compensation");
  const auto path = dir.write("values",
                              "[compensation]\nenabled = false\ngain_per_s = 4\ndeadband_mm = 1.5\n"
                              "damping_mm_per_deg = 2\njacobian_steps = 5\ntarget_shift_max_mm = 12\n"
                              "joint_margin_deg = 4.5\n"
                              "max_correction_deg_s = [10, 11, 12, 13, 14, 15, 16]\n");
  const rt::CompensationConfig k = load(path).controller.compensation;
  EXPECT_FALSE(k.enabled);
  EXPECT_EQ(k.gain_per_s, 4);
  EXPECT_DOUBLE_EQ(k.deadband_m, 0.0015);
  EXPECT_DOUBLE_EQ(k.damping_m_per_deg, 0.002);
  EXPECT_EQ(k.jacobian_steps, 5);
  EXPECT_DOUBLE_EQ(k.target_shift_max_m, 0.012);
  EXPECT_EQ(k.joint_margin_deg, 4.5);
  EXPECT_EQ(k.max_correction_deg_s, (robot::PerArmJoint<double>{10, 11, 12, 13, 14, 15, 16}));
}

// Each bad file is refused by load() with a ConfigError naming exactly the key (and the file).
TEST(RtConfigFile, RefusesEachBadFileNamingTheKey) {
  test::ConfigDir dir("refused");
  for (const auto& c : test::refused_configs()) {
    SCOPED_TRACE(c.name);
    const std::string path = dir.write(c.name, c.text);
    try {
      (void)load(path);
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const ConfigError& e) {
      EXPECT_EQ(e.key(), c.key) << e.what();
      EXPECT_EQ(e.file(), path);
      EXPECT_FALSE(e.reason().empty());
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    }
  }
}

TEST(RtConfigFile, AcceptsTheGoodFiles) {
  test::ConfigDir dir("accepted");
  for (const auto& c : test::accepted_configs()) {
    SCOPED_TRACE(c.name);
    EXPECT_NO_THROW((void)load(dir.write(c.name, c.text)));
  }
}

TEST(RtConfigFile, AMissingFileIsRefusedNamingIt) {
  try {
    (void)load("/nonexistent/lancio-rt.toml");
    ADD_FAILURE() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.file(), "/nonexistent/lancio-rt.toml");
    EXPECT_NE(e.reason().find("No such file"), std::string::npos) << e.what();
  }
}

// Values set after reading (lancio-rt's flags) go through the same validation.
TEST(RtConfigFile, ValidateChecksValuesSetInMemory) {
  RtConfigFile f;
  EXPECT_NO_THROW(validate(f));
  f.bus.period_ms = 10.0001;
  f.sync_tick();
  try {
    validate(f);
    ADD_FAILURE() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "bus.period_ms");
    EXPECT_EQ(e.file(), "");
  }
  f.bus.period_ms = 4;
  f.sync_tick();
  EXPECT_EQ(f.controller.dt_us, 4000u);
  EXPECT_NO_THROW(validate(f));
  f.bus.period_ms = 5;  // the tick not synced: the two disagree
  EXPECT_THROW(validate(f), ConfigError);
}

TEST(RtConfigFile, TheVelocityCeilingIsTheMotorsNoLoadSpeedWithinWhatTheProtocolEncodes) {
  EXPECT_EQ(max_velocity_ceiling_deg_s(), robot::kNoLoadSpeedDegS);
  // VELOCITY_MOVE: i16 = 2^8 * ticks/s / 1000, so at most 32767 * 1000 / 256 ticks/s = 703 deg/s.
  EXPECT_LT(robot::kNoLoadSpeedDegS, 32767 * 1000.0 / 256 * 360 / 65536);
}

}  // namespace
}  // namespace lancio::config
