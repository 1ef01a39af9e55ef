// rt_core: online error compensation (Compensator in the Controller's tick) on the fake robot with a linear
// arm (palm = SETUP + offset + A (q - setup)) and a NARX that predicts a linear arm
// (tests/common/linear_model.hpp): which plans are corrected, that the correction removes the error open loop
// leaves, the deadband, the limits, and that the supervisor's limits apply to the corrected commands.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>

#include "lancio/rt/compensator.hpp"
#include "rig.hpp"

using namespace lancio;
using lancio::test::Rig;

namespace {

using Matrix = std::array<std::array<double, robot::kArmJoints>, 3>;

double distance(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

// A reach-like plan: joints 0 and 3 move at a few deg/s, the others hold; its predicted palm is the model's.
std::unique_ptr<plan::Plan> reach_plan(const model::Model& m, int steps = 100) {
  auto p = std::make_unique<plan::Plan>();
  p->steps = static_cast<std::uint16_t>(steps);
  for (int k = 0; k < steps; ++k) {
    p->commands[k].fill(0.0);
    p->commands[k][0] = 8.0 * std::sin(M_PI * k / steps);
    p->commands[k][3] = -6.0 * std::sin(M_PI * k / steps);
  }
  test::predict_plan(*p, m);
  p->target = p->predicted_palm[steps - 1];
  return p;
}

struct Arm {
  Matrix model_a = test::arm_palm_per_deg();
  Matrix true_a = test::arm_palm_per_deg();
  std::array<double, 3> offset{};
};

// Runs the plan on a linear arm; returns the palm after its last step (the tracker's reading then), and
// leaves the rig holding.
std::array<double, 3> run(Rig& rig, const plan::Plan& p, const model::Model& m, const Arm& arm,
                          std::vector<rt::TelemetryRecord>* records = nullptr) {
  rig.robot->palm_from_joints_ = true;
  rig.robot->palm_per_deg_ = arm.true_a;
  rig.robot->palm_offset_ = arm.offset;
  rig.robot->step(0);
  EXPECT_TRUE(rig.upload(p, &m).accepted);
  EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
  for (int i = 0; i < 3000 && rig.c->state() == rt::State::running; ++i) {
    (void)rig.c->tick(rig.now);
    rig.robot->step(0.01);
    rig.now += 10000000;
    rt::TelemetryRecord r;
    while (rig.telemetry->pop(r)) {
      rig.last = r;
      if (records && r.plan_step >= 0) records->push_back(r);
    }
  }
  EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  return rig.robot->palm_;
}

TEST(Compensation, RemovesTheErrorOpenLoopLeaves) {
  Arm arm;
  arm.offset = {0.004, -0.003, 0.002};  // the arm is off where it starts (as lancio-sim's icub joint offsets)
  for (auto& row : arm.true_a)
    for (double& v : row) v *= 1.25;  // and moves 25 % more than the model thinks
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = reach_plan(m);
  const auto& planned = p->predicted_palm[p->steps - 1];

  Rig open;
  open.to_ready();
  p->correction = plan::Correction::off;
  const double open_error = distance(run(open, *p, m, arm), planned);

  Rig closed;
  closed.to_ready();
  p->correction = plan::Correction::automatic;  // a model's reach: corrected
  std::vector<rt::TelemetryRecord> records;
  const double closed_error = distance(run(closed, *p, m, arm, &records), planned);

  std::printf("  final palm error: open loop %.2f mm, corrected %.2f mm\n", open_error * 1e3,
              closed_error * 1e3);
  EXPECT_GT(open_error, 0.005);
  EXPECT_LT(closed_error, 0.001);
  ASSERT_EQ(records.size(), p->steps);
  for (const auto& r : records) {
    EXPECT_TRUE(r.flags & rt::telemetry_flags::corrected);
    // What went out is the plan's command plus the recorded correction.
    for (int j = 0; j < robot::kArmJoints; ++j)
      EXPECT_NEAR(r.commands[j], p->commands[r.plan_step][j] + r.correction[j], 1e-12) << r.plan_step;
    // The in-loop model stepped on the plan's commands: it predicted the plan's palm, correction or not.
    if (r.plan_step > 0) {
      EXPECT_LT(distance(r.predicted_palm, p->predicted_palm[r.plan_step - 1]), 1e-12) << r.plan_step;
    }
  }
  EXPECT_GT(std::fabs(records.front().correction[0]) + std::fabs(records.front().correction[1]), 0.1);
}

TEST(Compensation, AThrowIsNotCorrectedUnlessItsPlanSaysSo) {
  Arm arm;
  arm.offset = {0.004, -0.003, 0.002};
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = reach_plan(m);
  p->release_step = 90;  // a throw
  Rig rig;
  rig.to_ready();
  std::vector<rt::TelemetryRecord> records;
  (void)run(rig, *p, m, arm, &records);
  ASSERT_FALSE(records.empty());
  for (const auto& r : records) {
    EXPECT_FALSE(r.flags & rt::telemetry_flags::corrected);
    EXPECT_TRUE(std::isnan(r.correction[0]));
    EXPECT_EQ(r.commands, p->commands[r.plan_step]);
  }
  EXPECT_FALSE(rig.c->compensating());

  p->correction = plan::Correction::on;  // the designer decided
  records.clear();
  (void)run(rig, *p, m, arm, &records);
  EXPECT_TRUE(rig.c->compensating());
  EXPECT_TRUE(records.back().flags & rt::telemetry_flags::corrected);
}

TEST(Compensation, OffInTheConfigurationOrWithoutTheModel) {
  Arm arm;
  arm.offset = {0.004, -0.003, 0.002};
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = reach_plan(m, 40);
  rt::RtConfig cfg;
  cfg.compensation.enabled = false;
  Rig rig(cfg);
  rig.to_ready();
  std::vector<rt::TelemetryRecord> records;
  (void)run(rig, *p, m, arm, &records);
  EXPECT_FALSE(rig.c->compensating());
  for (const auto& r : records) EXPECT_FALSE(r.flags & rt::telemetry_flags::corrected);

  // Without its model a plan cannot be corrected: automatic runs uncorrected, on is refused at upload.
  Rig bare;
  bare.to_ready();
  ASSERT_TRUE(bare.upload(*p).accepted);
  ASSERT_TRUE(bare.request(rt::RequestType::start).accepted);
  EXPECT_FALSE(bare.c->compensating());
  bare.ticks(300);
  p->correction = plan::Correction::on;
  const rt::Response up = bare.upload(*p);
  EXPECT_FALSE(up.accepted);
  EXPECT_NE(std::string(up.reason).find("correction on"), std::string::npos) << up.reason;
  EXPECT_NE(std::string(up.reason).find("model"), std::string::npos) << up.reason;
}

TEST(Compensation, NothingInsideTheDeadband) {
  Arm arm;
  arm.offset = {0.0003, 0, 0};  // 0.3 mm: inside the default 0.5 mm
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = reach_plan(m, 40);
  Rig rig;
  rig.to_ready();
  std::vector<rt::TelemetryRecord> records;
  (void)run(rig, *p, m, arm, &records);
  ASSERT_EQ(records.size(), 40u);
  for (const auto& r : records) {
    EXPECT_TRUE(r.flags & rt::telemetry_flags::corrected);
    for (double c : r.correction) EXPECT_EQ(c, 0.0);
  }
}

TEST(Compensation, TheCorrectionStaysWithinItsLimitAndTheCommandLimit) {
  model::Model m;
  const Arm arm0;
  test::make_linear_model(m, arm0.model_a);
  auto p = reach_plan(m, 60);
  for (int k = 0; k < 60; ++k) p->commands[k][1] = 199.0;  // joint 1 one deg/s below its 200 deg/s limit
  test::predict_plan(*p, m);
  rt::RtConfig cfg;
  cfg.compensation.max_correction_deg_s.fill(5.0);
  cfg.model_deviation_m = 0;  // off: the offset below is larger than the deviation check allows
  // A 10 cm offset (never corrected within the plan at 5 deg/s) on the side that makes the correction raise
  // joint 1 (asked of the compensator itself).
  rt::Compensator probe;
  probe.configure(cfg);
  Arm arm;
  const double side = probe.resolved_rate(arm.model_a, {-0.1, 0, 0})[1] > 0 ? 1.0 : -1.0;
  arm.offset = {0.1 * side, 0, 0};
  Rig rig(cfg);
  // The arm is there from the start: a 10 cm jump of the palm later would be an implausible reading.
  rig.robot->palm_from_joints_ = true;
  rig.robot->palm_per_deg_ = arm.true_a;
  rig.robot->palm_offset_ = arm.offset;
  rig.to_ready();
  std::vector<rt::TelemetryRecord> records;
  (void)run(rig, *p, m, arm, &records);
  ASSERT_EQ(records.size(), 60u);
  int at_command_limit = 0;
  for (const auto& r : records) {
    EXPECT_TRUE(r.flags & rt::telemetry_flags::correction_limited) << r.plan_step;
    for (int j = 0; j < robot::kArmJoints; ++j) {
      EXPECT_LE(std::fabs(r.correction[j]), 5.0 + 1e-12) << j;
      EXPECT_LE(std::fabs(r.commands[j]), cfg.max_velocity_deg_s[j]) << j;
    }
    if (r.commands[1] == 200.0) ++at_command_limit;
  }
  EXPECT_GT(at_command_limit, 30);  // the correction was cut at the command limit, and nothing faulted
  EXPECT_FALSE(rig.c->supervisor().faulted());
}

// The supervisor checks what the correction made: a correction that carries a joint past its soft limit
// latches joint_limit exactly as a plan's own command would.
TEST(Compensation, TheSupervisorsLimitsApplyToTheCorrectedCommands) {
  Arm arm;
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = std::make_unique<plan::Plan>();
  p->steps = 200;  // holds still: the plan alone never moves a joint
  test::predict_plan(*p, m);
  p->target = p->predicted_palm[199];
  arm.offset = {-0.02, 0, 0};  // to correct it the arm must move
  rt::RtConfig cfg;
  cfg.model_deviation_m = 0;              // off: this test is about the joint limit
  cfg.compensation.joint_margin_deg = 0;  // the correction may go right up to it
  // Which way does the correction move joint 0? Ask the compensator itself, then put the soft limit 1 deg
  // away on that side.
  rt::Compensator probe;
  probe.configure(cfg);
  const auto dq = probe.resolved_rate(arm.model_a, {-arm.offset[0], -arm.offset[1], -arm.offset[2]});
  ASSERT_GT(std::fabs(dq[0]), 0.05);  // joint 0 takes part in it (only its sign matters here)
  if (dq[0] > 0)
    cfg.soft_max_deg[0] = cfg.setup_deg[0] + 1.0;
  else
    cfg.soft_min_deg[0] = cfg.setup_deg[0] - 1.0;
  Rig rig(cfg);
  rig.to_ready();
  rig.robot->palm_from_joints_ = true;
  rig.robot->palm_per_deg_ = arm.true_a;
  rig.robot->palm_offset_ = arm.offset;
  ASSERT_TRUE(rig.upload(*p, &m).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  for (int i = 0; i < 600 && rig.c->state() == rt::State::running; ++i) rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::fault);
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::joint_limit)
      << rig.c->supervisor().fault().reason;

  // With a margin (the default 3 deg) the correction leaves that joint alone so near its limit: the others
  // correct the palm, and the plan ends.
  rt::RtConfig margin = cfg;
  margin.compensation.joint_margin_deg = rt::CompensationConfig{}.joint_margin_deg;
  Rig kept(margin);
  kept.to_ready();
  kept.robot->palm_from_joints_ = true;
  kept.robot->palm_per_deg_ = arm.true_a;
  kept.robot->palm_offset_ = arm.offset;
  ASSERT_TRUE(kept.upload(*p, &m).accepted);
  ASSERT_TRUE(kept.request(rt::RequestType::start).accepted);
  for (int i = 0; i < 600 && kept.c->state() == rt::State::running; ++i) kept.tick();
  EXPECT_EQ(kept.c->state(), rt::State::holding) << kept.c->supervisor().fault().reason;
  EXPECT_NEAR(kept.robot->q_[0], cfg.setup_deg[0], 0.01);  // unmoved (to the encoder tick of the hold)
  EXPECT_LT(distance(kept.robot->palm_, p->predicted_palm[199]), 0.001);  // corrected all the same

  // The same plan uncorrected holds still and ends.
  p->correction = plan::Correction::off;
  Rig still(cfg);
  still.to_ready();
  still.robot->palm_from_joints_ = true;
  still.robot->palm_per_deg_ = arm.true_a;
  still.robot->palm_offset_ = arm.offset;
  ASSERT_TRUE(still.upload(*p, &m).accepted);
  ASSERT_TRUE(still.request(rt::RequestType::start).accepted);
  for (int i = 0; i < 600 && still.c->state() == rt::State::running; ++i) still.tick();
  EXPECT_EQ(still.c->state(), rt::State::holding) << still.c->supervisor().fault().reason;
}

// A reach is steered onto its target, not only along its prediction: the planner's shortfall (its predicted
// final palm is 7.8 mm from the target) is corrected too, unless target_shift_max_mm is 0.
TEST(Compensation, AReachEndsAtItsTarget) {
  Arm arm;
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = reach_plan(m);
  const auto predicted_end = p->predicted_palm[p->steps - 1];
  p->target = {predicted_end[0] + 0.006, predicted_end[1] - 0.004, predicted_end[2] + 0.003};
  Rig rig;
  rig.to_ready();
  std::vector<rt::TelemetryRecord> records;
  const double to_target = distance(run(rig, *p, m, arm, &records), p->target);
  EXPECT_LT(to_target, 0.001);
  // The recorded reference starts at the setup palm and moves onto the target.
  ASSERT_EQ(records.size(), p->steps);
  EXPECT_LT(distance(records.front().reference, robot::kSetupPalm), 1e-12);
  EXPECT_LT(distance(records.back().reference, p->target), 0.0005);

  rt::RtConfig no_shift;
  no_shift.compensation.target_shift_max_m = 0;
  Rig plain(no_shift);
  plain.to_ready();
  const auto end = run(plain, *p, m, arm);
  EXPECT_LT(distance(end, predicted_end), 0.001);
  EXPECT_GT(distance(end, p->target), 0.007);
  std::printf("  to the target: %.2f mm with the shift, %.2f mm without\n", to_target * 1e3,
              distance(end, p->target) * 1e3);
}

TEST(Compensator, TheReferenceRampsOntoTheTargetWithinItsCap) {
  rt::RtConfig cfg;
  cfg.compensation.target_shift_max_m = 0.01;
  rt::Compensator c;
  c.configure(cfg);
  plan::Plan p;
  p.steps = 100;
  for (int k = 0; k < 100; ++k) p.predicted_palm[k] = {0.1 + 0.001 * k, 0.6, 0.3};
  p.target = {p.predicted_palm[99][0] + 0.03, 0.6, 0.3};  // 3 cm beyond: cut to 1 cm
  EXPECT_EQ(c.reference(p, 0), cfg.setup_palm);
  EXPECT_NEAR(c.reference(p, 50)[0], p.predicted_palm[49][0] + 0.005, 1e-12);  // half way: half the shift
  EXPECT_NEAR(c.reference(p, 100)[0], p.predicted_palm[99][0] + 0.01, 1e-12);
  // 5 % of the way: the minimum-jerk ramp is at 0.05^3 (10 - 0.75 + 0.015) = 1.158125e-3.
  EXPECT_NEAR(c.reference(p, 5)[0], p.predicted_palm[4][0] + 0.01 * 1.158125e-3, 1e-12);
  p.release_step = 90;  // a throw's target is where the ball lands: no shift
  EXPECT_EQ(c.reference(p, 100), p.predicted_palm[99]);
}

// While a plan is corrected the deviation check holds the measured palm to the reference: a model 50 % off
// and an arm 4 mm off stop the open-loop run for model deviation (1 cm here), not the corrected one.
TEST(Compensation, TheDeviationCheckHoldsTheArmToTheReference) {
  Arm arm;
  arm.offset = {0.004, 0, 0};
  for (auto& row : arm.true_a)
    for (double& v : row) v *= 1.5;
  model::Model m;
  test::make_linear_model(m, arm.model_a);
  auto p = reach_plan(m, 150);
  for (int k = 0; k < 150; ++k) p->commands[k][0] *= 3;
  test::predict_plan(*p, m);
  p->target = p->predicted_palm[149];
  rt::RtConfig cfg;
  cfg.model_deviation_m = 0.01;
  for (const auto c : {plan::Correction::off, plan::Correction::automatic}) {
    p->correction = c;
    Rig rig(cfg);
    rig.to_ready();
    rig.robot->palm_from_joints_ = true;
    rig.robot->palm_per_deg_ = arm.true_a;
    rig.robot->palm_offset_ = arm.offset;
    ASSERT_TRUE(rig.upload(*p, &m).accepted);
    ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
    for (int i = 0; i < 1000 && rig.c->state() == rt::State::running; ++i) rig.tick();
    if (c == plan::Correction::off) {
      EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::model_deviation);
    } else {
      EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
    }
  }
}

TEST(Compensator, DampedLeastSquaresSolvesTheErrorThroughTheJacobian) {
  rt::RtConfig cfg;
  cfg.compensation.gain_per_s = 1.0;
  cfg.compensation.damping_m_per_deg = 1e-6;  // almost no damping: J dq = error
  rt::Compensator c;
  c.configure(cfg);
  const auto a = test::arm_palm_per_deg();
  const std::array<double, 3> e = {0.002, -0.001, 0.003};
  const auto dq = c.resolved_rate(a, e);
  for (int r = 0; r < 3; ++r) {
    double y = 0;
    for (int j = 0; j < robot::kArmJoints; ++j) y += a[r][j] * dq[j];
    EXPECT_NEAR(y, e[r], 1e-8);
  }
  // Heavy damping shrinks it.
  cfg.compensation.damping_m_per_deg = 0.05;
  c.configure(cfg);
  const auto damped = c.resolved_rate(a, e);
  double n0 = 0, n1 = 0;
  for (int j = 0; j < robot::kArmJoints; ++j) n0 += dq[j] * dq[j], n1 += damped[j] * damped[j];
  EXPECT_LT(n1, 0.1 * n0);
}

}  // namespace
