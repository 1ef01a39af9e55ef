#pragma once
// Test rig: a Controller on a FakeRobot with a fake clock (time passed in), plans built with common/plan.hpp.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "../common/linear_model.hpp"
#include "fake_robot.hpp"
#include "lancio/common/inference.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/rt/controller.hpp"

namespace lancio::test {

inline plan::Plan make_plan(int steps, int release_step = -1, double amp_deg_s = 10) {
  plan::Plan p;
  p.dt_us = 10000;
  p.steps = static_cast<std::uint16_t>(steps);
  for (int k = 0; k < steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j)
      p.commands[k][j] = amp_deg_s * std::sin(2 * M_PI * k / 100.0 + j);
    p.predicted_palm[k] = robot::kSetupPalm;
  }
  // A throw's target is where the ball lands; a reach's is where its predicted palm ends.
  p.target = release_step >= 0 ? std::array<double, 3>{0.5, 0.0, 1.0} : robot::kSetupPalm;
  p.release_step = release_step;
  return p;
}

// A NARX model that always predicts `palm` (zero weights, output offset = palm).
inline void make_constant_model(model::Model& m, std::array<double, 3> palm) {
  m = model::Model{};
  m.kind = model::Kind::narx;
  m.hidden = 1;
  m.output_delays = 1;
  m.input_delays = 1;
  m.dt_us = 10000;
  m.output_norm.offset = palm;
}

// Commands whose palm prediction (from `m`, closed loop from the setup palm, as lancio-rt runs it) fills the
// plan's predicted_palm; the plan names the model.
inline void predict_plan(plan::Plan& p, const model::Model& m) {
  model::Predictor pred;
  EXPECT_TRUE(pred.configure(m).ok());
  pred.reset(robot::kSetupPalm, model::Command{});
  for (int k = 0; k < p.steps; ++k) p.predicted_palm[k] = pred.step(p.commands[k]);
  p.model_fingerprint = model::fingerprint(m);
}

struct Rig {
  std::unique_ptr<FakeRobot> robot = std::make_unique<FakeRobot>();
  std::unique_ptr<rt::PlanStore> store = std::make_unique<rt::PlanStore>();
  std::unique_ptr<rt::Mailbox> mailbox = std::make_unique<rt::Mailbox>(store.get());
  std::unique_ptr<rt::TelemetryRing> telemetry = std::make_unique<rt::TelemetryRing>();
  std::unique_ptr<rt::Controller> c;
  rt::RtConfig config;
  std::int64_t now = 0;
  rt::TelemetryRecord last{};

  explicit Rig(const rt::RtConfig& cfg = {}) : config(cfg) {
    config.discovery_timeout_ms = 5;
    if (config.foreign_master_listen_ms == rt::RtConfig{}.foreign_master_listen_ms)
      config.foreign_master_listen_ms = 5;
    c = std::make_unique<rt::Controller>(*robot, *store, mailbox.get(), telemetry.get(), nullptr,
                                         kTestClocks);
    c->configure(config);
  }
  // One loop tick, then the robot advances one period (as lancio-sim after TICK).
  void tick() {
    (void)c->tick(now);
    robot->step(config.dt_us * 1e-6);
    now += static_cast<std::int64_t>(config.dt_us) * 1000;
    rt::TelemetryRecord r;
    while (telemetry->pop(r)) last = r;
  }
  void ticks(int n) {
    for (int i = 0; i < n; ++i) tick();
  }
  void to_ready() {
    char why[256];
    ASSERT_TRUE(c->discover(why).ok()) << why;
    ASSERT_TRUE(c->begin(now).ok());
    robot->step(0.01);
    for (int i = 0; i < 500 && c->state() != rt::State::ready; ++i) tick();
    ASSERT_EQ(c->state(), rt::State::ready) << c->supervisor().fault().reason;
  }
  // Through the mailbox, as the command server would (the loop answers in the next tick).
  rt::Response request(rt::RequestType type) {
    EXPECT_TRUE(mailbox->post({type, 7}));
    tick();
    rt::Response r;
    EXPECT_TRUE(mailbox->take_response(r));
    return r;
  }
  rt::Response upload(const plan::Plan& p, const model::Model* m = nullptr) {
    rt::LoadedPlan* slot = store->acquire_staged();
    EXPECT_NE(slot, nullptr);
    if (!slot) return {};
    slot->plan = p;
    slot->has_model = m != nullptr;
    if (m) slot->model = *m;
    slot->plan_fingerprint = 42;
    rt::prepare_upload(*slot, config.plan_limits());  // as the command server does
    return request(rt::RequestType::upload);
  }
  void run_until_execute() {
    for (int i = 0; i < 1000 && c->phase() != rt::Phase::execute; ++i) tick();
    ASSERT_EQ(c->phase(), rt::Phase::execute);
  }
};

}  // namespace lancio::test
