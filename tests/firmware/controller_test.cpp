// rt_core: discovery, configuration, setup, plan execution, hand-open timing, mailbox, every fault.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "rig.hpp"

using namespace lancio;
using lancio::test::make_plan;
using lancio::test::Rig;

namespace {

void expect_fault(Rig& rig, rt::FaultCode code) {
  EXPECT_EQ(rig.c->state(), rt::State::fault);
  EXPECT_EQ(rig.c->supervisor().fault().code, code) << rig.c->supervisor().fault().reason;
  EXPECT_GT(std::strlen(rig.c->supervisor().fault().reason), 0u);
  // Refuses plans and starts until reset.
  const rt::Response up = rig.upload(make_plan(50));
  EXPECT_FALSE(up.accepted);
  EXPECT_NE(std::string(up.reason).find("reset first"), std::string::npos)
      << up.reason << " / " << rig.c->supervisor().fault().reason;
  EXPECT_NE(rig.store->acquire_staged(), nullptr);  // the staged slot is free again
  rig.store->release_staged();
  EXPECT_FALSE(rig.request(rt::RequestType::start).accepted);
  EXPECT_EQ(rig.request(rt::RequestType::status).status.fault, code);
}

// Starts a plan and runs into its execution, then returns with the robot mid-plan.
void start_plan(Rig& rig, const plan::Plan& p, const model::Model* m = nullptr) {
  ASSERT_TRUE(rig.upload(p, m).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.run_until_execute();
  rig.ticks(3);
}

// The fault reaction went out in the very tick it latched: zero velocity to every velocity joint.
void expect_zero_velocity_sent(Rig& rig) {
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(rig.robot->last_velocity_raw_[j], 0) << "joint " << j;
}

// Moves the fake robot's joint to `deg` at a speed a joint can have (1 deg per tick), ticking the loop, until
// there or a fault latched. A jump there at once would be an implausible reading (dropped, counted).
void drift_joint(Rig& rig, int j, double deg) {
  while (std::fabs(rig.robot->q_[j] - deg) > 1.0 && !rig.c->supervisor().faulted()) {
    rig.robot->q_[j] += rig.robot->q_[j] < deg ? 1.0 : -1.0;
    rig.robot->step(0);
    rig.tick();
  }
  rig.robot->q_[j] = deg;
}
// Likewise the palm (1 cm per tick: 1 m/s).
void drift_palm(Rig& rig, int axis, double m) {
  while (std::fabs(rig.robot->palm_[axis] - m) > 0.01 && !rig.c->supervisor().faulted()) {
    rig.robot->palm_[axis] += rig.robot->palm_[axis] < m ? 0.01 : -0.01;
    rig.tick();
  }
  rig.robot->palm_[axis] = m;
}

}  // namespace

TEST(Discovery, FindsEightBoards) {
  Rig rig;
  char why[256];
  ASSERT_TRUE(rig.c->discover(why).ok()) << why;
  EXPECT_TRUE(rig.c->boards().board(8).discovered);
}

TEST(Discovery, MissingBoardIsNamed) {
  Rig rig;
  rig.robot->answers_discovery_[2] = false;
  char why[256];
  EXPECT_FALSE(rig.c->discover(why).ok());
  EXPECT_NE(std::string(why).find("board 3 (4DC, joints 4-5) did not answer"), std::string::npos) << why;
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::discovery);
}

TEST(Discovery, WrongBoardTypeIsNamed) {
  Rig rig;
  rig.robot->types_[1] = can::BoardType::dc4;
  char why[256];
  EXPECT_FALSE(rig.c->discover(why).ok());
  EXPECT_NE(std::string(why).find("board 2 answered as 4DC (type 3), expected BLL (type 4)"),
            std::string::npos)
      << why;
}

// The core reads no clock: discovery's deadlines and the CAN log's stamps are the caller's clocks'. Here a
// fake steady clock that jumps 2 ms at every read and a fake wall clock that counts its reads.
namespace fake_clock {
std::int64_t steady = 0;
std::int64_t wall_reads = 0;
std::int64_t steady_ns() {
  return steady += 2000000;
}
std::int64_t wall_ns() {
  return 1700000000000000000 + ++wall_reads;
}
}  // namespace fake_clock

TEST(Clocks, DiscoveryWaitsOnTheCallersClock) {
  // Board 3 never answers: each try lasts discovery_timeout_ms on the caller's clock, whatever real time
  // passes.
  auto robot = std::make_unique<test::FakeRobot>();
  robot->answers_discovery_[2] = false;
  auto store = std::make_unique<rt::PlanStore>();
  rt::RtConfig config;
  config.discovery_timeout_ms = 1000;
  config.foreign_master_listen_ms = 1000;
  rt::Controller c(*robot, *store, nullptr, nullptr, nullptr, {&fake_clock::steady_ns, &fake_clock::wall_ns});
  c.configure(config);
  fake_clock::steady = 0;
  char why[256];
  EXPECT_FALSE(c.discover(why).ok());
  EXPECT_NE(std::string(why).find("board 3 (4DC, joints 4-5) did not answer"), std::string::npos) << why;
  // 1 s of listening and discovery_tries x 1 s of waiting, in 2 ms reads.
  EXPECT_GE(fake_clock::steady, std::int64_t{1000000000} * (1 + config.discovery_tries));
}

TEST(Clocks, CanLogIsStampedWithTheCallersWallClock) {
  auto robot = std::make_unique<test::FakeRobot>();
  auto store = std::make_unique<rt::PlanStore>();
  auto can_log = std::make_unique<rt::CanLogRing>();
  rt::Controller c(*robot, *store, nullptr, nullptr, can_log.get(),
                   {&fake_clock::steady_ns, &fake_clock::wall_ns});
  rt::RtConfig config;
  config.discovery_timeout_ms = 5;
  config.foreign_master_listen_ms = 5;
  c.configure(config);
  char why[256];
  ASSERT_TRUE(c.discover(why).ok()) << why;
  ASSERT_TRUE(c.begin(0).ok());
  robot->step(0.01);
  (void)c.tick(10000000);
  rt::CanLogEntry e;
  std::size_t sent = 0, received = 0;
  while (can_log->pop(e)) {
    EXPECT_GT(e.timestamp_ns, 1700000000000000000) << "frame 0x" << std::hex << e.frame.id;
    EXPECT_LE(e.timestamp_ns, 1700000000000000000 + fake_clock::wall_reads);
    ++(e.sent ? sent : received);
  }
  EXPECT_GT(sent, 8u);  // the board-info requests, the configuration
  EXPECT_GT(received,
            16u);  // the replies, one period's POSITION and STATUS (the fake bus gives no kernel stamp)
}

TEST(Lifecycle, ConfiguresAndHoldsAtSetup) {
  Rig rig;
  char why[256];
  ASSERT_TRUE(rig.c->discover(why).ok());
  rig.robot->clear_sent();
  ASSERT_TRUE(rig.c->begin(0).ok());
  EXPECT_EQ(rig.robot->count_sent<can::SetVelTimeout>(), 7);
  EXPECT_EQ(rig.robot->count_sent<can::SetBcastPolicy>(), 8);
  EXPECT_EQ(rig.robot->count_sent<can::SetControlMode>(), 16);
  EXPECT_EQ(rig.robot->count_sent<can::SetMinPosition>(), 7);
  EXPECT_EQ(rig.c->state(), rt::State::configuring);
  rig.robot->q_[3] = 40;  // the arm is away from setup: the start-up move brings it there
  rig.robot->step(0.01);
  for (int i = 0; i < 500 && rig.c->state() != rt::State::ready; ++i) rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::ready);
  EXPECT_NEAR(rig.robot->q_[3], 50, 0.5);
}

TEST(Lifecycle, ConfigurationFailureNamesTheBoard) {
  Rig rig;
  rig.robot->report_mode_override_ = true;
  rig.robot->override_board_ = 6;
  char why[256];
  ASSERT_TRUE(rig.c->discover(why).ok());
  ASSERT_TRUE(rig.c->begin(0).ok());
  rig.robot->step(0.01);
  rig.ticks(200);
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::configuration);
  EXPECT_NE(std::string(rig.c->supervisor().fault().reason).find("board 6"), std::string::npos);
}

TEST(Executor, RunsAPlanWithHandOpenAndHolds) {
  Rig rig;
  rig.to_ready();
  plan::Plan p = make_plan(120, 80);
  p.modes[5] = plan::JointMode::torque;
  for (int k = 0; k < 120; ++k) p.commands[k][5] = 0.25;
  ASSERT_TRUE(rig.upload(p).accepted);
  EXPECT_TRUE(rig.store->has_active());
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  EXPECT_EQ(rig.c->state(), rt::State::running);
  rig.run_until_execute();
  // Hand-open step: release 80 - round(0.46 s / 10 ms) = 34.
  EXPECT_EQ(rig.c->executor().hand_open_step(), 34);
  int hand_open_step = -1, steps_seen = rig.last.plan_step == 0 ? 1 : 0;  // step 0 goes out as it settles
  for (int i = 0; i < 200 && rig.c->state() == rt::State::running; ++i) {
    const auto before = rig.robot->position_moves_hand_;
    rig.tick();
    if (rig.last.plan_step >= 0) {
      ++steps_seen;
      // The commands of this step went out as VELOCITY_MOVE raw values / SET_DESIRED_TORQUE.
      const int k = rig.last.plan_step;
      EXPECT_EQ(rig.robot->last_velocity_raw_[0],
                can::velocity_move_raw(p.commands[k][0] * can::kTicksPerDegree));
      EXPECT_EQ(rig.robot->last_torque_raw_[5], can::torque_raw(5, 0.25));
      EXPECT_EQ(rig.robot->modes_[5], can::ControlMode::torque);
    }
    if (rig.last.flags & rt::telemetry_flags::hand_open_sent) {
      hand_open_step = rig.last.plan_step;
      EXPECT_EQ(rig.robot->position_moves_hand_ - before, 9u);  // joints 7..15
      EXPECT_NEAR(can::ticks_to_degrees(can::degrees_to_ticks(10)), 10, 0.01);
    }
  }
  EXPECT_EQ(steps_seen, 120);
  EXPECT_EQ(hand_open_step, 34);
  EXPECT_EQ(rig.c->state(), rt::State::holding);
  EXPECT_EQ(rig.c->phase(), rt::Phase::final_hold);
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(rig.robot->modes_[j], can::ControlMode::position);
  for (int j = 8; j < 16; ++j) EXPECT_NEAR(rig.robot->target_[j], 10, 0.01);
  // A second run is accepted from holding; its setup move closes the hand first (the next ball is put in it)
  // and the plan starts only once the hand is closed.
  const auto hand_moves = rig.robot->position_moves_hand_;
  EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
  EXPECT_EQ(rig.robot->position_moves_hand_ - hand_moves, 9u);
  const rt::RtConfig cfg;
  for (int h = 0; h < 9; ++h)
    EXPECT_NEAR(rig.robot->target_[7 + h], cfg.hand_closed_deg[h], 0.01) << "hand joint " << h;
  rig.run_until_execute();
  for (int h = 0; h < 9; ++h)
    EXPECT_NEAR(rig.robot->q_[7 + h], cfg.hand_closed_deg[h], cfg.settle_tolerance_deg)
        << "closed before the plan";
  EXPECT_FALSE(rig.c->executor().hand_open());
}

TEST(Executor, APlanAfterOneWithoutReleaseLeavesTheHandAlone) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(30));
  for (int i = 0; i < 100 && rig.c->state() == rt::State::running; ++i) rig.tick();
  const auto hand_moves = rig.robot->position_moves_hand_;
  EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
  EXPECT_EQ(rig.robot->position_moves_hand_, hand_moves);
}

// bus.sim_reset (HIL): every start sends SIM_RESET first (variant: the plan's fingerprint folded to 32 bits),
// then a setup move made from the setup posture: the same frames whatever the arm did before. The readings'
// jump back to the start posture is no implausible reading, and the plan runs.
TEST(Executor, SimResetStartsEveryPlanWithTheSameFrames) {
  auto start_frames = [](bool aborted_far_away) {
    rt::RtConfig cfg;
    cfg.sim_reset = true;
    Rig rig(cfg);
    rig.to_ready();
    start_plan(rig, make_plan(200, 150, 30));
    for (int i = 0; i < (aborted_far_away ? 150 : 20); ++i) rig.tick();
    EXPECT_TRUE(rig.request(rt::RequestType::abort).accepted);
    rig.ticks(5);
    EXPECT_GT(std::fabs(rig.robot->q_[0] - rig.robot->start_q_[0]), 0.5) << "the arm left the setup posture";
    rig.robot->clear_sent();
    EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
    const auto sent = rig.robot->sent();
    std::vector<can::Frame> frames(sent.begin(), sent.end());
    rig.run_until_execute();
    EXPECT_EQ(rig.robot->sim_resets_, 2u);
    EXPECT_EQ(rig.robot->last_sim_reset_variant_, 42u);  // the rig's fingerprint 42, folded
    for (int i = 0; i < 300 && rig.c->state() == rt::State::running; ++i) rig.tick();
    EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
    return frames;
  };
  const auto a = start_frames(false), b = start_frames(true);
  ASSERT_FALSE(a.empty());
  EXPECT_EQ(a.front().id, can::kSimResetId);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(a[i] == b[i]) << "frame " << i;
  for (const auto& f : a) {
    const auto m = can::decode(f);
    ASSERT_TRUE(m.ok());
    EXPECT_FALSE(std::holds_alternative<can::VelocityMove>(m.value())) << "every joint is in position mode";
  }
}

TEST(Executor, WithoutSimResetNoSimResetGoesOut) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(30));
  for (int i = 0; i < 100 && rig.c->state() == rt::State::running; ++i) rig.tick();
  EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
  EXPECT_EQ(rig.robot->sim_resets_, 0u);
  EXPECT_EQ(rig.robot->count_sent<can::SimResetFrame>(), 0);
}

TEST(Executor, AbortHolds) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(200));
  EXPECT_TRUE(rig.request(rt::RequestType::abort).accepted);
  EXPECT_EQ(rig.c->state(), rt::State::holding);
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(rig.robot->modes_[j], can::ControlMode::position);
}

TEST(Mailbox, RefusedUploadLeavesActivePlanAndFreesSlot) {
  Rig rig;
  rig.to_ready();
  ASSERT_TRUE(rig.upload(make_plan(50)).accepted);
  plan::Plan bad = make_plan(60);
  bad.commands[12][3] = 500;  // beyond 200 deg/s
  const rt::Response r = rig.upload(bad);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(std::string(r.reason).find("commands"), std::string::npos) << r.reason;
  EXPECT_EQ(rig.store->active().plan.steps, 50);
  EXPECT_EQ(r.status.plan_steps, 50);
  rt::LoadedPlan* slot = rig.store->acquire_staged();
  EXPECT_NE(slot, nullptr);
  EXPECT_EQ(rig.store->acquire_staged(), nullptr);  // acquired once only
  rig.store->release_staged();
}

TEST(Mailbox, UploadOfAnUnpreparedSlotIsRefused) {
  // The loop binds nothing itself: a slot filled without prepare_upload (or refilled after it) is refused,
  // and the active plan stays.
  Rig rig;
  rig.to_ready();
  ASSERT_TRUE(rig.upload(make_plan(50)).accepted);
  rt::LoadedPlan* slot = rig.store->acquire_staged();
  ASSERT_NE(slot, nullptr);
  slot->plan = make_plan(60);
  const rt::Response r = rig.request(rt::RequestType::upload);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(std::string(r.reason).find("not prepared"), std::string::npos) << r.reason;
  EXPECT_EQ(rig.store->active().plan.steps, 50);
  // A slot prepared once and acquired again is unprepared until prepare_upload sees it again.
  slot = rig.store->acquire_staged();
  ASSERT_NE(slot, nullptr);
  rt::prepare_upload(*slot, rig.config.plan_limits());
  rig.store->release_staged();
  slot = rig.store->acquire_staged();
  ASSERT_NE(slot, nullptr);
  EXPECT_FALSE(rig.request(rt::RequestType::upload).accepted);
}

TEST(Mailbox, ARefusedModelLeavesTheActivePlansModelBound) {
  // The predictor is bound in the staged slot: a model refused at upload does not unbind the active plan's.
  Rig rig;
  rig.to_ready();
  auto m = std::make_unique<model::Model>();
  test::make_constant_model(*m, robot::kSetupPalm);
  plan::Plan p = make_plan(100);
  p.model_fingerprint = model::fingerprint(*m);
  ASSERT_TRUE(rig.upload(p, m.get()).accepted);
  auto bad = std::make_unique<model::Model>(*m);
  bad->weights[0] = std::nan("");  // refused by the kernel's configure (and without a fingerprint: 0)
  plan::Plan q = make_plan(100);
  q.model_fingerprint = model::fingerprint(*bad);
  ASSERT_EQ(q.model_fingerprint, 0u);
  const rt::Response r = rig.upload(q, bad.get());
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(std::string(r.reason).find("plan refused: model"), std::string::npos) << r.reason;
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.run_until_execute();
  rig.ticks(3);
  EXPECT_TRUE(rig.last.flags &
              rt::telemetry_flags::predicted_valid);  // the active plan's model still predicts
}

TEST(Mailbox, UploadRefusedWhileRunningAndOnePending) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  EXPECT_FALSE(rig.upload(make_plan(20)).accepted);
  EXPECT_TRUE(rig.mailbox->post({rt::RequestType::status, 1}));
  EXPECT_FALSE(rig.mailbox->post({rt::RequestType::status, 2}));  // one in flight
  rig.tick();
  rt::Response resp;
  EXPECT_TRUE(rig.mailbox->take_response(resp));
  EXPECT_EQ(resp.id, 1u);
  EXPECT_EQ(resp.status.state, rt::State::running);
}

TEST(Mailbox, ModelFingerprintMustMatch) {
  Rig rig;
  rig.to_ready();
  model::Model m;
  test::make_constant_model(m, robot::kSetupPalm);
  plan::Plan p = make_plan(50);
  p.model_fingerprint = model::fingerprint(m) ^ 1;
  EXPECT_FALSE(rig.upload(p, &m).accepted);
  p.model_fingerprint = model::fingerprint(m);
  EXPECT_TRUE(rig.upload(p, &m).accepted);
}

// ---- every fault ---------------------------------------------------------------------------------------

TEST(Faults, JointLimit) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_joint(rig, 3, 105);  // soft max 104
  rig.robot->step(0);
  rig.tick();
  expect_fault(rig, rt::FaultCode::joint_limit);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, AJointStoppedPastItsLimitIsBroughtBackByTheNextSetupMove) {
  // A joint that faults at speed stops a little past its soft limit. A reset must not re-latch the fault
  // while the arm holds there, or nothing could bring it back: the next plan's setup move does.
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_joint(rig, 3, 105);  // soft max 104, stop 106
  rig.robot->step(0);
  rig.tick();
  expect_fault(rig, rt::FaultCode::joint_limit);
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(100);
  ASSERT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  EXPECT_FALSE(rig.c->supervisor().faulted());
  start_plan(rig, make_plan(100));
  int last_step = -1;
  for (int i = 0; i < 2000 && rig.c->state() == rt::State::running; ++i) {
    rig.tick();
    last_step = std::max(last_step, rig.last.plan_step);
  }
  EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  EXPECT_FALSE(rig.c->supervisor().faulted()) << rig.c->supervisor().fault().reason;
  EXPECT_LT(rig.robot->q_[3], 104.0);
  EXPECT_EQ(last_step, 99);  // the plan ran to its end
}

TEST(Faults, ARecoveringJointThatMovesFurtherOutFaultsAgain) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_joint(rig, 3, 105);
  rig.robot->step(0);
  rig.tick();
  expect_fault(rig, rt::FaultCode::joint_limit);
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(30);
  ASSERT_FALSE(rig.c->supervisor().faulted());
  rig.robot->q_[3] = rig.robot->target_[3] = 105.3;  // within the reading tolerance: still recovering
  rig.ticks(5);
  ASSERT_FALSE(rig.c->supervisor().faulted()) << rig.c->supervisor().fault().reason;
  rig.robot->q_[3] = rig.robot->target_[3] = 105.8;  // further out
  rig.ticks(5);
  expect_fault(rig, rt::FaultCode::joint_limit);
  EXPECT_NE(std::string(rig.c->supervisor().fault().reason).find("further outside"), std::string::npos)
      << rig.c->supervisor().fault().reason;
}

TEST(Faults, AJointReadBeyondItsStopStaysAFaultAfterReset) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_joint(rig, 3, 110);  // the stop is at 106: not a joint that overshot
  rig.robot->q_[3] = rig.robot->target_[3] = 110;
  rig.robot->step(0);
  rig.tick();
  expect_fault(rig, rt::FaultCode::joint_limit);
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(30);
  expect_fault(rig, rt::FaultCode::joint_limit);
}

TEST(Faults, CommandLimitIsCheckedBeforeSending) {
  rt::RtConfig cfg;
  Rig rig(cfg);
  rig.to_ready();
  plan::Plan p = make_plan(300, -1, 5);
  ASSERT_TRUE(rig.upload(p).accepted);
  // The plan passed validation; a plan corrupted in memory afterwards is still caught per tick.
  rig.store->active_mutable().plan.commands[5][2] = 1000;
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.run_until_execute();
  for (int i = 0; i < 10 && rig.c->state() == rt::State::running; ++i) rig.tick();
  EXPECT_NE(rig.robot->last_velocity_raw_[2], can::velocity_move_raw(1000 * can::kTicksPerDegree));
  expect_fault(rig, rt::FaultCode::command_limit);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, SafetyZoneMeasured) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_palm(rig, 1, 0.40);
  rig.ticks(2);
  expect_fault(rig, rt::FaultCode::safety_zone_measured);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, ArmHeldOutsideTheZoneCanBeResetAndBroughtBack) {
  // After a zone fault the arm is held where it stopped, just outside the zone. A reset must not re-latch the
  // fault on the measured palm, or the arm could never be brought back by the next plan's setup move.
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_palm(rig, 1, 0.40);
  rig.ticks(2);
  expect_fault(rig, rt::FaultCode::safety_zone_measured);
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(20);
  EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  EXPECT_FALSE(rig.c->supervisor().faulted());
  EXPECT_TRUE(rig.upload(make_plan(50)).accepted);
  EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::running);
  EXPECT_EQ(rig.c->executor().phase(), rt::Phase::setup_move);
}

TEST(Faults, SafetyZonePredictedByTheModel) {
  Rig rig;
  rig.to_ready();
  model::Model m;
  test::make_constant_model(m, {0.1141, 0.30, 0.2639});  // below the zone
  plan::Plan p = make_plan(300);
  p.model_fingerprint = model::fingerprint(m);
  ASSERT_TRUE(rig.upload(p, &m).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  for (int i = 0; i < 1000 && rig.c->state() == rt::State::running; ++i) rig.tick();
  expect_fault(rig, rt::FaultCode::safety_zone_predicted);
  EXPECT_EQ(rig.last.plan_step, -1);  // the step's commands never went out
  expect_zero_velocity_sent(rig);
}

TEST(Faults, SafetyZonePredictedByThePlan) {
  Rig rig;
  rig.to_ready();
  ASSERT_TRUE(rig.upload(make_plan(300)).accepted);
  rig.store->active_mutable().plan.predicted_palm[4] = {0.1, 0.9, 0.2};  // corrupted after validation
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.run_until_execute();
  rig.ticks(6);
  expect_fault(rig, rt::FaultCode::safety_zone_predicted);
}

TEST(Faults, BoardSilence) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->muted_[4] = true;  // board 5: its frames of this tick still arrive, then none
  rig.ticks(3);
  EXPECT_EQ(rig.c->state(), rt::State::running);  // 2 ticks without: not yet
  rig.tick();
  expect_fault(rig, rt::FaultCode::board_silent);
  EXPECT_NE(std::string(rig.c->supervisor().fault().reason).find("board 5"), std::string::npos);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, CanErrorFrame) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->push_error_frame(0x004, 0x20);  // controller: TX error-passive
  rig.tick();
  expect_fault(rig, rt::FaultCode::can_error);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, LostArbitrationAloneIsNoFault) {
  Rig rig;
  rig.to_ready();
  rig.robot->push_error_frame(0x002);
  rig.ticks(2);
  EXPECT_EQ(rig.c->state(), rt::State::ready);
}

TEST(Faults, BusOff) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->push_error_frame(0x040);
  rig.tick();
  expect_fault(rig, rt::FaultCode::bus_off);
}

TEST(Faults, ABoardThatReportsBusOffOnceAndFallsSilentIsBusOff) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->can_status_ = 0x07;  // one last STATUS saying bus-off, then nothing (as lancio-sim --bus-off-at)
  rig.robot->step(0);
  rig.robot->muted_.fill(true);
  rig.ticks(4);
  expect_fault(rig, rt::FaultCode::bus_off);
  EXPECT_NE(std::string(rig.c->supervisor().fault().reason).find("reported its CAN controller bus-off"),
            std::string::npos);
}

TEST(Faults, BoardReportsBusOff) {
  Rig rig;
  rig.to_ready();
  rig.robot->can_status_ = 0x04;
  rig.ticks(3);  // two STATUS frames saying so
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::bus_off);
}

TEST(Faults, InterfaceDown) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->receive_error_ = Errc::interface_down;
  rig.tick();
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::interface_down);
  rig.robot->receive_error_ = Errc::ok;
  expect_fault(rig, rt::FaultCode::interface_down);
}

TEST(Faults, SendFailuresBecomeCanError) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->send_error_ = Errc::would_block;
  rig.ticks(5);
  rig.robot->send_error_ = Errc::ok;
  expect_fault(rig, rt::FaultCode::can_error);
}

TEST(Faults, ModelDeviation) {
  Rig rig;
  rig.to_ready();
  model::Model m;
  test::make_constant_model(m, {0.1141 + 0.08, 0.5582, 0.2639});  // in the zone, 8 cm off the measured palm
  plan::Plan p = make_plan(300);
  p.model_fingerprint = model::fingerprint(m);
  // Uncorrected: the measured palm is held to the in-loop model's prediction (a corrected plan is held to the
  // reference its correction steers to: compensation_test.cpp).
  p.correction = plan::Correction::off;
  ASSERT_TRUE(rig.upload(p, &m).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.run_until_execute();
  rig.ticks(2);
  expect_fault(rig, rt::FaultCode::model_deviation);
}

TEST(Faults, ModelWithinThresholdRunsAndRecordsPredictions) {
  Rig rig;
  rig.to_ready();
  model::Model m;
  test::make_constant_model(m, {0.1141 + 0.01, 0.5582, 0.2639});
  plan::Plan p = make_plan(100);
  p.model_fingerprint = model::fingerprint(m);
  ASSERT_TRUE(rig.upload(p, &m).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.run_until_execute();
  rig.ticks(3);
  EXPECT_TRUE(rig.last.flags & rt::telemetry_flags::predicted_valid);
  EXPECT_NEAR(rig.last.predicted_palm[0], 0.1241, 1e-9);
  EXPECT_NEAR(rig.last.measured_palm[0], 0.1141, 1e-4);
  EXPECT_NEAR(rig.last.plan_palm[1], 0.5582, 1e-9);
  for (int i = 0; i < 200 && rig.c->state() == rt::State::running; ++i) rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::holding);
}

TEST(Faults, BoardFault) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->fault_bits_[4] = 0x01;
  rig.ticks(2);  // one STATUS with the fault: not yet (a single STATUS may be a corrupted one)
  EXPECT_EQ(rig.c->state(), rt::State::running);
  rig.tick();  // the board's next STATUS confirms it
  expect_fault(rig, rt::FaultCode::board_fault);
}

TEST(Faults, SetupTimeout) {
  rt::RtConfig cfg;
  cfg.setup_timeout_s = 1;
  Rig rig(cfg);
  rig.to_ready();
  drift_joint(rig, 0, -40);  // away from setup, and stuck
  rig.robot->frozen_ = true;
  ASSERT_TRUE(rig.upload(make_plan(50)).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.ticks(150);
  expect_fault(rig, rt::FaultCode::setup_timeout);
}

TEST(Faults, TrackerSilentDuringPlan) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->tracker_on_ = false;
  rig.ticks(12);
  expect_fault(rig, rt::FaultCode::tracker_silent);
}

TEST(Faults, LockstepTimeoutFromTheApp) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.c->latch_fault(rt::FaultCode::lockstep_timeout, "no TICK_DONE for tick 9 within 1000 ms");
  rig.tick();
  expect_fault(rig, rt::FaultCode::lockstep_timeout);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, TorqueJointsHoldPositionOnFault) {
  Rig rig;
  rig.to_ready();
  plan::Plan p = make_plan(300);
  p.modes[6] = plan::JointMode::torque;
  for (int k = 0; k < 300; ++k) p.commands[k][6] = 0.1;
  start_plan(rig, p);
  EXPECT_EQ(rig.robot->modes_[6], can::ControlMode::torque);
  drift_palm(rig, 1, 0.9);
  rig.ticks(2);
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::safety_zone_measured);
  EXPECT_EQ(rig.robot->modes_[6], can::ControlMode::position);
  EXPECT_EQ(rig.robot->modes_[0], can::ControlMode::velocity);
  expect_zero_velocity_sent(rig);
}

TEST(Faults, ResetClearsAndAcceptsPlansAgain) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->muted_[0] = true;
  rig.ticks(4);
  ASSERT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::board_silent);
  rig.robot->muted_[0] = false;
  const rt::Response r = rig.request(rt::RequestType::reset);
  EXPECT_TRUE(r.accepted);
  rig.ticks(20);
  EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  EXPECT_TRUE(rig.upload(make_plan(50)).accepted);
  EXPECT_TRUE(rig.request(rt::RequestType::start).accepted);
}

TEST(Faults, FirstFaultWins) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_palm(rig, 1, 0.3);
  rig.robot->muted_[7] = true;
  rig.ticks(6);
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::safety_zone_measured);
  EXPECT_GT(rig.c->supervisor().later_faults(), 0u);
}

TEST(Lifecycle, SafeStopHolds) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  ASSERT_TRUE(rig.c->safe_stop().ok());
  EXPECT_EQ(rig.c->state(), rt::State::stopped);
  for (int j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(rig.robot->modes_[j], can::ControlMode::position);
  expect_zero_velocity_sent(rig);
}

TEST(Supervisor, CommandLimitsCatchNaN) {
  rt::Supervisor s;
  s.configure({});
  robot::PerArmJoint<double> u{};
  robot::PerArmJoint<plan::JointMode> modes{};
  modes.fill(plan::JointMode::velocity);
  EXPECT_TRUE(s.check_commands(u, modes, 1));
  u[3] = std::nan("");
  EXPECT_FALSE(s.check_commands(u, modes, 2));
  EXPECT_EQ(s.fault().code, rt::FaultCode::command_limit);
}

TEST(Supervisor, ZoneTreatsNaNAsOutside) {
  rt::Supervisor s;
  s.configure({});
  EXPECT_TRUE(s.check_predicted({0.1, 0.5, 0.2}, "model", 1));
  EXPECT_FALSE(s.check_predicted({0.1, std::nan(""), 0.2}, "model", 2));
}

// ---- plausibility of readings
// ------------------------------------------------------------------------------

TEST(Plausibility, ABitFlippedPositionIsDroppedAndCounted) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  const double before = rig.c->boards().joint(1).position_deg;
  rig.robot->push_position(1, 1, 92190.0);  // joint 1 (board 1 axis 1), one corrupted frame
  rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::running) << rig.c->supervisor().fault().reason;
  EXPECT_NEAR(rig.c->boards().joint(1).position_deg, before, 1.0);  // the next real frame, not 92190
  EXPECT_EQ(rig.c->boards().plausibility().implausible_joint, 1u);
  EXPECT_TRUE(rig.last.flags & rt::telemetry_flags::reading_dropped);
  EXPECT_EQ(rig.request(rt::RequestType::status).status.implausible_joint, 1u);
  rig.ticks(5);
  EXPECT_FALSE(rig.last.flags & rt::telemetry_flags::reading_dropped);
  for (int i = 0; i < 400 && rig.c->state() == rt::State::running; ++i) rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
}

TEST(Plausibility, PersistentGarbageLatchesImplausibleReading) {
  rt::RtConfig cfg;
  cfg.implausible_readings = 4;
  Rig rig(cfg);
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->muted_[1] = true;  // board 2 sends garbage instead of its positions from now on
  for (int i = 0; i < 3; ++i) {
    rig.robot->push_position(2, 0, 500.0 + 100 * i);  // joint 2, a new wild value every tick
    rig.tick();
  }
  EXPECT_EQ(rig.c->state(), rt::State::running);  // 3 in a row: dropped
  rig.robot->push_position(2, 0, 900.0);
  rig.tick();
  expect_fault(rig, rt::FaultCode::implausible_reading);
  const std::string why = rig.c->supervisor().fault().reason;
  EXPECT_NE(why.find("joint 2: 4 implausible positions in a row"), std::string::npos) << why;
  expect_zero_velocity_sent(rig);
}

TEST(Plausibility, AFirstReadingThatIsGarbageDoesNotStick) {
  Rig rig;
  char why[256];
  ASSERT_TRUE(rig.c->discover(why).ok()) << why;
  ASSERT_TRUE(rig.c->begin(0).ok());
  rig.robot->push_position(3, 1, -7000.0);  // joint 5's very first reading is corrupted
  rig.robot->step(0.01);
  for (int i = 0; i < 500 && rig.c->state() != rt::State::ready; ++i) rig.tick();
  ASSERT_EQ(rig.c->state(), rt::State::ready) << rig.c->supervisor().fault().reason;
  EXPECT_NEAR(rig.c->boards().joint(5).position_deg, 0.0, 0.5);
}

TEST(Plausibility, PalmJumpIsDroppedAndPersistentJumpsLatch) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  // One PALM frame 30 cm off (a bit flip in y): dropped, no safety-zone fault.
  rig.robot->push(can::encode(
      can::PalmFrame{can::palm_units(0.1141), can::palm_units(0.2582), can::palm_units(0.2639), 0}));
  rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::running) << rig.c->supervisor().fault().reason;
  EXPECT_EQ(rig.c->boards().plausibility().implausible_palm, 1u);
  EXPECT_NEAR(rig.c->boards().palm()[1], 0.5582, 1e-3);
  // The palm teleports and stays there: 3 implausible readings in a row (the tick after this one is the
  // first).
  rig.robot->palm_[1] = 1.2;
  rig.ticks(3);
  EXPECT_EQ(rig.c->state(), rt::State::running);
  rig.tick();
  expect_fault(rig, rt::FaultCode::implausible_reading);
  EXPECT_NE(std::string(rig.c->supervisor().fault().reason).find("PALM"), std::string::npos);
}

TEST(Plausibility, ASingleStatusWithFaultBitsIsNotABoardFault) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  can::StatusFrame s;
  s.board = 3;
  s.axis[0] = {0x40, can::ControlMode::velocity};  // a flipped fault bit
  s.axis[1] = {0, can::ControlMode::velocity};
  rig.robot->push(can::encode(s));
  rig.ticks(3);
  EXPECT_EQ(rig.c->state(), rt::State::running) << rig.c->supervisor().fault().reason;
  EXPECT_EQ(rig.c->boards().plausibility().unconfirmed_status, 1u);
  // A board whose STATUS frames keep contradicting each other (its positions still plausible):
  // implausible_reading.
  rig.robot->muted_[2] = true;
  for (int i = 0; i < 2; ++i) {
    rig.robot->push_position(3, 0, rig.robot->q_[4]);
    s.axis[0].fault = static_cast<std::uint8_t>(1u << i);
    rig.robot->push(can::encode(s));
    s.axis[0].fault = static_cast<std::uint8_t>(0x10u << i);
    rig.robot->push(can::encode(s));
    rig.tick();
  }
  expect_fault(rig, rt::FaultCode::implausible_reading);
  EXPECT_NE(std::string(rig.c->supervisor().fault().reason).find("board 3"), std::string::npos);
}

TEST(Plausibility, AResetRelearnsWhereTheArmIs) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->muted_[0] = true;
  rig.ticks(4);
  ASSERT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::board_silent);
  // While the fault is latched the arm is put elsewhere (moved by hand, a board restarted): its readings
  // jump.
  rig.robot->muted_[0] = false;
  // (Jumps beyond 2 x 200 deg/s x the 50 ms since the last reading.)
  rig.robot->q_[0] = rig.robot->target_[0] = -70;
  rig.robot->q_[1] = rig.robot->target_[1] = 75;
  rig.ticks(5);
  EXPECT_GT(rig.c->boards().plausibility().implausible_joint, 0u);
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(20);
  ASSERT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  EXPECT_NEAR(rig.c->boards().joint(0).position_deg, -70, 0.1);
  EXPECT_NEAR(rig.c->boards().joint(1).position_deg, 75, 0.1);
  start_plan(rig, make_plan(50));  // the setup move brings it back
}

// ---- another bus master
// ------------------------------------------------------------------------------------

TEST(ForeignMaster, ATickOnTheBusBeforeDiscoveryRefusesTheStart) {
  rt::RtConfig cfg;
  cfg.foreign_master_listen_ms = 20;
  Rig rig(cfg);
  rig.robot->push(can::encode(can::TickFrame{812, 10000}));  // another lancio-rt in lockstep
  char why[512];
  EXPECT_FALSE(rig.c->discover(why).ok());
  EXPECT_NE(std::string(why).find("another bus master is driving this bus: received TICK (0x601)"),
            std::string::npos)
      << why;
  EXPECT_NE(std::string(why).find("before discovery"), std::string::npos) << why;
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::foreign_master);
  EXPECT_EQ(rig.robot->count_sent<can::BoardInfoRequest>(), 0);  // nothing of ours went out
}

TEST(ForeignMaster, ACommandFromAnotherMasterLatchesWhileRunning) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->push(
      can::encode(can::SetControlMode{{3, 0}, can::ControlMode::position}));  // from address 0, not us
  rig.tick();
  expect_fault(rig, rt::FaultCode::foreign_master);
  const std::string why = rig.c->supervisor().fault().reason;
  EXPECT_NE(why.find("another bus master: received command 9 to board 3 (0x003)"), std::string::npos) << why;
  EXPECT_EQ(rig.request(rt::RequestType::status).status.foreign_frames, 1u);
  expect_zero_velocity_sent(rig);
}

// ---- the boards' real modes
// ----------------------------------------------------------------------------------

TEST(Modes, AfterAFaultAndAResetEveryCommandMatchesTheBoardsModes) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  drift_joint(rig, 3, 105);  // beyond its soft limit (104), and it stays there
  rig.robot->step(0);
  rig.tick();
  ASSERT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::joint_limit);
  EXPECT_EQ(rig.robot->wrong_mode_, 0u);
  // The reset puts every board in position mode. The joint is still beyond its limit: the fault comes back if
  // it moves further out (here: someone pushes it), and that fault's reaction must not send velocity commands
  // to boards now in position mode.
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(30);
  ASSERT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  rig.robot->q_[3] = rig.robot->target_[3] = 105.8;
  rig.ticks(5);
  EXPECT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::joint_limit)
      << rig.c->supervisor().fault().reason;
  EXPECT_EQ(rig.robot->wrong_mode_, 0u) << "commands sent that do not match the boards' modes";
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(30);
  ASSERT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  start_plan(rig, make_plan(100));  // its setup move brings the joint back inside
  for (int i = 0; i < 200 && rig.c->state() == rt::State::running; ++i) rig.tick();
  EXPECT_EQ(rig.c->state(), rt::State::holding) << rig.c->supervisor().fault().reason;
  EXPECT_EQ(rig.robot->wrong_mode_, 0u) << "commands sent that do not match the boards' modes";
}

TEST(Modes, BoardsRestartedDuringAFaultGetNoVelocityCommands) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  rig.robot->muted_[0] = true;
  rig.ticks(4);
  ASSERT_EQ(rig.c->supervisor().fault().code, rt::FaultCode::board_silent);
  // The boards restart (a new lancio-sim, a power cycle): position mode, holding where they are.
  rig.robot->muted_[0] = false;
  for (int j = 0; j < 16; ++j) {
    rig.robot->modes_[j] = can::ControlMode::position;
    rig.robot->target_[j] = rig.robot->q_[j];
  }
  const auto before = rig.robot->wrong_mode_;
  rig.ticks(2);  // until their STATUS is confirmed, the fault reaction still sends zero velocity (ignored)
  const auto settled = rig.robot->wrong_mode_;
  EXPECT_LE(settled - before, 14u);
  rig.ticks(50);
  EXPECT_EQ(rig.robot->wrong_mode_, settled) << "zero-velocity commands to boards that report position mode";
  EXPECT_TRUE(rig.request(rt::RequestType::reset).accepted);
  rig.ticks(20);
  start_plan(rig, make_plan(50));
  EXPECT_EQ(rig.robot->wrong_mode_, settled);
}

TEST(Modes, ALostModeSwitchIsSentAgain) {
  Rig rig;
  rig.to_ready();
  ASSERT_TRUE(rig.upload(make_plan(200)).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  rig.robot->lose_command_ = can::Command::set_control_mode;
  rig.robot->lose_joint_ = 2;
  rig.robot->lose_count_ = 1;
  rig.run_until_execute();  // the switch of joint 2 to velocity mode is lost on the way
  rig.tick();
  EXPECT_EQ(rig.robot->lose_count_, 0);
  EXPECT_EQ(rig.robot->modes_[2], can::ControlMode::position);
  rig.ticks(rig.config.resend_after_ticks + 5);
  EXPECT_EQ(rig.robot->modes_[2], can::ControlMode::velocity);
  EXPECT_GE(rig.c->executor().resent(), 1u);
  EXPECT_EQ(rig.request(rt::RequestType::status).status.resent_commands, rig.c->executor().resent());
}

TEST(Modes, ALostSetupMoveIsSentAgain) {
  rt::RtConfig cfg;
  cfg.setup_timeout_s = 5;
  Rig rig(cfg);
  rig.to_ready();
  drift_joint(rig, 1, 40);  // away from setup (30)
  rig.robot->lose_command_ = can::Command::position_move;
  rig.robot->lose_joint_ = 1;
  rig.robot->lose_count_ = 1;
  ASSERT_TRUE(rig.upload(make_plan(50)).accepted);
  ASSERT_TRUE(rig.request(rt::RequestType::start).accepted);
  EXPECT_EQ(rig.robot->lose_count_, 0);  // its POSITION_MOVE to the setup posture was lost
  for (int i = 0; i < 600 && rig.c->phase() != rt::Phase::execute && !rig.c->supervisor().faulted(); ++i)
    rig.tick();
  EXPECT_EQ(rig.c->phase(), rt::Phase::execute) << rig.c->supervisor().fault().reason;
  EXPECT_GE(rig.c->executor().resent(), 1u);
}

// ---- abort
// ---------------------------------------------------------------------------------------------------

TEST(Abort, TheAbortPathActsInTheNextTickBesideARequestInFlight) {
  Rig rig;
  rig.to_ready();
  start_plan(rig, make_plan(300));
  ASSERT_TRUE(rig.mailbox->post({rt::RequestType::status, 9}));  // a request in flight in the same tick
  ASSERT_TRUE(rig.mailbox->post_abort());
  EXPECT_FALSE(rig.mailbox->post_abort());  // one abort in flight
  rt::StatusReport s;
  EXPECT_FALSE(rig.mailbox->abort_answered(s));
  rig.tick();
  ASSERT_TRUE(rig.mailbox->abort_answered(s));
  EXPECT_EQ(s.state, rt::State::holding);
  EXPECT_EQ(rig.c->state(), rt::State::holding);
  rt::Response r;
  EXPECT_TRUE(rig.mailbox->take_response(r));
  EXPECT_EQ(r.id, 9u);
  for (int j = 0; j < 7; ++j) EXPECT_EQ(rig.robot->modes_[j], can::ControlMode::position);
}
