// Plan format: round trip, CRC, and one refusal per field, each naming the field and changing nothing;
// version 1 (written when no version-2 field is used, and as older writers made it) and version 2 (the
// correction flag).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <vector>

#include "lancio/common/crc32.hpp"
#include "lancio/common/little_endian.hpp"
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
  EXPECT_EQ(bytes.size(), kHeaderBytesV1 + 100 * kBytesPerStep + 4);  // correction automatic: version 1
  EXPECT_EQ(bytes[4], 1);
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
  EXPECT_EQ(back->correction, Correction::automatic);
}

// A version-1 file as writers before the correction flag made it, byte by byte (not through serialize()).
std::vector<std::uint8_t> version1_bytes(int steps, bool release, std::uint64_t fingerprint) {
  std::vector<std::uint8_t> b(kHeaderBytesV1 + steps * kBytesPerStep + 4, 0);
  std::memcpy(b.data(), "LNCP", 4);
  le::put_u16(b.data() + 4, 1);
  le::put_u16(b.data() + 6, static_cast<std::uint16_t>(steps));
  le::put_u32(b.data() + 8, 10000);
  for (int j = 0; j < robot::kArmJoints; ++j) b[12 + j] = 0x02;
  b[19] = release ? 1 : 0;
  le::put_u32(b.data() + 20, release ? static_cast<std::uint32_t>(steps - 1) : 0);
  le::put_u32(b.data() + 24, 460000);
  le::put_u64(b.data() + 28, fingerprint);
  for (int a = 0; a < 3; ++a) le::put_f64(b.data() + 36 + 8 * a, robot::kSetupPalm[a]);
  std::uint8_t* q = b.data() + kHeaderBytesV1;
  for (int k = 0; k < steps; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j, q += 8) le::put_f64(q, 1.0 + j);
  for (int k = 0; k < steps; ++k)
    for (int a = 0; a < 3; ++a, q += 8) le::put_f64(q, robot::kSetupPalm[a]);
  reseal(b);
  return b;
}

TEST(Plan, AVersionOneFileLoadsWithAutomaticCorrection) {
  PlanError error;
  auto reach = std::make_unique<Plan>();
  const auto reach_bytes = version1_bytes(60, false, 0xABCDull);
  ASSERT_TRUE(parse(reach_bytes, *reach, error)) << error.field << ": " << error.reason;
  EXPECT_EQ(reach->correction, Correction::automatic);
  EXPECT_TRUE(reach->may_correct());  // a model's reach
  EXPECT_EQ(reach->commands[59][6], 7.0);
  // Written again it is the same file: an automatic plan is version 1, byte for byte.
  std::vector<std::uint8_t> again(serialized_size(*reach));
  ASSERT_EQ(serialize(*reach, again), again.size());
  EXPECT_EQ(again, reach_bytes);

  auto thr = std::make_unique<Plan>();
  ASSERT_TRUE(parse(version1_bytes(60, true, 0xABCDull), *thr, error)) << error.field << ": " << error.reason;
  EXPECT_FALSE(thr->may_correct());  // a throw: not by default
  auto unmodelled = std::make_unique<Plan>();
  ASSERT_TRUE(parse(version1_bytes(60, false, 0), *unmodelled, error)) << error.field << ": " << error.reason;
  EXPECT_FALSE(unmodelled->may_correct());  // no model predicted its palm
}

TEST(Plan, CorrectionOnOrOffIsVersionTwoAndRoundTrips) {
  for (const Correction c : {Correction::on, Correction::off}) {
    auto plan = sample_plan();  // a throw (release at 80)
    plan->correction = c;
    const auto bytes = bytes_of(*plan);
    EXPECT_EQ(bytes[4], 2);
    EXPECT_EQ(bytes.size(), kHeaderBytes + 100 * kBytesPerStep + 4);
    auto back = std::make_unique<Plan>();
    PlanError error;
    ASSERT_TRUE(parse(bytes, *back, error)) << error.field << ": " << error.reason;
    EXPECT_EQ(back->correction, c);
    EXPECT_EQ(back->may_correct(), c == Correction::on);
    EXPECT_EQ(back->commands[99][6], plan->commands[99][6]);
    EXPECT_EQ(back->predicted_palm[99][1], plan->predicted_palm[99][1]);
    EXPECT_EQ(back->release_step, 80);
  }
}

TEST(Plan, MayCorrectFollowsTheDocumentedRule) {
  Plan p;
  p.steps = 1;
  EXPECT_FALSE(p.may_correct());  // automatic, no model
  p.model_fingerprint = 1;
  EXPECT_TRUE(p.may_correct());  // automatic, a model's reach
  p.release_step = 0;
  EXPECT_FALSE(p.may_correct());  // automatic, a throw
  p.correction = Correction::on;
  EXPECT_TRUE(p.may_correct());
  p.release_step = -1;
  p.correction = Correction::off;
  EXPECT_FALSE(p.may_correct());
}

TEST(Plan, RefusesUnknownVersionTwoFlags) {
  auto plan = sample_plan();
  plan->correction = Correction::off;
  const std::pair<std::uint8_t, std::size_t> bad[] = {{3, 60}, {0x04, 60}, {0x01, 63}};
  for (const auto& [value, offset] : bad) {
    auto bytes = bytes_of(*plan);
    bytes[60] = 0;
    bytes[offset] = value;
    reseal(bytes);
    auto out = std::make_unique<Plan>();
    out->steps = 7;
    PlanError error;
    EXPECT_FALSE(parse(bytes, *out, error)) << int(value) << " at " << offset;
    EXPECT_EQ(error.field, "flags");
    EXPECT_EQ(out->steps, 7);
  }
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
