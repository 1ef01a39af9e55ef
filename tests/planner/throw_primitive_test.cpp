// plan_throw_primitive: the objective's gradient against finite differences, throws through a kinematic model
// (the palm = forward kinematics of the integrated commands: what a perfect learned model of a stiff arm
// would predict) that land on their targets, the release-time robustness, the calibration's effect, refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "lancio/host/planner.hpp"
#include "lancio/sim/arm_world.hpp"
#include "models.hpp"

namespace lancio::planner::test {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Y(k) = FK(setup + dt sum_{i<=k} u(i)): the arm tracks its commands perfectly.
class KinematicModel final : public ForwardModel {
 public:
  model::Kind kind() const override { return model::Kind::narx; }
  RowMatrix predict(const RowMatrix& U) override {
    RowMatrix Y(U.rows(), 3);
    std::array<double, 7> q = setup();
    for (Eigen::Index k = 0; k < U.rows(); ++k) {
      for (int j = 0; j < 7; ++j) q[j] += kDt * U(k, j) * kDeg;
      const Eigen::Vector3d p = sim::palm_forward_kinematics(q);
      Y.row(k) = p.transpose();
    }
    return Y;
  }
  double loss_and_gradient(const RowMatrix& U, const TrajectoryLoss& loss, RowMatrix* dL_dU,
                           RowMatrix* Y_out) override {
    const RowMatrix Y = predict(U);
    RowMatrix dY = RowMatrix::Zero(Y.rows(), 3);
    const double value = loss(Y, dY);
    if (dL_dU) {
      // dL/du(m) = dt sum_{k>=m} J(q_k)^T dL/dY(k), J by central differences of the forward kinematics.
      dL_dU->setZero(U.rows(), 7);
      std::array<double, 7> q = setup();
      std::vector<Eigen::Matrix<double, 1, 7>> g(static_cast<std::size_t>(U.rows()));
      for (Eigen::Index k = 0; k < U.rows(); ++k) {
        for (int j = 0; j < 7; ++j) q[j] += kDt * U(k, j) * kDeg;
        for (int j = 0; j < 7; ++j) {
          auto a = q, b = q;
          a[j] += 1e-6;
          b[j] -= 1e-6;
          const Eigen::Vector3d d =
              (sim::palm_forward_kinematics(a) - sim::palm_forward_kinematics(b)) / 2e-6;
          g[static_cast<std::size_t>(k)][j] = dY.row(k).dot(d.transpose()) * kDeg * kDt;
        }
      }
      Eigen::Matrix<double, 1, 7> acc = Eigen::Matrix<double, 1, 7>::Zero();
      for (Eigen::Index k = U.rows() - 1; k >= 0; --k) {
        acc += g[static_cast<std::size_t>(k)];
        dL_dU->row(k) = acc;
      }
    }
    if (Y_out) *Y_out = Y;
    return value;
  }

 private:
  static std::array<double, 7> setup() {
    std::array<double, 7> q{-30, 30, 20, 50, 0, 0, 0};
    for (auto& v : q) v *= kDeg;
    return q;
  }
};

throwing::Primitive guess() {
  throwing::Primitive p;
  p.runup_deg = {30, 38.7, 12.5, -23.7, -2.5, 17, 9.4};
  p.burst = {{-120, 120, -120, 120, 60, -60, -60}};
  p.runup_steps = 100;
  p.pause_steps = 15;
  p.burst_steps = 30;
  p.tail_steps = 40;
  return p;
}

PrimitiveThrowOptions options(const Vec3& target, double sd) {
  PrimitiveThrowOptions o;
  o.target = target;
  o.initial = guess();
  o.delay = {0.37, sd, 0.32, 0.425};
  o.max_evaluations = 150;
  o.limits.max_command = {200, 200, 200, 200, 100, 100, 100};
  return o;
}

// The objective's analytic gradient (BPTT through the model, the calibration's Jacobian) against central
// differences, at the guess, with the calibration c.
void expect_gradient_matches_finite_differences(const throwing::Calibration& c) {
  KinematicModel m;
  PrimitiveThrowOptions o = options({0.2, 0.0, 0.6}, 0.025);
  o.calibration = &c;
  const int h = o.initial.burst_start() + o.initial.burst_steps / 2 - 37;
  auto obj = primitive_throw_objective(m, o, h);
  ASSERT_EQ(obj->variables(), 14);
  std::vector<double> x(14);
  for (int j = 0; j < 7; ++j)
    x[static_cast<std::size_t>(j)] = o.initial.runup_deg[j],
    x[static_cast<std::size_t>(7 + j)] = o.initial.burst[0][j];
  std::vector<double> g;
  obj->evaluate(x, &g);
  for (int i = 0; i < 14; ++i) {
    auto a = x, b = x;
    const double step = i < 7 ? 1e-4 : 1e-3;
    a[static_cast<std::size_t>(i)] += step;
    b[static_cast<std::size_t>(i)] -= step;
    const double fd = (obj->evaluate(a, nullptr) - obj->evaluate(b, nullptr)) / (2 * step);
    EXPECT_NEAR(g[static_cast<std::size_t>(i)], fd, 1e-4 * std::max(1.0, std::abs(fd))) << "variable " << i;
  }
}

TEST(PrimitiveThrow, ObjectiveGradientMatchesFiniteDifferences) {
  throwing::Calibration c;  // the release-state basis (older model files)
  c.throws = 3;
  c.w << 0.01, 0.02, -0.03, 0.04, 0.01, 0.05, 0.002, -0.02, 0.01, 0.03, -0.01, 0.02, 0.06, -0.001;
  c.p_ref = {0.3, 0.6, 0.1};
  expect_gradient_matches_finite_differences(c);
}

TEST(PrimitiveThrow, ObjectiveGradientMatchesFiniteDifferencesWithALandingCalibration) {
  throwing::Calibration c;
  c.basis = throwing::CalibrationBasis::landing;
  c.throws = 3;
  c.w << 0.05, -0.02, 0, 0, 0, 0, 0.01, 0.03, 0.08, 0, 0, 0, 0, -0.02;
  c.p_ref = {0.2, 0.0, 0.55};
  expect_gradient_matches_finite_differences(c);
}

// A family of the first four joints on the base plan for centre, and the limits its throws are planned with
// (the hand's release-delay sd sd).
throwing::ThrowFamily family_of(const PrimitiveThrowResult& base, const Vec3& centre) {
  throwing::ThrowFamily f;
  f.base = base.primitive;
  f.centre = centre;
  f.joints = {true, true, true, true, false, false, false};
  return f;
}
Limits family_limits(double sd) {
  Limits limits;
  limits.max_command = {200, 200, 200, 200, 100, 100, 100};
  limits.release_delay = {0.37, sd, 0.32, 0.425};
  return limits;
}

TEST(PrimitiveThrow, AFamilysThrowsKeepItsBaseAndNeighbouringTargetsGetNeighbouringPlans) {
  KinematicModel m;
  const Vec3 centre{0.22, 0.0, 0.55};
  const PrimitiveThrowResult base = plan_throw_primitive(m, options(centre, 0.0));
  ASSERT_LT(base.nominal_miss_m, 0.01);
  throwing::ThrowFamily f = family_of(base, centre);
  f.calibration = throwing::Calibration{};
  f.calibration->throws = 3;
  f.calibration->basis = throwing::CalibrationBasis::landing;
  f.calibration->p_ref = centre;
  const std::vector<throwing::ThrowFamily> families{f};
  const Limits limits = family_limits(0.0);
  std::vector<PrimitiveThrowResult> plans;
  for (double dz : {0.02, 0.04}) {
    ThrowGuessOptions g;
    std::string source;
    PrimitiveThrowOptions o = primitive_throw_options(m, {centre[0], 0.0, centre[2] + dz}, limits, nullptr,
                                                      nullptr, g, &source, &families);
    EXPECT_NE(source.find("throw family 1 of 1"), std::string::npos) << source;
    EXPECT_EQ(o.calibration, &*families[0].calibration);  // the family's own
    EXPECT_FALSE(o.plan_runup);
    EXPECT_TRUE(o.fixed_hand_open);
    EXPECT_GE(o.limits.zone_margin_m, f.zone_margin_m);
    o.max_evaluations = 150;
    plans.push_back(plan_throw_primitive(m, o));
    const PrimitiveThrowResult& r = plans.back();
    EXPECT_LT(r.nominal_miss_m, 0.01) << dz;
    EXPECT_EQ(r.primitive.hand_open_step, base.primitive.hand_open_step);
    for (int j = 0; j < 7; ++j) {
      EXPECT_DOUBLE_EQ(r.primitive.runup_deg[j], base.primitive.runup_deg[j]) << j;
      if (j < 4) continue;  // the others are not the family's: the base's burst
      for (int s2 = 0; s2 < std::min(base.primitive.shapes(), r.primitive.shapes()); ++s2)
        EXPECT_DOUBLE_EQ(r.primitive.burst[s2][j], base.primitive.burst[s2][j]) << j;
    }
    g.calibrate = false;
    EXPECT_EQ(
        primitive_throw_options(m, r.target, limits, nullptr, nullptr, g, nullptr, &families).calibration,
        nullptr);
  }
  // 2 cm further, then 2 cm further again: the second step changes the plan about as much as the first.
  // The guess gets a second (zero) shape when it has one (ThrowGuessOptions::min_shapes): a shape one
  // primitive lacks counts as zero.
  auto change = [](const throwing::Primitive& a, const throwing::Primitive& b) {
    double d = 0;
    for (int s2 = 0; s2 < std::max(a.shapes(), b.shapes()); ++s2)
      for (int j = 0; j < 7; ++j) {
        const double x = s2 < a.shapes() ? a.burst[s2][j] : 0.0, y = s2 < b.shapes() ? b.burst[s2][j] : 0.0;
        d += (x - y) * (x - y);
      }
    return std::sqrt(d);
  };
  const double first = change(plans[0].primitive, base.primitive);
  const double second = change(plans[1].primitive, plans[0].primitive);
  EXPECT_GT(first, 0.1);
  EXPECT_LT(second, 2.0 * first);
  EXPECT_GT(second, 0.5 * first);
}

// A family with a hand-open search: its throws screen the base's step +- that many, and the plan's step
// stays within that (the polish does not step outside the screened window).
TEST(PrimitiveThrow, AFamilysHandOpenSearchMovesTheReleaseOnlyThatFar) {
  KinematicModel m;
  const Vec3 centre{0.22, 0.0, 0.55};
  const PrimitiveThrowResult base = plan_throw_primitive(m, options(centre, 0.0));
  throwing::ThrowFamily f = family_of(base, centre);
  f.hand_open_search = 2;
  const std::vector<throwing::ThrowFamily> families{f};
  const Limits limits = family_limits(0.025);
  ThrowGuessOptions g;
  PrimitiveThrowOptions o = primitive_throw_options(m, {centre[0], 0.0, centre[2] + 0.06}, limits, nullptr,
                                                    nullptr, g, nullptr, &families);
  EXPECT_FALSE(o.fixed_hand_open);
  EXPECT_EQ(o.hand_open_search, 2);
  EXPECT_EQ(o.initial.hand_open_step, base.primitive.hand_open_step);
  o.max_evaluations = 150;
  o.force = true;  // the step's range is the point here, not the miss
  const PrimitiveThrowResult r = plan_throw_primitive(m, o);
  EXPECT_LE(std::abs(r.primitive.hand_open_step - base.primitive.hand_open_step), 3);
  EXPECT_LE(std::abs(r.primitive.hand_open_step - base.primitive.hand_open_step), 2);
  f.hand_open_search = 0;  // none: the base's step, not searched
  const std::vector<throwing::ThrowFamily> fixed{f};
  EXPECT_TRUE(
      primitive_throw_options(m, centre, limits, nullptr, nullptr, g, nullptr, &fixed).fixed_hand_open);
}

// A family's path residual is the arm's path less the model's: the planner aims and spreads with the path
// it predicts plus the residual, and the plan's predicted palm is that path.
TEST(PrimitiveThrow, AFamilysPathResidualIsAddedToThePathItPlansWith) {
  KinematicModel m;
  const Vec3 centre{0.22, 0.0, 0.55};
  const PrimitiveThrowResult base = plan_throw_primitive(m, options(centre, 0.0));
  throwing::ThrowFamily f = family_of(base, centre);
  const Limits limits = family_limits(0.0);
  const throwing::ReleaseDelay& delay = limits.release_delay;
  const auto [first, last] = throwing::release_steps(f.base, 0, delay, kDt);
  // The arm throws 5 cm further forward (Z) than the model says, over the whole release window.
  throwing::PathResidual r;
  r.first_step = first;
  r.throws = 9;
  r.offset.assign(static_cast<std::size_t>(last - first + 1), Vec3{0.0, 0.0, 0.05});
  f.path_residual = r;
  const std::vector<throwing::ThrowFamily> families{f};
  ThrowGuessOptions g;
  std::string source;
  PrimitiveThrowOptions o =
      primitive_throw_options(m, centre, limits, nullptr, nullptr, g, &source, &families);
  EXPECT_EQ(o.path_residual, &*families[0].path_residual);
  EXPECT_NE(source.find("path residual of 9 throws"), std::string::npos) << source;
  o.max_evaluations = 150;
  const PrimitiveThrowResult with = plan_throw_primitive(m, o);
  EXPECT_EQ(with.path_residual_throws, 9);
  // The predicted palm is the model's plus the residual where it is learned, the model's elsewhere.
  const RowMatrix model_path = m.predict(with.commands);
  EXPECT_NEAR(with.predicted(first, 2) - model_path(first, 2), 0.05, 1e-9);
  EXPECT_NEAR(with.predicted(first - 1, 2) - model_path(first - 1, 2), 0.0, 1e-12);
  // It lands on the target through the corrected path, so the model alone (the base's plan) lands 5 cm
  // short of it: the plan changed to throw shorter.
  EXPECT_LT(with.nominal_miss_m, 0.01);
  const double t = with.primitive.hand_open_step * kDt + delay.mean_s;
  const throwing::PalmAt s = throwing::palm_at(model_path, limits.setup_palm, t, kDt);
  const throwing::Landing alone = throwing::land(s.p, s.v, centre[1]);
  EXPECT_NEAR(alone.point[2], centre[2] - 0.05, 0.015);
  // Without the calibration (lancio plan throw --no-calibration) the residual is not used either.
  g.calibrate = false;
  EXPECT_EQ(primitive_throw_options(m, centre, limits, nullptr, nullptr, g, nullptr, &families).path_residual,
            nullptr);
}

TEST(PrimitiveThrow, LandsOnTargetsThroughAKinematicModel) {
  KinematicModel m;
  for (const Vec3 target : {Vec3{0.22, 0.0, 0.55}, Vec3{0.15, 0.0, 0.65}, Vec3{0.30, 0.0, 0.50}}) {
    const PrimitiveThrowResult r = plan_throw_primitive(m, options(target, 0.0));
    EXPECT_LT(r.nominal_miss_m, 0.01) << "target z " << target[2];
    EXPECT_EQ(r.release_step, r.primitive.hand_open_step + 46);
    EXPECT_EQ(r.commands.rows(), r.primitive.steps());
    // The plan file carries the release step and lead.
    const auto plan = to_plan(r, 7);
    EXPECT_EQ(plan->release_step, r.release_step);
    EXPECT_EQ(plan->hand_open_lead_us, 460000u);
  }
}

TEST(PrimitiveThrow, TheRobustPlanMissesLessOverTheReleaseDelay) {
  KinematicModel m;
  const Vec3 target{0.2, 0.0, 0.6};
  const PrimitiveThrowResult nominal = plan_throw_primitive(m, options(target, 0.0));
  const PrimitiveThrowResult robust = plan_throw_primitive(m, options(target, 0.025));
  // Score the nominal plan under the spread delay.
  PrimitiveThrowOptions o = options(target, 0.025);
  auto obj = primitive_throw_objective(m, o, nominal.primitive.hand_open_step);
  std::vector<double> x(14);
  for (int j = 0; j < 7; ++j)
    x[static_cast<std::size_t>(j)] = nominal.primitive.runup_deg[j],
    x[static_cast<std::size_t>(7 + j)] = nominal.primitive.burst[0][j];
  const double nominal_expected = std::sqrt(obj->evaluate(x, nullptr));
  std::printf(
      "expected miss over the delay (sd 25 ms): nominal plan %.1f mm, robust plan %.1f mm (spread %.1f mm)\n",
      nominal_expected * 1e3, robust.expected_miss_m * 1e3, robust.landing_spread_m * 1e3);
  EXPECT_LT(robust.expected_miss_m, nominal_expected);
  EXPECT_LT(robust.expected_miss_m, 0.05);
}

TEST(PrimitiveThrow, AMeasuredReleaseDelayTravelsWithTheModelAndReplacesTheConfigurations) {
  // A hand measured to let go at the same instant every time, stored in a model file's attachment.
  throwing::MeasuredReleaseDelay measured;
  measured.delay = {0.371, 0.0, 0.371, 0.371};
  measured.throws = 12;
  const auto net = narx_model();
  const std::string path = ::testing::TempDir() + "measured_delay.lncm";
  write_model_file(path, *net, attachment_with_release_delay("{\"note\": 1}", measured));
  const ModelFile mf = read_model_file(path);
  ASSERT_TRUE(mf.release_delay.has_value());
  EXPECT_EQ(mf.release_delay->delay.mean_s, 0.371);
  EXPECT_EQ(mf.release_delay->throws, 12);
  EXPECT_NE(mf.attachment.find("note"), std::string::npos);  // the rest of the attachment kept
  std::string from;
  const Limits configured;  // the configuration's: sd 25 ms
  const Limits with = with_release_delay(configured, mf.release_delay, &from);
  EXPECT_EQ(with.release_delay.sd_s, 0.0);
  EXPECT_EQ(with.release_delay.mean_s, 0.371);
  EXPECT_EQ(from, "measured on 12 practice throws: mean 0.371 s, sd 0.0 ms, in [0.371, 0.371] s");
  EXPECT_EQ(with_release_delay(configured, std::nullopt, &from).release_delay.sd_s, 0.025);
  EXPECT_EQ(from.rfind("the configuration's: mean 0.370 s, sd 25.0 ms", 0), 0u) << from;
  // Removed again (calibrate --release-delay config), the rest kept.
  const std::string without = attachment_with_release_delay(mf.attachment, std::nullopt);
  EXPECT_EQ(without.find("throw_release_delay"), std::string::npos);
  EXPECT_NE(without.find("note"), std::string::npos);
  // A stored one that is no delay distribution: the file is refused, naming it.
  auto bad = nlohmann::json::parse(mf.attachment);
  bad["throw_release_delay"]["sd_s"] = -1;
  write_model_file(path, *net, bad.dump());
  try {
    (void)read_model_file(path);
    ADD_FAILURE() << "a negative sd was accepted";
  } catch (const PlanRefused& e) {
    EXPECT_NE(std::string(e.what()).find("throw release delay sd_s"), std::string::npos) << e.what();
  }

  // The planner weighs the landing over the delay it is given: with the fixed one the expected miss is the
  // nominal one (no spread), and the plan's summary says which distribution it was.
  KinematicModel m;
  PrimitiveThrowOptions o = options({0.2, 0.0, 0.6}, 0.0);
  o.delay = with.release_delay;
  const PrimitiveThrowResult r = plan_throw_primitive(m, o);
  EXPECT_EQ(r.landing_spread_m, 0.0);
  EXPECT_NEAR(r.expected_miss_m, r.nominal_miss_m, 1e-12);
  const auto j = nlohmann::json::parse(to_json(r));
  EXPECT_EQ(j.at("release_delay").at("mean_s").get<double>(), 0.371);
  EXPECT_EQ(j.at("release_delay").at("sd_s").get<double>(), 0.0);
}

TEST(PrimitiveThrow, RefusesATargetOutsideTheEnvelopeNamingTheDistance) {
  KinematicModel m;
  throwing::Envelope e;
  e.boundary = {{0.0, 0.4}, {0.4, 0.4}, {0.4, 0.9}, {0.0, 0.9}};
  PrimitiveThrowOptions o = options({0.2, 0.0, 1.1}, 0.0);
  o.envelope = &e;
  try {
    (void)plan_throw_primitive(m, o);
    FAIL() << "not refused";
  } catch (const PlanRefused& err) {
    EXPECT_NE(std::string(err.what()).find("outside the throwing envelope, 200 mm beyond its edge"),
              std::string::npos)
        << err.what();
  }
  o.force = true;
  const auto r = plan_throw_primitive(m, o);
  ASSERT_TRUE(r.envelope_distance_m);
  EXPECT_NEAR(*r.envelope_distance_m, -0.2, 1e-9);
}

}  // namespace
}  // namespace lancio::planner::test
