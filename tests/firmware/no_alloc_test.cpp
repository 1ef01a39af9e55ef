// Zero allocations in the loop: counting hooks on operator new / malloc (this thread, while armed) and
// Eigen's EIGEN_RUNTIME_NO_MALLOC (rt_core defines it publicly), across >= 10 000 ticks that include uploads
// through the mailbox, a plan with a model and a release (hand-open), telemetry, faults and resets, aborts by
// the abort path, implausible readings (dropped), a foreign master's frame, a lost mode switch sent again,
// and every other run corrected online (the model's Jacobian and the damped least squares each tick) on an
// arm whose palm is off the plan's.
#include <gtest/gtest.h>

#include <cstdlib>
#include <new>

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
extern "C" void free(void* p) { __libc_free(p); }

void* operator new(std::size_t n) {
  note();
  if (void* p = __libc_malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  note();
  return __libc_malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept { return operator new(n, std::nothrow); }
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t) noexcept { __libc_free(p); }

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
      ASSERT_TRUE(rig.mailbox->wait_response(resp, std::chrono::nanoseconds(0)));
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
