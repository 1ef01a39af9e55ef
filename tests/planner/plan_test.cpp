// plan_reach / plan_throw on small in-memory models: reachable-by-construction targets are reached, bounds
// are kept, results are consistent with the model's rollout and the cost pieces, refusals name their reason,
// the plan files pass the format's parser and the controller's validation, lancio-rt's configuration is read.
#include <gtest/gtest.h>

#include <unistd.h>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "lancio/common/plan.hpp"
#include "models.hpp"

#ifndef LANCIO_EXAMPLE_CONFIG
#error "LANCIO_EXAMPLE_CONFIG (firmware/app/lancio-rt.example.toml) must be defined"
#endif

namespace lancio::planner {
namespace {

using test::kSetupPalm;

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Runs f, expects PlanRefused whose message contains every one of `words` (case-insensitive); returns it.
template <class F>
std::string expect_refused(F&& f, std::initializer_list<const char*> words) {
  try {
    f();
  } catch (const PlanRefused& e) {
    const std::string m = lower(e.what());
    for (const char* w : words)
      EXPECT_NE(m.find(lower(w)), std::string::npos) << "'" << w << "' not in: " << e.what();
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw something else than PlanRefused: " << e.what();
    return {};
  }
  ADD_FAILURE() << "did not refuse";
  return {};
}

// The controller's limits for the plans (PlanLimits' own defaults have zero command bounds).
plan::PlanLimits controller_limits(const Limits& l = {}) {
  plan::PlanLimits pl;
  for (std::size_t j = 0; j < robot::kArmJoints; ++j) {
    pl.max_velocity_deg_s[j] = l.max_command[j];
    pl.max_torque_nm[j] = 8;
  }
  pl.safety_y_min = l.zone_y_min;
  pl.safety_y_max = l.zone_y_max;
  return pl;
}

// serialize -> parse -> validate; returns the parsed plan.
std::unique_ptr<plan::Plan> round_trip(const plan::Plan& p, const plan::PlanLimits& limits) {
  std::vector<std::uint8_t> bytes(plan::serialized_size(p));
  EXPECT_EQ(plan::serialize(p, bytes), bytes.size());
  auto out = std::make_unique<plan::Plan>();
  plan::PlanError e;
  EXPECT_TRUE(plan::parse(bytes, *out, e)) << e.field << ": " << e.reason << " (step " << e.index << ")";
  plan::PlanError v;
  EXPECT_TRUE(plan::validate(*out, limits, v))
      << v.field << ": " << v.reason << " (step " << v.index << ", joint " << v.joint << ")";
  return out;
}

void expect_plan_matches(const plan::Plan& p, const RowMatrix& commands, const RowMatrix& predicted,
                         const Vec3& target, std::uint64_t fingerprint) {
  ASSERT_EQ(p.steps, commands.rows());
  EXPECT_EQ(p.dt_us, 10000u);
  EXPECT_EQ(p.model_fingerprint, fingerprint);
  for (int j = 0; j < robot::kArmJoints; ++j)
    EXPECT_EQ(p.modes[static_cast<std::size_t>(j)], plan::JointMode::velocity);
  for (int k = 0; k < p.steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j)
      EXPECT_EQ(p.commands[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)], commands(k, j));
    for (int a = 0; a < 3; ++a)
      EXPECT_EQ(p.predicted_palm[static_cast<std::size_t>(k)][static_cast<std::size_t>(a)], predicted(k, a));
  }
  for (std::size_t a = 0; a < 3; ++a) EXPECT_EQ(p.target[a], target[a]);
}

// The documented command bound of joint j: lancio-rt's max_velocity_deg_s, max_command_deg_s unless < 0, and
// the model's trained range |offset| + model_range_sigma * scale unless sigma <= 0.
double expected_bound(const ForwardModel& fm, const CommonOptions& o, int j) {
  const auto js = static_cast<std::size_t>(j);
  double bound = o.limits.max_command[js];
  if (o.max_command_deg_s >= 0) bound = std::min(bound, o.max_command_deg_s);
  if (o.model_range_sigma > 0)
    bound = std::min(bound, std::abs(fm.input_normalisation().offset[js]) +
                                o.model_range_sigma * fm.input_normalisation().scale[js]);
  return bound;
}

void expect_within_bounds(const ForwardModel& fm, const RowMatrix& U, const CommonOptions& o) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const double bound = o.joints[static_cast<std::size_t>(j)] ? expected_bound(fm, o, j) : 0.0;
    EXPECT_LE(U.col(j).cwiseAbs().maxCoeff(), bound + 1e-9) << "joint " << j;
  }
  // The integrated joints stay inside the soft limits (lancio-rt would fault otherwise).
  for (int j = 0; j < robot::kArmJoints; ++j) {
    double q = o.limits.setup_deg[static_cast<std::size_t>(j)];
    for (Eigen::Index k = 0; k < U.rows(); ++k) {
      q += kDt * U(k, j);
      EXPECT_GE(q, o.limits.soft_min_deg[static_cast<std::size_t>(j)]) << "joint " << j << " step " << k;
      EXPECT_LE(q, o.limits.soft_max_deg[static_cast<std::size_t>(j)]) << "joint " << j << " step " << k;
    }
  }
}

std::unique_ptr<model::Model> make_model(bool lstm) {
  return lstm ? test::lstm_model(10, 7) : test::narx_model(10, 2, 2, 7);
}

// ---- plan_reach -------------------------------------------------------------------------------------------
struct ReachCase {
  bool lstm;
  Algorithm algorithm;
};
class PlanReachTest : public ::testing::TestWithParam<ReachCase> {};

TEST_P(PlanReachTest, ReachesATargetReachableByConstruction) {
  auto m = make_model(GetParam().lstm);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  const int K = 100;
  // The target: where the model itself puts the palm at the end of a smooth command sequence.
  const RowMatrix Uref = test::smooth_commands(K, 99, 25.0);
  const RowMatrix Yref = fm->predict(Uref);
  const Vec3 target = test::row3(Yref, K - 1);
  ASSERT_GT(test::dist(target, test::row3(fm->predict(RowMatrix::Zero(K, 7)), K - 1)), 3e-3)
      << "the target should be away from where the arm rests";

  ReachOptions o;

  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = K;
  o.algorithm = GetParam().algorithm;
  o.knots = 10;
  o.beta =
      1e-5;  // these small models move the palm only ~2.5 mm per deg/s: the thesis's 0.005 trades mm away
  o.target = target;
  o.joints = {true, true, true, true, true, true, false};  // joint 6 not planned
  o.max_command_deg_s = 40;
  o.limits.max_command[2] = 20;
  std::ostringstream progress;
  o.progress = &progress;
  const ReachResult r = plan_reach(*fm, o);

  EXPECT_LT(r.predicted_error_m, 1e-3) << to_string(o.algorithm) << ": " << r.solve.nlopt_result;
  ASSERT_EQ(r.commands.rows(), K);
  ASSERT_EQ(r.commands.cols(), 7);
  ASSERT_EQ(r.predicted.rows(), K);
  ASSERT_EQ(r.predicted.cols(), 3);
  EXPECT_EQ(r.predicted, fm->predict(r.commands)) << "predicted rows must be the model's rollout, exactly";
  EXPECT_NEAR(r.predicted_error_m, test::dist(test::row3(r.predicted, K - 1), target), 1e-12);
  for (std::size_t a = 0; a < 3; ++a) EXPECT_EQ(r.target[a], target[a]);
  EXPECT_EQ(r.beta, o.beta);
  expect_within_bounds(*fm, r.commands, o);
  EXPECT_EQ(r.commands.col(6).cwiseAbs().maxCoeff(), 0.0);
  // Knot parametrisation: the commands of each planned joint are B c.
  const Eigen::MatrixXd B = knot_basis(K, 10);
  for (int j = 0; j < 6; ++j) {
    Eigen::VectorXd c(10);  // the knot values: the commands at the steps where a column of B is 1
    for (int i = 0; i < 10; ++i)
      for (int k = 0; k < K; ++k)
        if (B(k, i) == 1.0) {
          c[i] = r.commands(k, j);
          break;
        }
    EXPECT_LT((B * c - Eigen::VectorXd(r.commands.col(j))).cwiseAbs().maxCoeff(), 1e-9) << "joint " << j;
  }
  EXPECT_EQ(r.solve.algorithm, to_string(o.algorithm));
  EXPECT_EQ(r.solve.variables, 6 * 10);
  EXPECT_GT(r.solve.evaluations, 0);
  EXPECT_LE(r.solve.evaluations, o.max_evaluations + 1);
  EXPECT_NEAR(r.solve.smoothness, smoothness(r.commands), 1e-9);
  EXPECT_TRUE(std::isfinite(r.solve.cost));
  EXPECT_FALSE(r.solve.nlopt_result.empty());
  EXPECT_TRUE(r.solve.warnings.empty()) << r.solve.warnings.front();
  if (r.solve.evaluations >= 50) {
    EXPECT_FALSE(progress.str().empty()) << "one progress line per 50 evaluations";
  }

  // The plan file.
  auto p = to_plan(r, fm->fingerprint());
  ASSERT_TRUE(p);
  auto parsed = round_trip(*p, controller_limits(o.limits));
  expect_plan_matches(*parsed, r.commands, r.predicted, target, fm->fingerprint());
  EXPECT_EQ(parsed->release_step, -1) << "a reach has no release";
  EXPECT_EQ(parsed->model_fingerprint, model::fingerprint(*m));
  EXPECT_FALSE(to_json(r).empty());
}

INSTANTIATE_TEST_SUITE_P(
    Models, PlanReachTest,
    ::testing::Values(ReachCase{false, Algorithm::slsqp}, ReachCase{false, Algorithm::lbfgs},
                      ReachCase{true, Algorithm::slsqp}, ReachCase{true, Algorithm::lbfgs}),
    [](const ::testing::TestParamInfo<ReachCase>& i) {
      return std::string(i.param.lstm ? "lstm_" : "narx_") + to_string(i.param.algorithm);
    });

TEST(CommandBounds, LimitsOptionAndModelRange) {
  auto m = make_model(false);  // input scale 20 + j deg/s, offset 0.5 j - 1 deg/s
  auto fm = ForwardModel::create(*m, kSetupPalm);
  ReachOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.limits.max_command[4] = 30;
  auto expect_bounds = [&](const char* what) {
    SCOPED_TRACE(what);
    const Vec7 b = command_bounds(*fm, o);
    for (int j = 0; j < robot::kArmJoints; ++j)
      EXPECT_NEAR(b[static_cast<std::size_t>(j)], expected_bound(*fm, o, j), 1e-12) << j;
  };
  expect_bounds("defaults: sigma 2.5 gives |offset| + 2.5 scale = 51..66.5 deg/s, joint 4 capped at 30");
  EXPECT_NEAR(command_bounds(*fm, o)[0], 1.0 + 2.5 * 20.0, 1e-12);
  EXPECT_NEAR(command_bounds(*fm, o)[4], 30.0, 1e-12);
  o.model_range_sigma = 0;
  expect_bounds("sigma 0: lancio-rt's limits only");
  EXPECT_EQ(command_bounds(*fm, o)[0], robot::kMaxVelocityDegS[0]);
  o.max_command_deg_s = 25;
  expect_bounds("max_command_deg_s 25");
  EXPECT_EQ(command_bounds(*fm, o)[6], 25.0);
  o.model_range_sigma = 1.0;
  expect_bounds("max_command_deg_s 25 and sigma 1");
  EXPECT_NEAR(command_bounds(*fm, o)[0], 21.0, 1e-12);
}

TEST(CommandBounds, NonPositiveMaxCommandIsOff) {
  // The header: max_command_deg_s "<= 0: Limits::max_command only" (a bound of 0 would plan nothing), a
  // positive value bounds every joint.
  auto m = make_model(false);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  ReachOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.model_range_sigma = 0;
  for (double off : {0.0, -1.0}) {
    o.max_command_deg_s = off;
    const Vec7 b = command_bounds(*fm, o);
    for (std::size_t j = 0; j < robot::kArmJoints; ++j)
      EXPECT_EQ(b[j], o.limits.max_command[j]) << "joint " << j;
  }
  o.max_command_deg_s = 12.5;
  const Vec7 b = command_bounds(*fm, o);
  for (std::size_t j = 0; j < robot::kArmJoints; ++j) EXPECT_EQ(b[j], 12.5) << "joint " << j;
}

// ---- refusals ---------------------------------------------------------------------------------------------
TEST(PlanReach, RefusesATargetOutsideTheSafetyZone) {
  auto m = make_model(false);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  for (double y : {0.30, 0.465, 0.805, 0.95}) {
    ReachOptions o;
    o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
    o.steps = 50;
    o.target = {0.11, y, 0.26};
    o.max_evaluations = 20;
    SCOPED_TRACE("Y = " + std::to_string(y));
    expect_refused([&] { (void)plan_reach(*fm, o); }, {"zone"});
  }
}

TEST(PlanReach, RefusesAnUnreachableTargetUnlessForced) {
  auto m = make_model(false);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  ReachOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = 50;
  o.target = {kSetupPalm[0] + 1.0, kSetupPalm[1], kSetupPalm[2]};  // 1 m to the side: far beyond the model
  o.max_evaluations = 40;
  const std::string msg = expect_refused([&] { (void)plan_reach(*fm, o); }, {"error"});
  EXPECT_NE(msg.find("9"), std::string::npos) << "the message should give the 9 mm tolerance: " << msg;

  o.force = true;
  const ReachResult r = plan_reach(*fm, o);
  EXPECT_GT(r.predicted_error_m, kSuccessToleranceM);
  EXPECT_FALSE(r.solve.warnings.empty()) << "the overridden refusal becomes a warning";
  EXPECT_EQ(r.predicted, fm->predict(r.commands));
  EXPECT_EQ(r.beta, 0.005) << "beta < 0 means the thesis's NARX default";
  // The forced plan is still one lancio-rt accepts.
  auto p = to_plan(r, fm->fingerprint());
  round_trip(*p, controller_limits());

  // A looser tolerance accepts the same target... only if the error is within it: 2 m is enough.
  ReachOptions loose = o;
  loose.force = false;
  loose.tolerance_m = 2.0;
  const ReachResult rl = plan_reach(*fm, loose);
  EXPECT_TRUE(rl.solve.warnings.empty());
}

TEST(PlanReach, ForcedOutOfZoneTargetWarnsAndKeepsThePalmInside) {
  auto m = make_model(true);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  ReachOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = 60;
  o.target = {0.11, 0.40, 0.26};
  o.force = true;
  o.tolerance_m = 1.0;
  o.max_evaluations = 60;
  const ReachResult r = plan_reach(*fm, o);
  EXPECT_FALSE(r.solve.warnings.empty());
  EXPECT_EQ(r.beta, 0.001) << "beta < 0 means the thesis's LSTM default";
  EXPECT_GE(r.predicted.col(1).minCoeff(), 0.47);
  auto p = to_plan(r, fm->fingerprint());
  round_trip(*p, controller_limits());
}

TEST(PlanReach, RefusesBadStepCounts) {
  auto m = make_model(false);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  for (int steps : {1001, 5000, 1, 0, -3}) {
    SCOPED_TRACE("steps = " + std::to_string(steps));
    ReachOptions o;
    o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
    o.steps = steps;
    o.target = {0.11, 0.56, 0.27};
    expect_refused([&] { (void)plan_reach(*fm, o); }, {"steps"});
    ThrowOptions t;
    t.steps = steps;
    t.target = {0.11, 0.0, 0.6};
    expect_refused([&] { (void)plan_throw(*fm, t); }, {"steps"});
  }
}

TEST(PlanThrow, RefusesAHorizonWithoutAReleaseWindow) {
  auto m = make_model(false);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  ThrowOptions t;
  t.steps = 40;  // the leave range [37, 40-1-9] is empty
  t.target = {0.11, 0.0, 0.6};
  t.max_evaluations = 20;
  expect_refused([&] { (void)plan_throw(*fm, t); }, {"release window", "40"});
}

TEST(Algorithms, ParseAndName) {
  for (Algorithm a : {Algorithm::slsqp, Algorithm::ccsaq, Algorithm::mma, Algorithm::lbfgs})
    EXPECT_EQ(parse_algorithm(to_string(a)), a);
  EXPECT_EQ(to_string(Algorithm::slsqp), "slsqp");
  EXPECT_EQ(to_string(Algorithm::lbfgs), "lbfgs");
  expect_refused([] { (void)parse_algorithm("newton"); }, {"newton", "slsqp", "ccsaq", "mma", "lbfgs"});
  expect_refused([] { (void)parse_algorithm(""); }, {"slsqp"});
}

// ---- plan_throw -------------------------------------------------------------------------------------------
// Where the parabola crosses the height y going down (the later root).
Vec3 landing_at(const Vec3& b, const Vec3& v, double g, double y) {
  const double a = -0.5 * g, bb = v[1], c = b[1] - y;
  const double T = (-bb - std::sqrt(bb * bb - 4 * a * c)) / (2 * a);
  return {b[0] + v[0] * T, y, b[2] + v[2] * T};
}

class PlanThrowTest : public ::testing::TestWithParam<bool> {};

TEST_P(PlanThrowTest, FloorTargetInFront) {
  auto m = make_model(GetParam());
  auto fm = ForwardModel::create(*m, kSetupPalm);
  const int K = 100;
  ThrowOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = K;
  o.knots = 10;
  o.beta = 1e-5;
  o.ball_offset = {0.0, 0.03, 0.02};
  // The target: where the ball would land on the floor (Y = 0) if it left at the fastest step in [45, 85] of
  // a smooth command sequence, so the model can throw there by construction.
  const RowMatrix Uref = test::smooth_commands(K, 5, 40.0);
  const RowMatrix Yref = fm->predict(Uref);
  int fastest = 45;
  for (int k = 45; k <= 85; ++k)
    if ((Yref.row(k) - Yref.row(k - 1)).norm() > (Yref.row(fastest) - Yref.row(fastest - 1)).norm())
      fastest = k;
  const Vec3 pf = test::row3(Yref, fastest), pb = test::row3(Yref, fastest - 1);
  const Vec3 b{pf[0] + o.ball_offset[0], pf[1] + o.ball_offset[1], pf[2] + o.ball_offset[2]};
  const Vec3 v{(pf[0] - pb[0]) / kDt, (pf[1] - pb[1]) / kDt, (pf[2] - pb[2]) / kDt};
  o.target = landing_at(b, v, kGravity, 0.0);
  ASSERT_NEAR(o.target[1], 0.0, 1e-12);
  ASSERT_GT(std::hypot(v[0], v[1], v[2]), 0.05) << "the reference should throw, not drop";

  const ThrowResult r = plan_throw(*fm, o);
  ASSERT_EQ(r.commands.rows(), K);
  ASSERT_EQ(r.predicted.rows(), K);
  EXPECT_EQ(r.predicted, fm->predict(r.commands));
  expect_within_bounds(*fm, r.commands, o);
  EXPECT_LE(r.predicted_miss_m, o.tolerance_m);
  EXPECT_TRUE(r.solve.warnings.empty()) << r.solve.warnings.front();
  for (std::size_t a = 0; a < 3; ++a) EXPECT_EQ(r.target[a], o.target[a]);
  EXPECT_EQ(r.beta, o.beta);
  EXPECT_EQ(r.hand_open_lead_s, o.hand_open_lead_s);

  // The leave step: inside [round(delay/dt), K-1-round((lead-delay)/dt)] = [37, 90]; release 9 steps later.
  EXPECT_GE(r.leave_step, 37);
  EXPECT_LE(r.leave_step, K - 1 - 9);
  EXPECT_EQ(r.release_step, r.leave_step + 9);
  EXPECT_GE(r.release_step - 46, 0) << "the hand-open command must not be before step 0";

  // Release point, velocity, miss, flight time and landing: from the predicted rows at leave_step.
  const int L = r.leave_step;
  const Vec3 pl = test::row3(r.predicted, L), pp = test::row3(r.predicted, L - 1);
  const Vec3 rb{pl[0] + o.ball_offset[0], pl[1] + o.ball_offset[1], pl[2] + o.ball_offset[2]};
  const Vec3 rv{(pl[0] - pp[0]) / 0.01, (pl[1] - pp[1]) / 0.01, (pl[2] - pp[2]) / 0.01};
  for (std::size_t a = 0; a < 3; ++a) {
    EXPECT_NEAR(r.release_point[a], rb[a], 1e-12) << "axis " << a;
    EXPECT_NEAR(r.release_velocity[a], rv[a], 1e-9) << "axis " << a;
  }
  double t_star = -1;
  const double D = parabola_distance2(r.release_point, r.release_velocity, o.target, o.gravity, &t_star);
  EXPECT_NEAR(r.predicted_miss_m, std::sqrt(D), 1e-12);
  EXPECT_NEAR(r.flight_time_s, t_star, 1e-9);
  const Vec3 land = landing_at(r.release_point, r.release_velocity, o.gravity, o.target[1]);
  for (std::size_t a = 0; a < 3; ++a) EXPECT_NEAR(r.predicted_landing[a], land[a], 1e-9) << "axis " << a;
  // leave_step is the best step of the leave range.
  for (int k = 37; k <= K - 1 - 9; ++k) {
    const Vec3 a = test::row3(r.predicted, k), c = test::row3(r.predicted, k - 1);
    const Vec3 bk{a[0] + o.ball_offset[0], a[1] + o.ball_offset[1], a[2] + o.ball_offset[2]};
    const Vec3 vk{(a[0] - c[0]) / kDt, (a[1] - c[1]) / kDt, (a[2] - c[2]) / kDt};
    EXPECT_GE(parabola_distance2(bk, vk, o.target, o.gravity), D - 1e-15)
        << "step " << k << " is better than " << L;
  }

  // The plan file: release_step, the 0.46 s lead, everything else as in the result.
  auto p = to_plan(r, fm->fingerprint());
  auto parsed = round_trip(*p, controller_limits(o.limits));
  expect_plan_matches(*parsed, r.commands, r.predicted, o.target, fm->fingerprint());
  EXPECT_EQ(parsed->release_step, r.release_step);
  EXPECT_EQ(parsed->hand_open_lead_us, 460000u);
  EXPECT_GE(parsed->release_step - static_cast<int>(parsed->hand_open_lead_us / 10000), 0);
  EXPECT_FALSE(to_json(r).empty());
}

INSTANTIATE_TEST_SUITE_P(Models, PlanThrowTest, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool>& i) { return i.param ? "lstm" : "narx"; });

TEST(PlanThrow, OtherLeadAndDelayMoveTheReleaseWindow) {
  auto m = make_model(false);
  auto fm = ForwardModel::create(*m, kSetupPalm);
  ThrowOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = 80;
  o.hand_open_lead_s = 0.50;
  o.hand_open_delay_s = 0.30;
  o.target = {0.12, 0.0, 0.45};
  o.force = true;
  o.max_evaluations = 40;
  const ThrowResult r = plan_throw(*fm, o);
  // leave in [round(0.30/0.01), 80-1-round(0.20/0.01)] = [30, 59], release 20 steps later, hand open 50
  // before.
  EXPECT_GE(r.leave_step, 30);
  EXPECT_LE(r.leave_step, 59);
  EXPECT_EQ(r.release_step, r.leave_step + 20);
  EXPECT_EQ(r.hand_open_lead_s, 0.50);
  auto p = to_plan(r, fm->fingerprint());
  auto parsed = round_trip(*p, controller_limits());
  EXPECT_EQ(parsed->release_step, r.release_step);
  EXPECT_EQ(parsed->hand_open_lead_us, 500000u);
  EXPECT_GE(parsed->release_step - 50, 0);
  EXPECT_LT(parsed->release_step, parsed->steps);
}

// ---- limits_from_config -----------------------------------------------------------------------------------
std::filesystem::path temp_file(const std::string& name, const std::string& text) {
  const auto path = std::filesystem::temp_directory_path() /
                    ("lancio-planner-test-" + std::to_string(::getpid()) + "-" + name + ".toml");
  std::ofstream(path) << text;
  return path;
}

TEST(LimitsFromConfig, TheExampleGivesTheDefaults) {
  const Limits l = limits_from_config(LANCIO_EXAMPLE_CONFIG);
  const Limits d;
  EXPECT_EQ(l.max_command, d.max_command);
  EXPECT_EQ(l.setup_deg, d.setup_deg);
  EXPECT_EQ(l.soft_min_deg, d.soft_min_deg);
  EXPECT_EQ(l.soft_max_deg, d.soft_max_deg);
  EXPECT_EQ(l.setup_palm, d.setup_palm);
  EXPECT_EQ(l.zone_y_min, d.zone_y_min);
  EXPECT_EQ(l.zone_y_max, d.zone_y_max);
  EXPECT_EQ(l.zone_margin_m, d.zone_margin_m);
  EXPECT_EQ(l.joint_margin_deg, d.joint_margin_deg);
}

TEST(LimitsFromConfig, ReadsOtherValuesAndKeepsDefaultsForMissingKeys) {
  const auto path = temp_file("other",
                              "[arm]\n"
                              "max_velocity_deg_s = [50, 60, 70, 80, 90, 100, 110]\n"
                              "setup_palm = [0.1, 0.55, 0.25]\n"
                              "[safety]\n"
                              "zone_y = [0.5, 0.75]\n");
  const Limits l = limits_from_config(path.string());
  std::filesystem::remove(path);
  EXPECT_EQ(l.max_command, (Vec7{50, 60, 70, 80, 90, 100, 110}));
  EXPECT_EQ(l.setup_palm, (Vec3{0.1, 0.55, 0.25}));
  EXPECT_EQ(l.zone_y_min, 0.5);
  EXPECT_EQ(l.zone_y_max, 0.75);
  EXPECT_EQ(l.setup_deg, Limits{}.setup_deg);
  EXPECT_EQ(l.soft_min_deg, Limits{}.soft_min_deg);
}

TEST(LimitsFromConfig, RefusesBadValuesNamingTheKey) {
  struct Bad {
    const char* name;
    const char* text;
    const char* key;
  };
  const Bad bad[] = {
      {"six", "[arm]\nmax_velocity_deg_s = [100, 100, 100, 100, 100, 100]\n", "max_velocity_deg_s"},
      {"string", "[arm]\nsetup_deg = \"up\"\n", "setup_deg"},
      {"palm", "[arm]\nsetup_palm = [0.1, 0.5]\n", "setup_palm"},
      {"zone", "[safety]\nzone_y = [0.8]\n", "zone_y"},
  };
  for (const Bad& b : bad) {
    SCOPED_TRACE(b.name);
    const auto path = temp_file(b.name, b.text);
    expect_refused([&] { (void)limits_from_config(path.string()); }, {b.key, path.filename().c_str()});
    std::filesystem::remove(path);
  }
  const auto syntax = temp_file("syntax", "[arm\nmax_velocity_deg_s = [\n");
  expect_refused([&] { (void)limits_from_config(syntax.string()); }, {syntax.filename().c_str()});
  std::filesystem::remove(syntax);
  expect_refused([] { (void)limits_from_config("/nonexistent/lancio-rt.toml"); },
                 {"/nonexistent/lancio-rt.toml"});
}

}  // namespace
}  // namespace lancio::planner
