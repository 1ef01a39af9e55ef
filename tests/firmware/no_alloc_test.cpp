// Zero allocations in the loop: counting hooks on operator new / malloc (this thread, while armed) and Eigen's
// EIGEN_RUNTIME_NO_MALLOC (rt_core defines it publicly), across >= 10 000 ticks that include uploads through the
// mailbox, a plan with a model and a release (hand-open), telemetry, a fault and a reset.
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
  std::size_t records = 0, hand_opens = 0, faults = 0, runs = 0;
  rt::TelemetryRecord r;
  t_allocs = 0;
  {
    Armed armed;
    for (int round = 0; round < 30 && rig.c->ticks() < 14000; ++round) {  // each run also closes the hand
      // Upload through the mailbox (the loop validates, configures the predictor and swaps: no allocation).
      rt::LoadedPlan* slot = rig.store->acquire_staged();
      ASSERT_NE(slot, nullptr);
      slot->plan = *p;
      slot->model = *m;
      slot->has_model = true;
      ASSERT_TRUE(rig.mailbox->post({rt::RequestType::upload, 1}));
      (void)rig.c->tick(rig.now);
      rig.robot->step(0.01);
      rt::Response resp;
      ASSERT_TRUE(rig.mailbox->wait_response(resp, std::chrono::nanoseconds(0)));
      ASSERT_TRUE(resp.accepted) << resp.reason;
      ASSERT_TRUE(rig.c->handle({rt::RequestType::start, 2}).accepted);
      ++runs;
      for (int i = 0; i < 600 && rig.c->state() == rt::State::running; ++i) {
        // Every fifth run ends in a fault (a silent board) and a reset.
        if (round % 5 == 4 && rig.c->phase() == rt::Phase::execute) rig.robot->muted_[3] = true;
        (void)rig.c->tick(rig.now);
        rig.robot->step(0.01);
        rig.now += 10000000;
        while (rig.telemetry->pop(r)) {
          ++records;
          if (r.flags & rt::telemetry_flags::hand_open_sent) ++hand_opens;
          if (r.flags & rt::telemetry_flags::fault_latched) ++faults;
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
  EXPECT_GE(hand_opens, 20u);
  EXPECT_GE(faults, 5u);
  EXPECT_GE(runs, 25u);
  EXPECT_EQ(rig.telemetry->dropped(), 0u);
}
