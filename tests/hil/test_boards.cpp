// (a) Every board 1..8 answers board info with its type: 1-2 BLL (4), 3-8 4DC (3).
#include <gtest/gtest.h>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

TEST(HilBoards, EveryBoardAnswersBoardInfoWithItsType) {
  Session s(options());
  const auto found = s.m().discover();
  ASSERT_EQ(found.size(), 8u) << "boards that answered: " << found.size();
  for (std::uint8_t b = 1; b <= 8; ++b) {
    const auto& info = s.m().boards()[b];
    ASSERT_TRUE(info.has_value()) << "board " << int(b) << " did not answer";
    EXPECT_EQ(info->board, b);
    EXPECT_EQ(static_cast<int>(info->type), b <= 2 ? 4 : 3) << "board " << int(b);
    EXPECT_EQ(info->type, can::expected_board_type(b));
  }
  // Ping, GET_CONTROL_MODE and GET_ENCODER_POSITION are polling requests too: answered at once, no TICK.
  for (std::uint8_t b = 1; b <= 8; ++b) EXPECT_TRUE(s.m().ping(b)) << "board " << int(b) << " ping";
  for (int j = 0; j < can::kAllJoints; ++j) {
    const auto mode = s.m().get_control_mode(j);
    ASSERT_TRUE(mode.has_value()) << "joint " << j;
    EXPECT_EQ(*mode, can::ControlMode::position)
        << "joint " << j << " should start holding the setup posture";
  }
  // The encoder reply agrees with the POSITION frames of the next tick (nothing moves while holding).
  robot::PerArmJoint<double> encoder{};
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const auto enc = s.m().get_encoder_position(j);
    ASSERT_TRUE(enc.has_value()) << "joint " << j;
    encoder[j] = enc->first;
  }
  const auto& st = s.m().tick();
  EXPECT_EQ(st.position_frames, 8);
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_NEAR(st.position(j), encoder[j], 0.2) << "joint " << j;
  // A board that does not exist stays silent.
  EXPECT_FALSE(s.m().board_info(9, std::chrono::milliseconds(100)).has_value());
}

}  // namespace
}  // namespace lancio::hil::test
