// Plan format: round trip, CRC, and one refusal per field, each naming the field and changing nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <vector>

#include "lancio/common/crc32.hpp"
#include "lancio/common/plan.hpp"

namespace lancio::plan {
namespace {

std::unique_ptr<Plan> sample_plan(int steps = 100) {
  auto plan = std::make_unique<Plan>();
  plan->steps = static_cast<std::uint16_t>(steps);
  plan->modes[0] = JointMode::torque;
  for (int k = 0; k < steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j) plan->commands[k][j] = 0.5 * j + 0.01 * k;
    plan->predicted_palm[k] = {0.1141, 0.5582 + 0.0001 * k, 0.2639};
  }
  plan->target = {0.2, 0.6, 0.3};
  plan->release_step = 80;
  plan->model_fingerprint = 0x1122334455667788ull;
  return plan;
}

std::vector<std::uint8_t> bytes_of(const Plan& plan) {
  std::vector<std::uint8_t> bytes(serialized_size(plan));
  EXPECT_EQ(serialize(plan, bytes), bytes.size());
  return bytes;
}

// Rewrites the trailing CRC after a deliberate edit, so the check under test is the field's own.
void reseal(std::vector<std::uint8_t>& bytes) {
  const std::uint32_t crc = crc32(std::span<const std::uint8_t>(bytes.data(), bytes.size() - 4));
  for (int i = 0; i < 4; ++i) bytes[bytes.size() - 4 + i] = static_cast<std::uint8_t>(crc >> (8 * i));
}

TEST(Crc32, MatchesTheStandardCheckValue) {
  const char* text = "123456789";  // the CRC-32/ISO-HDLC check value is 0xCBF43926
  EXPECT_EQ(crc32(std::span(reinterpret_cast<const std::uint8_t*>(text), 9)), 0xCBF43926u);
}

TEST(Plan, RoundTripKeepsEveryField) {
  const auto plan = sample_plan();
  const auto bytes = bytes_of(*plan);
  EXPECT_EQ(bytes.size(), kHeaderBytes + 100 * kBytesPerStep + 4);
  auto back = std::make_unique<Plan>();
  PlanError error;
  ASSERT_TRUE(parse(bytes, *back, error)) << error.field << ": " << error.reason;
  EXPECT_EQ(back->steps, 100);
  EXPECT_EQ(back->modes[0], JointMode::torque);
  EXPECT_EQ(back->modes[1], JointMode::velocity);
  EXPECT_EQ(back->release_step, 80);
  EXPECT_EQ(back->hand_open_lead_us, kDefaultLeadUs);
  EXPECT_EQ(back->model_fingerprint, 0x1122334455667788ull);
  EXPECT_EQ(back->commands[99][6], plan->commands[99][6]);
  EXPECT_EQ(back->predicted_palm[42][1], plan->predicted_palm[42][1]);
  EXPECT_EQ(back->target, plan->target);
}

struct Refusal {
  const char* name;
  std::size_t offset;  // byte to overwrite
  std::uint8_t value;
  bool reseal;
  const char* field;
};

TEST(Plan, RefusesEachBadFieldByNameAndLeavesTheOutputUntouched) {
  const auto plan = sample_plan();
  const Refusal cases[] = {
      {"magic", 0, 'X', true, "magic"},
      {"version", 4, 9, true, "version"},
      {"mode", 12 + 3, 0x07, true, "modes"},
      {"has_release", 19, 2, true, "has_release"},
      {"release beyond steps", 21, 0x10, true, "release_step"},
      {"flipped payload byte", 200, 0x5A, false, "crc"},
  };
  for (const auto& c : cases) {
    auto bytes = bytes_of(*plan);
    bytes[c.offset] = c.value;
    if (c.reseal) reseal(bytes);
    auto out = std::make_unique<Plan>();
    out->steps = 7;  // a marker: parse must not touch out on failure
    PlanError error;
    EXPECT_FALSE(parse(bytes, *out, error)) << c.name;
    EXPECT_EQ(error.field, c.field) << c.name;
    EXPECT_FALSE(error.reason.empty()) << c.name;
    EXPECT_EQ(out->steps, 7) << c.name;
  }
}

TEST(Plan, RefusesWrongSizesAndNonFiniteNumbers) {
  auto plan = sample_plan();
  auto bytes = bytes_of(*plan);
  PlanError error;
  auto out = std::make_unique<Plan>();
  EXPECT_FALSE(parse(std::span(bytes.data(), bytes.size() - 1), *out, error));
  EXPECT_EQ(error.field, "size");
  EXPECT_FALSE(parse(std::span(bytes.data(), 10), *out, error));
  EXPECT_EQ(error.field, "size");

  plan->commands[12][3] = std::nan("");
  bytes = bytes_of(*plan);
  EXPECT_FALSE(parse(bytes, *out, error));
  EXPECT_EQ(error.field, "commands");
  EXPECT_EQ(error.index, 12);
  EXPECT_EQ(error.joint, 3);

  plan = sample_plan();
  plan->release_step = 20;  // 20 - round(0.46 s / 10 ms) < 0: the hand would open before the start
  bytes = bytes_of(*plan);
  EXPECT_FALSE(parse(bytes, *out, error));
  EXPECT_EQ(error.field, "hand_open_lead_us");
}

TEST(Plan, ValidateChecksCommandBoundsAndTheSafetyZone) {
  auto plan = sample_plan();
  PlanLimits limits;
  limits.max_velocity_deg_s.fill(50.0);
  limits.max_torque_nm.fill(1.0);
  PlanError error;
  EXPECT_TRUE(validate(*plan, limits, error)) << error.field << ": " << error.reason;

  plan->commands[5][0] = 1.5;  // joint 0 is in torque mode: above 1 Nm
  EXPECT_FALSE(validate(*plan, limits, error));
  EXPECT_EQ(error.field, "commands");
  EXPECT_EQ(error.index, 5);
  EXPECT_EQ(error.joint, 0);

  plan = sample_plan();
  plan->predicted_palm[30][1] = 0.45;  // below the workbench limit Y >= 0.47 m
  EXPECT_FALSE(validate(*plan, limits, error));
  EXPECT_EQ(error.field, "predicted_palm");
  EXPECT_EQ(error.index, 30);

  plan = sample_plan();
  plan->dt_us = 20000;
  EXPECT_FALSE(validate(*plan, limits, error));
  EXPECT_EQ(error.field, "dt_us");
}

}  // namespace
}  // namespace lancio::plan
