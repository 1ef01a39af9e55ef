// (i) Malformed frames (wrong length, unknown command, bad address) are counted and ignored: the sim keeps
// answering and ticking, nothing moves, and its exit summary shows them counted.
#include <gtest/gtest.h>

#include <cstdio>
#include <regex>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

can::Frame frame(std::uint32_t id, std::initializer_list<std::uint8_t> bytes) {
  can::Frame f;
  f.id = id;
  for (auto b : bytes) f.data[f.len++] = b;
  return f;
}

// The number the summary prints after `label` (e.g. "bad_length 3" / "bad length: 3"), or -1.
long counter(const std::string& summary, const std::string& label) {
  std::smatch m;
  const std::regex re(label + R"([^0-9\n]{0,20}?([0-9]+))", std::regex::icase);
  return std::regex_search(summary, m, re) ? std::stol(m[1]) : -1;
}

TEST(HilMalformed, CountedIgnoredAndTheSimKeepsAnswering) {
  Session s(options());
  auto& m = s.m();
  m.tick();
  m.set_mode(3, can::ControlMode::velocity);  // a real command the garbage below must not disturb
  // Wrong length: 3 frames. A VELOCITY_MOVE to joint 3 (board 2, axis 1) cut to 3 bytes; a SET_CONTROL_MODE
  // with a stray byte; a bootloader board info with an extra byte.
  m.send(frame(0x002, {0x80 | 28, 0x00, 0x40}));
  m.send(frame(0x002, {0x80 | 9, 0x02, 0x55}));
  m.send(frame(0x701, {0xFF, 0x00}));
  // Unknown command: 4 frames (cmd 127, 126, 1 and bootloader 0x33).
  m.send(frame(0x001, {0x7F}));
  m.send(frame(0x001, {0x7E, 1, 2, 3}));
  m.send(frame(0x003, {0x01}));
  m.send(frame(0x701, {0x33}));
  // Bad address: 5 frames to boards that do not exist (9, 12, 13), polling and bootloader.
  m.send(frame(0x009, {0x80 | 9, 0x03}));
  m.send(frame(0x00C, {9, 0x02}));
  m.send(frame(0x00D, {28, 0x10, 0x00, 0x01, 0x00}));
  m.send(frame(0x709, {0xFF}));
  m.send(frame(0x70C, {0x04}));

  // Still answering polling requests and ticks.
  for (std::uint8_t b = 1; b <= 8; ++b) EXPECT_TRUE(m.board_info(b).has_value()) << "board " << int(b);
  robot::PerArmJoint<double> q0{};
  for (int j = 0; j < robot::kArmJoints; ++j) q0[j] = m.tick().position(j);
  for (int i = 0; i < 20; ++i) m.tick();
  // Nothing the garbage said happened: joint 3 got no velocity, no mode changed.
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_NEAR(m.state().position(j), q0[j], 0.2) << "joint " << j;
  EXPECT_EQ(m.get_control_mode(2), can::ControlMode::position);
  EXPECT_EQ(m.get_control_mode(3), can::ControlMode::velocity);
  // A good command after the garbage still works.
  const double q3 = m.state().position(3);
  for (int i = 0; i < 30; ++i) {
    m.velocity_move(3, 10.0, 200.0);
    m.tick();
  }
  EXPECT_GT(m.state().position(3) - q3, 2.0);

  EXPECT_EQ(s.sim->stop(), 0);
  const std::string out = s.sim->output();
  std::printf("sim output:\n%s\n", out.c_str());
  EXPECT_EQ(counter(out, "bad.length"), 3) << out;
  EXPECT_EQ(counter(out, "unknown.command"), 4) << out;
  EXPECT_EQ(counter(out, "bad.address"), 5) << out;
}

}  // namespace
}  // namespace lancio::hil::test
