// Zero allocations in the loop: counting hooks on operator new / malloc (this thread, while armed) and
// Eigen's EIGEN_RUNTIME_NO_MALLOC (rt_core defines it publicly), across >= 10 000 ticks that include uploads
// through the mailbox, a plan with a model and a release (hand-open), telemetry, faults and resets, aborts by
// the abort path, implausible readings (dropped), a foreign master's frame, a lost mode switch sent again,
// and every other run corrected online (the model's Jacobian and the damped least squares each tick) on an
// arm whose palm is off the plan's; then lancio-rt's loop itself (rt::Loop: the controller's tick and the log
// lines of its state changes and faults, and the development flags' plan run); and the HIL starts with
// bus.sim_reset (SIM_RESET before every plan).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>
#include <string>

#include "lancio/rt/loop.hpp"
#include "rig.hpp"

extern "C" void* __libc_malloc(std::size_t);
extern "C" void* __libc_calloc(std::size_t, std::size_t);
extern "C" void* __libc_realloc(void*, std::size_t);
extern "C" void __libc_free(void*);

namespace {
thread_local bool t_armed = false;
thread_local std::size_t t_allocs = 0;
void note() {
  if (t_armed) ++t_allocs;
}
}  // namespace

extern "C" void* malloc(std::size_t n) {
  note();
  return __libc_malloc(n);
}
extern "C" void* calloc(std::size_t a, std::size_t b) {
  note();
  return __libc_calloc(a, b);
}
extern "C" void* realloc(void* p, std::size_t n) {
  note();
  return __libc_realloc(p, n);
}
extern "C" void free(void* p) {
  __libc_free(p);
}

void* operator new(std::size_t n) {
  note();
  if (void* p = __libc_malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  return operator new(n);
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  note();
  return __libc_malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  return operator new(n, std::nothrow);
}
void operator delete(void* p) noexcept {
  __libc_free(p);
}
void operator delete[](void* p) noexcept {
  __libc_free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  __libc_free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  __libc_free(p);
}

using namespace lancio;

struct Armed {
  Armed() {
    t_armed = true;
    Eigen::internal::set_is_malloc_allowed(false);
  }
  ~Armed() {
    Eigen::internal::set_is_malloc_allowed(true);
    t_armed = false;
  }
};

TEST(NoAlloc, HooksCount) {
  {
    Armed a;
    void* p = std::malloc(16);
    std::free(p);
  }
  EXPECT_EQ(t_allocs, 1u);
  t_allocs = 0;
}

TEST(NoAlloc, LstmWithTheCommandIntegralStepsResetsAndJacobiansWithoutAllocating) {
  // What lancio-rt's tick does with an LSTM model (the predictor's step, its input Jacobian for the online
  // correction, the reset at a plan start), for the largest LSTM the firmware takes, with the command
  // integral.
  auto m = std::make_unique<model::Model>();
  m->kind = model::Kind::lstm;
  m->hidden = model::kMaxLstmHidden;
  m->command_integral = true;
  for (std::size_t i = 0; i < m->weight_count(); ++i)
    m->weights[i] = 0.01 * std::sin(0.37 * static_cast<double>(i));
  for (int j = 0; j < model::kInputs; ++j) m->integral_norm.scale[static_cast<std::size_t>(j)] = 10.0;
  m->output_norm.offset = robot::kSetupPalm;
  model::ModelError e;
  ASSERT_TRUE(model::check(*m, e)) << e.field << " " << e.reason;
  static model::Predictor predictor;
  ASSERT_TRUE(static_cast<bool>(predictor.configure(*m)));
  std::array<model::Command, 20> upcoming{};
  model::PalmJacobian jac{};
  double sum = 0;
  t_allocs = 0;
  {
    Armed armed;
    for (int k = 0; k < 10000; ++k) {
      if (k % 2000 == 0) predictor.reset(robot::kSetupPalm, {});
      model::Command u{};
      for (int j = 0; j < model::kInputs; ++j) u[static_cast<std::size_t>(j)] = 20.0 * std::sin(0.01 * k + j);
      sum += predictor.step(u)[0];
      if (k % 10 == 0) {
        upcoming.fill(u);
        sum +=
            predictor.jacobian(upcoming, {true, true, true, true, true, true, true}, 1.0, 0.01, jac) ? 1 : 0;
      }
    }
  }
  EXPECT_EQ(t_allocs, 0u);
  EXPECT_TRUE(std::isfinite(sum));
  EXPECT_NE(jac[0][0], 0.0);
}

TEST(NoAlloc, TenThousandTicksWithPlanReleaseFaultTelemetry) {
  test::Rig rig;
  rig.to_ready();
  // Prepared outside the measured region (configure time): plans and a model.
  auto m = std::make_unique<model::Model>();
  test::make_constant_model(*m, robot::kSetupPalm);
  auto p = std::make_unique<plan::Plan>(test::make_plan(400, 300));
  p->model_fingerprint = model::fingerprint(*m);
  // The corrected runs: a linear-arm model and the same commands, its predicted palm the model's, correction
  // on (a throw is corrected only when its plan says so); the fake arm's palm is 3 mm off.
  auto linear = std::make_unique<model::Model>();
  test::make_linear_model(*linear, test::arm_palm_per_deg());
  auto corrected = std::make_unique<plan::Plan>(*p);
  test::predict_plan(*corrected, *linear);
  // 3 mm off the arm's path, on alternate sides: a correction in nearly every step, and no drift.
  for (int k = 0; k < corrected->steps; ++k) corrected->predicted_palm[k][0] += k % 2 ? 0.003 : -0.003;
  corrected->correction = plan::Correction::on;
  rig.robot->palm_per_deg_ = test::arm_palm_per_deg();
  rig.robot->palm_offset_ = {0.003, -0.002, 0.001};
  std::size_t records = 0, hand_opens = 0, faults = 0, runs = 0, aborts = 0, corrections = 0;
  rt::TelemetryRecord r;
  t_allocs = 0;
  {
    Armed armed;
    for (int round = 0; round < 60 && rig.c->ticks() < 14000; ++round) {  // each run also closes the hand
      // Upload through the mailbox (prepared as the server does; the loop swaps it in: no allocation).
      const bool correct = round % 2 == 1;
      rig.robot->palm_from_joints_ = correct;
      rt::LoadedPlan* slot = rig.store->acquire_staged();
      ASSERT_NE(slot, nullptr);
      slot->plan = correct ? *corrected : *p;
      slot->model = correct ? *linear : *m;
      slot->has_model = true;
      rt::prepare_upload(*slot, rig.config.plan_limits());  // the server's part
      ASSERT_TRUE(rig.mailbox->post({rt::RequestType::upload, 1}));
      (void)rig.c->tick(rig.now);
      rig.robot->step(0.01);
      rt::Response resp;
      ASSERT_TRUE(rig.mailbox->take_response(resp));
      ASSERT_TRUE(resp.accepted) << resp.reason;
      if (round % 5 ==
          0) {  // joint 2's mode switches (to position for setup, to velocity) get lost: sent again
        rig.robot->lose_joint_ = 2;
        rig.robot->lose_count_ = 2;
      }
      ASSERT_TRUE(rig.c->handle({rt::RequestType::start, 2}).accepted);
      ++runs;
      for (int i = 0; i < 600 && rig.c->state() == rt::State::running; ++i) {
        const bool executing = rig.c->phase() == rt::Phase::execute;
        // Every fifth run ends in a fault (a silent board) and a reset, another in a foreign master's frame.
        if (round % 5 == 4 && executing) rig.robot->muted_[3] = true;
        if (round % 5 == 3 && executing && i % 97 == 0)
          rig.robot->push(can::encode(can::TickFrame{1, 10000}));
        // Corrupted readings now and then (dropped, counted), and an abort by the abort path.
        if (round % 5 == 1 && executing && i % 50 == 0) {
          rig.robot->push_position(2, 1, 9000.0);
          rig.robot->push(can::encode(can::PalmFrame{0, 0, 0, 0}));
        }
        if (round % 5 == 2 && executing && i % 200 == 199) {
          ASSERT_TRUE(rig.mailbox->post_abort());
        }
        (void)rig.c->tick(rig.now);
        rig.robot->step(0.01);
        rig.now += 10000000;
        rt::StatusReport abort_status;
        if (rig.mailbox->abort_answered(abort_status) && abort_status.state == rt::State::holding &&
            round % 5 == 2 && i % 200 == 199)
          ++aborts;
        while (rig.telemetry->pop(r)) {
          ++records;
          if (r.flags & rt::telemetry_flags::hand_open_sent) ++hand_opens;
          if (r.flags & rt::telemetry_flags::fault_latched) ++faults;
          if ((r.flags & rt::telemetry_flags::corrected) && r.correction[0] != 0) ++corrections;
        }
      }
      if (rig.c->state() == rt::State::fault) {
        rig.robot->muted_[3] = false;
        (void)rig.c->handle({rt::RequestType::reset, 3});
      }
      for (int i = 0; i < 20; ++i) {
        (void)rig.c->tick(rig.now);
        rig.robot->step(0.01);
        while (rig.telemetry->pop(r)) ++records;
      }
      ASSERT_NE(rig.c->state(), rt::State::fault) << rig.c->supervisor().fault().reason;
    }
  }
  EXPECT_EQ(t_allocs, 0u);
  EXPECT_GE(rig.c->ticks(), 10000u);
  EXPECT_GE(records, 10000u);
  EXPECT_GE(hand_opens, 10u);  // the runs that neither fault nor are aborted before the release
  EXPECT_GE(faults, 5u);
  EXPECT_GE(runs, 25u);
  EXPECT_GE(aborts, 4u);
  EXPECT_GE(corrections, 3000u);  // steps that went out with a non-zero correction
  EXPECT_EQ(rig.telemetry->dropped(), 0u);
  const auto& counts = rig.c->boards().plausibility();
  EXPECT_GE(counts.implausible_joint, 10u);
  EXPECT_GE(counts.implausible_palm, 10u);
  EXPECT_GE(counts.foreign_frames, 5u);
  EXPECT_GE(rig.c->executor().resent(), 5u);
}

// lancio-rt's loop itself (rt::Loop, firmware/app): the same ticks as the product's loop runs them, with the
// log lines of every state change and fault (the names of some, e.g. safety_zone_measured, are longer than
// std::string's short buffer). The pacer stands for the bus mode and the command server: between ticks it
// advances the fake robot and the fake clock, and posts what a client would ask for (upload, start, abort by
// the abort path, reset after a fault) through the mailbox.
class ClientPacer final : public rt::Pacer {
 public:
  // client false: only the robot and the clock (a run the development flags drive).
  ClientPacer(test::Rig& rig, std::atomic<bool>& stop, std::uint64_t stop_at_tick, bool client = true)
      : rig_(rig), stop_(stop), stop_at_(stop_at_tick), client_(client) {
    test::make_constant_model(*model_, robot::kSetupPalm);
    *plan_ = test::make_plan(300, 250);
    plan_->model_fingerprint = model::fingerprint(*model_);
  }

  void begin(rt::Controller&) override {}
  rt::TickTime next_tick(rt::Controller&) override { return {rig_.now, false}; }
  void after_stop(rt::Controller&) override {}

  void after_tick(rt::Controller& c) override {
    rig_.robot->step(0.01);
    rig_.now += 10000000;
    rt::TelemetryRecord r;
    while (rig_.telemetry->pop(r))
      if (r.flags & rt::telemetry_flags::fault_latched) ++faults;
    if (c.ticks() >= stop_at_) stop_.store(true);
    if (!client_ || rig_.mailbox->pending()) return;  // the loop answers in its next tick
    if (awaiting_) {
      rt::Response resp;
      if (!rig_.mailbox->take_response(resp)) return;
      awaiting_ = false;
      if (!resp.accepted) ++refused;
      if (awaited_ == rt::RequestType::upload) uploaded_ = resp.accepted;
    }
    const int kind =
        runs % 4;  // 0: implausible readings, 1: aborted, 2: to the end, 3: out of the safety zone
    switch (c.state()) {
      case rt::State::fault:
        rig_.robot->muted_[1] = false;
        rig_.robot->palm_ = robot::kSetupPalm;  // learned again after the reset
        post(rt::RequestType::reset);
        ++resets;
        break;
      case rt::State::ready:
      case rt::State::holding:
        if (!uploaded_) {
          rt::LoadedPlan* slot = rig_.store->acquire_staged();
          ASSERT_NE(slot, nullptr);
          slot->plan = *plan_;
          slot->model = *model_;
          slot->has_model = true;
          slot->plan_fingerprint = 42;
          rt::prepare_upload(*slot, rig_.config.plan_limits());
          post(rt::RequestType::upload);
        } else {
          post(rt::RequestType::start);
          uploaded_ = false;
          ++runs;
          steps_ = 0;
        }
        break;
      case rt::State::running:
        if (c.phase() != rt::Phase::execute) break;
        ++steps_;
        if (kind == 0 && steps_ >= 50) {  // board 2 sends garbage instead of its positions
          rig_.robot->muted_[1] = true;
          rig_.robot->push_position(2, 0, 500.0 + 10.0 * steps_);
        }
        if (kind == 1 && steps_ == 100) {
          ASSERT_TRUE(rig_.mailbox->post_abort());
          ++aborts;
        }
        if (kind == 3 && steps_ >= 50)
          rig_.robot->palm_[1] -= 0.04;  // out of the zone (y >= 0.47) in 3 ticks
        break;
      default:
        break;
    }
  }

  std::size_t faults = 0, resets = 0, runs = 0, aborts = 0, refused = 0;

 private:
  void post(rt::RequestType type) {
    ASSERT_TRUE(rig_.mailbox->post({type, 9}));
    awaiting_ = true;
    awaited_ = type;
  }

  test::Rig& rig_;
  std::atomic<bool>& stop_;
  std::uint64_t stop_at_;
  bool client_;
  std::unique_ptr<model::Model> model_ = std::make_unique<model::Model>();
  std::unique_ptr<plan::Plan> plan_ = std::make_unique<plan::Plan>();
  bool awaiting_ = false, uploaded_ = false;
  rt::RequestType awaited_ = rt::RequestType::status;
  int steps_ = 0;
};

TEST(NoAlloc, AppLoopTenThousandTicksWithStateChangesFaultsAndResets) {
  rt::RtConfig cfg;
  cfg.model_deviation_m = 0.5;  // the palm leaves the zone before it is that far from the model's
  test::Rig rig(cfg);
  rig.to_ready();
  std::atomic<bool> stop{false};
  ClientPacer pacer(rig, stop, rig.c->ticks() + 10000);
  rt::LoopLog log;
  rt::Loop loop(*rig.c, log, pacer, stop);
  int exit_code = -1;
  t_allocs = 0;
  {
    Armed armed;
    exit_code = loop.run();
  }
  EXPECT_EQ(t_allocs, 0u);
  EXPECT_EQ(exit_code, 0);
  EXPECT_GE(pacer.runs, 25u);
  EXPECT_GE(pacer.aborts, 6u);
  EXPECT_GE(pacer.resets, 12u);
  EXPECT_EQ(pacer.refused, 0u);
  // The log lines were written (the logger thread prints them): both long fault names among them.
  std::size_t starts = 0, to_fault = 0, zone = 0, implausible = 0;
  rt::LoopLog::Line line;
  while (log.pop(line)) {
    const std::string text = line.text;
    if (text.find(" -> running") != std::string::npos) ++starts;
    if (text.find(" -> fault") != std::string::npos) ++to_fault;
    if (text.rfind("FAULT safety_zone_measured: ", 0) == 0) ++zone;
    if (text.rfind("FAULT implausible_reading: joint 2: 3 implausible positions", 0) == 0) ++implausible;
  }
  EXPECT_EQ(log.dropped(), 0u);
  EXPECT_LE(starts, pacer.runs);  // the last start may be posted after the last tick
  EXPECT_GE(starts + 1, pacer.runs);
  EXPECT_EQ(to_fault, pacer.resets);
  EXPECT_GE(zone, 6u);
  EXPECT_GE(implausible, 6u);
  EXPECT_EQ(zone + implausible, pacer.resets);
}

// The development flags' run (lancio-rt --plan --exit-after-plan): the staged plan started once ready, held,
// then the exit; no allocation either.
TEST(NoAlloc, AppLoopDevPlanRun) {
  test::Rig rig;
  rig.to_ready();
  auto m = std::make_unique<model::Model>();
  test::make_constant_model(*m, robot::kSetupPalm);
  rt::LoadedPlan* slot = rig.store->acquire_staged();
  ASSERT_NE(slot, nullptr);
  slot->plan = test::make_plan(200, 150);
  slot->plan.model_fingerprint = model::fingerprint(*m);
  slot->model = *m;
  slot->has_model = true;
  rt::prepare_upload(*slot, rig.config.plan_limits());
  rig.store->mark_posted();
  std::atomic<bool> stop{false};
  ClientPacer pacer(rig, stop, rig.c->ticks() + 5000, false);
  rt::DevRunOptions options;
  options.plan_staged = true;
  options.exit_after_plan = true;
  options.hold_after_plan_ticks = 50;
  rt::DevRun dev(options, *rig.store);
  rt::LoopLog log;
  rt::Loop loop(*rig.c, log, pacer, stop, &dev);
  int exit_code = -1;
  t_allocs = 0;
  {
    Armed armed;
    exit_code = loop.run();
  }
  EXPECT_EQ(t_allocs, 0u);
  EXPECT_EQ(exit_code, 0);
  EXPECT_EQ(rig.c->state(), rt::State::holding);
  EXPECT_GE(rig.c->ticks() - rig.c->plan_done_tick(), 50u);
  rt::LoopLog::Line line;
  bool started = false;
  while (log.pop(line)) started = started || std::string(line.text).rfind("plan started: 200 steps", 0) == 0;
  EXPECT_TRUE(started);
}

// The HIL start with bus.sim_reset (SIM_RESET, readings relearnt, the setup move from the setup posture):
// runs aborted far from the setup posture and runs to the end, every start through the reset.
TEST(NoAlloc, SimResetStarts) {
  rt::RtConfig cfg;
  cfg.sim_reset = true;
  test::Rig rig(cfg);
  rig.to_ready();
  auto p = std::make_unique<plan::Plan>(test::make_plan(300, 250, 30));
  std::size_t runs = 0;
  t_allocs = 0;
  {
    Armed armed;
    for (int round = 0; round < 20; ++round) {
      const rt::Response resp = rig.upload(*p);
      ASSERT_TRUE(resp.accepted) << resp.reason;
      ASSERT_TRUE(rig.c->handle({rt::RequestType::start, 2}).accepted);
      ++runs;
      for (int i = 0; i < 500 && rig.c->state() == rt::State::running; ++i) {
        if (round % 2 == 1 && i == 150) (void)rig.c->handle({rt::RequestType::abort, 3});
        rig.tick();
      }
      ASSERT_NE(rig.c->state(), rt::State::fault) << rig.c->supervisor().fault().reason;
    }
  }
  EXPECT_EQ(t_allocs, 0u);
  EXPECT_EQ(runs, 20u);
  EXPECT_EQ(rig.robot->sim_resets_, 20u);
  EXPECT_GE(rig.c->ticks(), 4000u);
}
