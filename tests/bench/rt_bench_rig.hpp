#pragma once
// Benchmark rig for lancio-rt's tick (rt_tick_bench, wakeup_latency): a Controller on the fake robot of the
// rt_core tests (tests/firmware/fake_robot.hpp: boards 1..8 and the tracker behind an in-memory bus), brought
// to ready, with a 1000-step plan (hand-open at step 800) and an optional in-loop model (NARX or LSTM with
// random weights, sized like the thesis's and the demo's), optionally corrected online every tick (the plan's
// predicted palm 2 mm off the fake tracker's, alternately on either side, so the error is beyond the deadband
// and the model's Jacobian and the damped least squares run in every tick). No gtest: the rig aborts with a
// message when a step fails.
//
// The models' output scale is small (1 mm) so that their random predictions stay near the setup palm that the
// fake tracker reports: no model-deviation or safety-zone fault, while the arithmetic per step is the same as
// for a trained model of these dimensions.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <random>

#include "../firmware/fake_robot.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/rt/controller.hpp"

namespace lancio::bench {

enum class ModelChoice { none, narx, narx32, lstm };

inline const char* to_string(ModelChoice m) {
  return m == ModelChoice::narx     ? "narx"
         : m == ModelChoice::narx32 ? "narx32"
         : m == ModelChoice::lstm   ? "lstm"
                                    : "none";
}

constexpr model::Palm kSetupPalm = robot::kSetupPalm;

// Random weights as in inference_bench (gain 1/sqrt(hidden)), commands normalised by 20 deg/s, palm by 1 mm.
inline std::unique_ptr<model::Model> random_model(model::Kind kind, int hidden, int delays) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(hidden * 131 + delays * 7));
  auto m = std::make_unique<model::Model>();
  m->kind = kind;
  m->hidden = static_cast<std::uint16_t>(hidden);
  m->output_delays = static_cast<std::uint16_t>(kind == model::Kind::narx ? delays : 0);
  m->input_delays = static_cast<std::uint16_t>(kind == model::Kind::narx ? delays : 0);
  m->dt_us = 10000;
  for (int j = 0; j < model::kInputs; ++j) m->input_norm.scale[j] = 20.0;
  m->output_norm.offset = kSetupPalm;
  m->output_norm.scale = {0.001, 0.001, 0.001};
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  const double gain = 1.0 / std::sqrt(static_cast<double>(hidden));
  for (std::size_t i = 0; i < m->weight_count(); ++i) m->weights[i] = gain * d(rng);
  return m;
}

// As tests/firmware/rig.hpp make_plan: every joint in velocity mode, 10 deg/s sinusoids of period 1 s.
inline std::unique_ptr<plan::Plan> make_plan(int steps, int release_step) {
  auto p = std::make_unique<plan::Plan>();
  p->dt_us = 10000;
  p->steps = static_cast<std::uint16_t>(steps);
  for (int k = 0; k < steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j) p->commands[k][j] = 10.0 * std::sin(2 * M_PI * k / 100.0 + j);
    p->predicted_palm[k] = kSetupPalm;
  }
  p->target = {0.5, 0.0, 1.0};
  p->release_step = release_step;
  return p;
}

[[noreturn]] inline void die(const char* what, const char* why = "") {
  std::fprintf(stderr, "rt bench rig: %s %s\n", what, why);
  std::abort();
}

class TickRig {
 public:
  static constexpr int kPlanSteps = 1000;

  explicit TickRig(ModelChoice choice, bool compensate = false) {
    rt::RtConfig cfg;
    cfg.discovery_timeout_ms = 5;
    c_ = std::make_unique<rt::Controller>(*robot_, *store_, mailbox_.get(), telemetry_.get(), nullptr,
                                          test::kTestClocks);
    c_->configure(cfg);
    dt_s_ = cfg.dt_us * 1e-6;
    dt_ns_ = static_cast<std::int64_t>(cfg.dt_us) * 1000;
    char why[256];
    if (!c_->discover(why).ok()) die("discover:", why);
    if (!c_->begin(now_).ok()) die("begin");
    robot_->step(dt_s_);
    for (int i = 0; i < 1000 && c_->state() != rt::State::ready; ++i) tick_untimed();
    if (c_->state() != rt::State::ready) die("not ready:", c_->supervisor().fault().reason);

    plan_ = make_plan(kPlanSteps, 800);
    if (choice == ModelChoice::narx) model_ = random_model(model::Kind::narx, 20, 2);
    if (choice == ModelChoice::narx32) model_ = random_model(model::Kind::narx, 32, 3);
    if (choice == ModelChoice::lstm) model_ = random_model(model::Kind::lstm, 41, 0);
    if (compensate) {
      if (!model_) die("compensation needs a model");
      plan_->correction = plan::Correction::on;  // a release at 800: corrected only when the plan says so
      // 2 mm one way, then the other: the corrections alternate, so the fake joints do not drift to a limit.
      for (int k = 0; k < kPlanSteps; ++k) plan_->predicted_palm[k][0] += k % 2 ? 0.002 : -0.002;
    }
    if (model_) plan_->model_fingerprint = model::fingerprint(*model_);
    stage_upload();
    store_->mark_posted();
    const rt::Response up = c_->handle({rt::RequestType::upload, 1});
    if (!up.accepted) die("upload:", up.reason);
  }

  rt::Controller& controller() { return *c_; }

  // Not timed: the staged slot filled with the rig's plan and model and prepared, as the command server does.
  void stage_upload() {
    rt::LoadedPlan* slot = store_->acquire_staged();
    if (!slot) die("no staged slot");
    slot->plan = *plan_;
    slot->has_model = model_ != nullptr;
    if (model_) slot->model = *model_;
    slot->plan_fingerprint = 42;
    rt::prepare_upload(*slot, rt::RtConfig{}.plan_limits());  // the server's work (absent in the old code)
  }

  // Not timed: fills the staged slot with the rig's plan and model as the command server does (after its own
  // parse and checks) and posts the upload, so that the next tick() handles it.
  void post_upload() {
    stage_upload();
    if (!mailbox_->post({rt::RequestType::upload, 3})) die("mailbox busy");
  }
  // Not timed: the loop's answer to the upload posted last (dies when there is none or it was refused).
  void expect_upload_accepted() {
    rt::Response r;
    if (!mailbox_->take_response(r)) die("upload not answered");
    if (!r.accepted) die("upload refused:", r.reason);
  }
  // Whether the last tick's plan step went out with a correction computed (beyond the deadband).
  bool corrected() const { return c_->compensating() && c_->last_correction().applied; }
  std::int64_t now() const { return now_; }

  // Between ticks (not timed): starts the plan again when it ended and runs the ticks up to the next plan
  // step that is not the last one, so that the next tick() streams a plan step and runs the model.
  void to_next_plan_step() {
    for (int guard = 0; guard < 100000; ++guard) {
      const rt::State st = c_->state();
      if (st == rt::State::fault) die("fault:", c_->supervisor().fault().reason);
      if (st == rt::State::running && c_->phase() == rt::Phase::execute && last_step_ >= 0 &&
          last_step_ < kPlanSteps - 1)
        return;
      if (st == rt::State::holding || st == rt::State::ready) {
        const rt::Response go = c_->handle({rt::RequestType::start, 2});
        if (!go.accepted) die("start:", go.reason);
        last_step_ = -1;
        ++plans_started_;
      }
      tick_untimed();
    }
    die("no plan step reached");
  }

  // The real-time part: Controller::tick (drain, supervise, mailbox, execute, infer, transmit, record).
  void tick() { (void)c_->tick(now_); }

  // After tick() (not timed): the fake boards advance one period and send their frames for the next tick's
  // drain; the telemetry ring is emptied as lancio-rt's writer thread does.
  void after_tick() {
    robot_->step(dt_s_);
    now_ += dt_ns_;
    rt::TelemetryRecord r;
    while (telemetry_->pop(r)) last_step_ = r.plan_step;
  }

  void tick_untimed() {
    tick();
    after_tick();
  }

  int last_step() const { return last_step_; }
  int plans_started() const { return plans_started_; }

 private:
  std::unique_ptr<test::FakeRobot> robot_ = std::make_unique<test::FakeRobot>();
  std::unique_ptr<rt::PlanStore> store_ = std::make_unique<rt::PlanStore>();
  std::unique_ptr<rt::Mailbox> mailbox_ = std::make_unique<rt::Mailbox>(store_.get());
  std::unique_ptr<rt::TelemetryRing> telemetry_ = std::make_unique<rt::TelemetryRing>();
  std::unique_ptr<rt::Controller> c_;
  std::unique_ptr<plan::Plan> plan_;
  std::unique_ptr<model::Model> model_;
  double dt_s_ = 0.01;
  std::int64_t dt_ns_ = 10000000;
  std::int64_t now_ = 0;
  int last_step_ = -1;
  int plans_started_ = 0;
};

}  // namespace lancio::bench
