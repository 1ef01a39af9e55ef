// lancio::throwing: the primitive's commands, ballistics and its Jacobian, the palm between ticks, the
// release-delay quadrature and the measured delay, the landing calibration's fit (both bases), the throw
// family's file, the envelope geometry.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>

#include "lancio/host/throwing.hpp"

namespace lancio::throwing {
namespace {

// A practice throw from a random release state of the model (predicted_landing: its ballistic landing), the
// ball landing where the model says. narrow: the release-state tests' spread; else the landing-basis tests'
// wider one. Draws six uniforms from rng, in the order p, v.
PracticeThrow random_practice_throw(std::mt19937_64& rng, bool narrow) {
  std::uniform_real_distribution<double> u(-1, 1);
  PracticeThrow t;
  if (narrow) {
    t.release_p = {0.3 + 0.02 * u(rng), 0.6 + 0.02 * u(rng), 0.15 + 0.02 * u(rng)};
    t.release_v = {0.2 * u(rng), 1.2 + 0.2 * u(rng), 1.0 + 0.3 * u(rng)};
  } else {
    t.release_p = {0.3 + 0.05 * u(rng), 0.6 + 0.03 * u(rng), 0.15 + 0.03 * u(rng)};
    t.release_v = {0.3 * u(rng), 1.0 + 0.3 * u(rng), 0.8 + 0.4 * u(rng)};
  }
  t.predicted_landing = land(t.release_p, t.release_v, 0.0).point;
  t.landing = t.predicted_landing;
  return t;
}

Primitive sample_primitive() {
  Primitive p;
  p.runup_deg = {30, 38.7, 12.5, -23.7, -2.5, 17, 9.4};
  p.burst = {{-150, 150, -150, 150, 80, -80, -80}};
  p.runup_steps = 100;
  p.pause_steps = 15;
  p.burst_steps = 30;
  p.tail_steps = 40;
  return p;
}

TEST(Primitive, RunUpEndsAtItsPostureAndTheBurstStartsAndEndsAtRest) {
  const Primitive p = sample_primitive();
  const RowMatrix u = p.commands();
  ASSERT_EQ(u.rows(), p.steps());
  const RowMatrix q = p.excursion();
  for (int j = 0; j < 7; ++j) {
    EXPECT_NEAR(q(p.runup_steps - 1, j), p.runup_deg[j], 1e-9) << "joint " << j;
    EXPECT_NEAR(q(p.burst_start() - 1, j), p.runup_deg[j], 1e-9) << "the pause is at rest";
    // The burst moves the joint by peak x duration / 2.
    EXPECT_NEAR(q(p.steps() - 1, j) - p.runup_deg[j], p.burst[0][j] * p.burst_steps * 0.01 / 2, 1e-9);
    EXPECT_LT(std::abs(u(p.burst_start(), j)), 0.02 * std::abs(p.burst[0][j]) + 1e-12) << "starts near rest";
    EXPECT_NEAR(std::abs(u(p.burst_start() + p.burst_steps / 2, j)), std::abs(p.burst[0][j]),
                0.01 * std::abs(p.burst[0][j]));
    EXPECT_EQ(u(p.steps() - 1, j), 0.0);
  }
  // Two shapes: the second starts half a shape later and adds its own displacement.
  Primitive two = p;
  two.burst.push_back({10, 0, 0, 0, 0, 0, -20});
  EXPECT_EQ(two.burst_span(), p.burst_steps + p.burst_steps / 2);
  EXPECT_EQ(two.steps(), p.steps() + p.burst_steps / 2);
  const RowMatrix q2 = two.excursion();
  EXPECT_NEAR(q2(two.steps() - 1, 6) - q(p.steps() - 1, 6), -20 * p.burst_steps * 0.01 / 2, 1e-9);
  const Primitive back = primitive_from_json(to_json(two));
  EXPECT_EQ(back.runup_deg, two.runup_deg);
  EXPECT_EQ(back.burst, two.burst);
  EXPECT_EQ(back.steps(), two.steps());
  Primitive bad = p;
  bad.burst_steps = 2;
  EXPECT_THROW(check(bad), std::invalid_argument);
  bad = p;
  bad.tail_steps = 900;
  EXPECT_THROW(check(bad), std::invalid_argument);
  EXPECT_THROW(primitive_from_json(R"({"runup_deg":[1,2]})"), std::invalid_argument);
}

TEST(Ballistics, LandingMatchesAStepwiseFlightAndItsJacobianFiniteDifferences) {
  const Vec3 p{0.3, 0.6, 0.15}, v{-0.2, 1.3, 1.1};
  const Landing l = land(p, v, 0.0);
  ASSERT_TRUE(l.reaches);
  // Stepwise integration of the same flight (1 us steps).
  Vec3 x = p, w = v;
  double t = 0;
  while (x[1] > 0) {
    const double h = 1e-6;
    for (int a = 0; a < 3; ++a) x[a] += w[a] * h - (a == 1 ? 0.5 * kGravity * h * h : 0.0);
    w[1] -= kGravity * h;
    t += h;
  }
  EXPECT_NEAR(l.point[0], x[0], 1e-5);
  EXPECT_NEAR(l.point[2], x[2], 1e-5);
  EXPECT_NEAR(l.flight_s, t, 1e-5);
  EXPECT_EQ(l.point[1], 0.0);
  const double h = 1e-7;
  for (int c = 0; c < 6; ++c) {
    Vec3 pa = p, va = v, pb = p, vb = v;
    (c < 3 ? pa[c] : va[c - 3]) += h;
    (c < 3 ? pb[c] : vb[c - 3]) -= h;
    const Landing a = land(pa, va, 0.0), b = land(pb, vb, 0.0);
    for (int r : {0, 2})
      EXPECT_NEAR(l.jacobian(r, c), (a.point[r] - b.point[r]) / (2 * h), 1e-6) << r << "," << c;
  }
  // Below the plane and going down: no crossing ahead.
  EXPECT_FALSE(land({0, -0.1, 0}, {0, -1, 0}, 0.0).reaches);
}

TEST(PalmAt, ExactOnAQuadraticTrajectoryBetweenTicks) {
  const double dt = 0.01;
  auto y_of = [](double t) {
    return Vec3{0.1 + 0.3 * t - 2.0 * t * t, 0.5 + 1.1 * t + 4.0 * t * t, 0.2 - 0.7 * t};
  };
  RowMatrix Y(50, 3);
  for (int k = 0; k < 50; ++k) {
    const Vec3 y = y_of((k + 1) * dt);
    for (int a = 0; a < 3; ++a) Y(k, a) = y[a];
  }
  const Vec3 y0 = y_of(0);
  for (double t : {0.004, 0.0123, 0.2, 0.2057, 0.4321}) {
    const PalmAt s = palm_at(Y, y0, t, dt);
    const Vec3 e = y_of(t);
    const Vec3 ev{0.3 - 4.0 * t, 1.1 + 8.0 * t, -0.7};
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(s.p[a], e[a], 1e-12) << t;
      EXPECT_NEAR(s.v[a], ev[a], 1e-9) << t;
    }
  }
}

TEST(ReleaseDelay, NodesAreAWeightedTruncatedNormal) {
  const ReleaseDelay d{0.37, 0.025, 0.32, 0.425};
  const auto nodes = d.nodes(15);
  ASSERT_EQ(nodes.size(), 15u);
  double sum = 0, mean = 0;
  for (const auto& [x, w] : nodes) {
    EXPECT_GE(x, 0.32);
    EXPECT_LE(x, 0.425);
    sum += w;
    mean += w * x;
  }
  EXPECT_NEAR(sum, 1.0, 1e-12);
  EXPECT_NEAR(mean, 0.3712, 0.002);  // the truncation at 0.32 / 0.425 moves the mean up a little
  const ReleaseDelay fixed{0.37, 0, 0.32, 0.425};
  ASSERT_EQ(fixed.nodes(9).size(), 1u);
  EXPECT_EQ(fixed.nodes(9)[0].first, 0.37);
}

TEST(ReleaseDelay, MeasuredIsTheSamplesDistributionAndRoundTrips) {
  // 400 draws of a known normal: the measured mean and sd are the draws' (to sampling error), the range
  // their extremes; fewer than the minimum gives none.
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0.37, 0.02);
  std::vector<double> delays;
  for (int i = 0; i < 400; ++i) delays.push_back(n(rng));
  const auto m = measure_release_delay(delays);
  ASSERT_TRUE(m.has_value());
  EXPECT_EQ(m->throws, 400);
  EXPECT_NEAR(m->delay.mean_s, 0.37, 3 * 0.02 / 20);
  EXPECT_NEAR(m->delay.sd_s, 0.02, 0.002);
  EXPECT_EQ(m->delay.min_s, *std::min_element(delays.begin(), delays.end()));
  EXPECT_EQ(m->delay.max_s, *std::max_element(delays.begin(), delays.end()));
  EXPECT_FALSE(measure_release_delay({0.37, 0.37, 0.37}).has_value());  // 3 < kMinReleaseDelayThrows
  EXPECT_FALSE(measure_release_delay({}).has_value());
  // A hand that lets go at the same instant every time: sd 0, one quadrature node.
  const auto fixed = measure_release_delay(std::vector<double>(12, 0.37));
  ASSERT_TRUE(fixed.has_value());
  EXPECT_EQ(fixed->delay.sd_s, 0.0);
  EXPECT_EQ(fixed->delay.nodes(9).size(), 1u);
  EXPECT_THROW(measure_release_delay({0.37, -0.1}), std::invalid_argument);
  EXPECT_THROW(measure_release_delay({0.37, NAN}), std::invalid_argument);
  EXPECT_THROW(measure_release_delay({0.37, 3.0}), std::invalid_argument);

  MeasuredReleaseDelay d = *m;
  d.fitted_with = "test";
  const MeasuredReleaseDelay back = release_delay_from_json(to_json(d));
  EXPECT_EQ(back.delay.mean_s, d.delay.mean_s);
  EXPECT_EQ(back.delay.sd_s, d.delay.sd_s);
  EXPECT_EQ(back.delay.min_s, d.delay.min_s);
  EXPECT_EQ(back.delay.max_s, d.delay.max_s);
  EXPECT_EQ(back.throws, 400);
  EXPECT_EQ(back.fitted_with, "test");
  // Each way a stored one cannot be a delay distribution is refused, naming the field.
  auto refused = [&](const char* key, nlohmann::json value, const char* names) {
    auto j = nlohmann::json::parse(to_json(d));
    j[key] = value;
    try {
      (void)release_delay_from_json(j.dump());
      ADD_FAILURE() << key << " = " << value << " was accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(names), std::string::npos) << e.what();
    }
  };
  refused("mean_s", 0.9, "mean_s");  // outside [min, max]
  refused("sd_s", -0.01, "sd_s");
  refused("min_s", 0.0, "min_s");
  refused("max_s", 2.5, "max_s");
  refused("throws", 0, "throws");
  refused("mean_s", "soon", "throw release delay");
  EXPECT_EQ(describe(ReleaseDelay{0.37, 0.025, 0.32, 0.425}),
            "mean 0.370 s, sd 25.0 ms, in [0.320, 0.425] s");
}

TEST(ReleaseDelay, AMeasuredOneDiffersFromThePlannedOneBeyondItsSamplingError) {
  const ReleaseDelay configured{0.37, 0.025, 0.32, 0.425};
  auto measured = [](double mean, double sd, int n) {
    MeasuredReleaseDelay m;
    m.delay = {mean, sd, mean - 2 * sd, mean + 2 * sd};
    m.throws = n;
    return m;
  };
  // What 160 throws of lancio-sim's icub hand measured (mean 0.375 s, sd 21.7 ms): the configuration's, to
  // sampling error and the release instant's definition.
  EXPECT_FALSE(differs(measured(0.375, 0.0217, 160), configured));
  EXPECT_FALSE(differs(measured(0.376, 0.0197, 40), configured));
  // The ideal hand (a fixed delay) against the configuration's 25 ms spread, and a hand 20 ms slower.
  EXPECT_TRUE(differs(measured(0.3696, 0.0002, 40), configured));
  EXPECT_TRUE(differs(measured(0.39, 0.025, 160), configured));
  // A fixed delay planned over itself.
  EXPECT_FALSE(differs(measured(0.3696, 0.0002, 40), ReleaseDelay{0.3697, 0.0002, 0.369, 0.370}));
}

TEST(Calibration, RecoversALinearResidualAndRoundTrips) {
  std::mt19937_64 rng(3);
  std::vector<PracticeThrow> throws;
  for (int i = 0; i < 20; ++i) {
    PracticeThrow t = random_practice_throw(rng, true);
    // The truth: the ball flies 8 % faster forward than predicted, plus a 2 cm lateral offset.
    Vec3 v = t.release_v;
    v[2] *= 1.08;
    t.landing = land(t.release_p, v, 0.0).point;
    t.landing[0] += 0.02;
    throws.push_back(t);
  }
  const Calibration c = fit_calibration(throws, 1e-6, {}, CalibrationBasis::release_state);
  EXPECT_EQ(c.throws, 20);
  EXPECT_GT(c.rms_before_m, 0.04);
  EXPECT_LT(c.rms_after_m, 0.005);
  // On a throw it was not fitted on.
  const Vec3 p{0.31, 0.61, 0.14}, v{0.05, 1.25, 1.1};
  Vec3 vt = v;
  vt[2] *= 1.08;
  const Vec3 truth = land(p, vt, 0.0).point;
  const Vec2 corr = c.correction(p, v);
  const Vec3 pred = land(p, v, 0.0).point;
  EXPECT_NEAR(pred[0] + corr[0], truth[0] + 0.02, 0.005);
  EXPECT_NEAR(pred[2] + corr[1], truth[2], 0.005);
  const Calibration back = calibration_from_json(to_json(c));
  EXPECT_EQ(back.throws, c.throws);
  EXPECT_TRUE(back.w.isApprox(c.w));
  EXPECT_EQ(back.basis, CalibrationBasis::release_state);
  // A file written before the landing basis has no "basis": it is a release-state calibration.
  auto old = nlohmann::json::parse(to_json(c));
  old.erase("basis");
  EXPECT_EQ(calibration_from_json(old.dump()).basis, CalibrationBasis::release_state);
  old["basis"] = "aim";
  EXPECT_THROW(calibration_from_json(old.dump()), std::invalid_argument);
  EXPECT_THROW(calibration_from_json(R"({"w":[[1]],"p_ref":[0,0,0],"throws":1})"), std::invalid_argument);
  EXPECT_THROW(fit_calibration({}), std::invalid_argument);
}

TEST(Calibration, ALocalFitLearnsEachRegionsOwnError) {
  // Two regions of the floor whose model errors differ (4 cm short ahead, 3 cm to the side across the body):
  // one fit for the whole floor averages them, the refit around each target learns its own.
  std::vector<PracticeThrow> throws;
  for (int region = 0; region < 2; ++region)
    for (int i = 0; i < 8; ++i) {
      PracticeThrow t;
      t.release_p = {0.1 + 0.3 * region, 0.6, 0.2 + 0.005 * i};
      t.release_v = {region ? 1.2 : 0.1, 1.3, 1.0 + 0.02 * i};
      t.predicted_landing = land(t.release_p, t.release_v, 0.0).point;
      t.landing = t.predicted_landing;
      if (region == 0)
        t.landing[2] -= 0.04;
      else
        t.landing[0] += 0.03;
      throws.push_back(t);
    }
  // Strong ridge: the slope cannot separate them.
  const Calibration global = fit_calibration(throws, 1.0, {}, CalibrationBasis::release_state);
  const Calibration c = fit_local_calibration(throws, 0.15, 1.0, CalibrationBasis::release_state);
  ASSERT_TRUE(c.is_local());
  for (int region = 0; region < 2; ++region) {
    const PracticeThrow& t = throws[static_cast<std::size_t>(region * 8 + 3)];
    const Vec2 local = c.local(t.landing).correction(t.release_p, t.release_v);
    const Vec2 want{t.landing[0] - t.predicted_landing[0], t.landing[2] - t.predicted_landing[2]};
    EXPECT_NEAR(local[0], want[0], 0.004) << "region " << region;
    EXPECT_NEAR(local[1], want[1], 0.004) << "region " << region;
    const Vec2 g = global.correction(t.release_p, t.release_v);
    EXPECT_GT(std::hypot(g[0] - want[0], g[1] - want[1]), 0.006) << "region " << region;
  }
  EXPECT_LT(c.rms_after_m, 0.01);  // leave-one-out
  const Calibration back = calibration_from_json(to_json(c));
  EXPECT_EQ(back.samples.size(), throws.size());
  EXPECT_DOUBLE_EQ(back.bandwidth_m, 0.15);
  // The file keeps the samples to 10 um: the refit moves by about as much.
  const Vec2 a = back.local(throws[2].landing).correction(throws[2].release_p, throws[2].release_v);
  const Vec2 b = c.local(throws[2].landing).correction(throws[2].release_p, throws[2].release_v);
  EXPECT_NEAR(a[0], b[0], 1e-4);
  EXPECT_NEAR(a[1], b[1], 1e-4);
}

TEST(Calibration, TheChoiceKeepsWhatPredictsHeldOutThrowsAndNothingWhenNoiseIsAllThereIs) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> noise(0, 0.05);
  auto make = [&](bool learnable) {
    std::vector<PracticeThrow> throws;
    for (int i = 0; i < 24; ++i) {
      PracticeThrow t = random_practice_throw(rng, true);
      if (learnable) {  // 8 % faster forward than the model says: a function of the release state
        Vec3 v = t.release_v;
        v[2] *= 1.08;
        t.landing = land(t.release_p, v, 0.0).point;
      } else {  // zero-mean scatter no calibration can predict
        t.landing[0] += noise(rng);
        t.landing[2] += noise(rng);
      }
      throws.push_back(t);
    }
    return throws;
  };
  const CalibrationChoice learn = choose_calibration(make(true), 0.15, 1e-3, CalibrationBasis::release_state);
  EXPECT_EQ(learn.chosen, "linear");
  EXPECT_FALSE(learn.calibration.empty());
  ASSERT_EQ(learn.loo_rms_m.size(), 4u);
  EXPECT_LT(learn.calibration.rms_after_m, 0.2 * learn.rms_model_m);
  const CalibrationChoice noisy = choose_calibration(make(false), 0.15);
  EXPECT_EQ(noisy.chosen, "none");
  EXPECT_TRUE(noisy.calibration.empty());
  EXPECT_DOUBLE_EQ(noisy.calibration.rms_after_m, noisy.rms_model_m);
  for (const auto& [name, rms] : noisy.loo_rms_m) EXPECT_GE(rms, noisy.rms_model_m) << name;
  EXPECT_THROW(choose_calibration(std::vector<PracticeThrow>(2), 0.15), std::invalid_argument);
}

TEST(Calibration, TheLandingBasisIsAFunctionOfTheLandingAlone) {
  // The truth: the model's landings fall short by 10 % of their distance beyond Z = 0.4 m, and 2 cm to the
  // side. Practice throws reach the same landings by different release states (as a throw family's do).
  std::mt19937_64 rng(5);
  auto truth = [](const Vec3& l) { return Vec3{l[0] + 0.02, 0.0, l[2] + 0.1 * (l[2] - 0.4)}; };
  std::vector<PracticeThrow> throws;
  for (int i = 0; i < 16; ++i) {
    PracticeThrow t = random_practice_throw(rng, false);
    t.landing = truth(t.predicted_landing);
    throws.push_back(t);
  }
  const Calibration c = fit_calibration(throws, 1e-6);
  EXPECT_EQ(c.basis, CalibrationBasis::landing);
  EXPECT_NEAR(c.p_ref[1], 0.0, 1e-12);  // a landing: on the practice throws' plane
  EXPECT_LT(c.rms_after_m, 1e-3);
  // Two release states with the same landing get the same correction, the truth's.
  const Vec3 p1{0.3, 0.6, 0.15}, v1{0.1, 1.2, 1.0};
  const Landing l1 = land(p1, v1, 0.0);
  const Vec3 p2{0.28, 0.65, 0.12};
  // v2 from p2 to the same landing in another flight time.
  const double T = l1.flight_s * 0.9;
  const Vec3 v2{(l1.point[0] - p2[0]) / T, (0.0 - p2[1] + 0.5 * kGravity * T * T) / T,
                (l1.point[2] - p2[2]) / T};
  ASSERT_NEAR(land(p2, v2, 0.0).point[2], l1.point[2], 1e-9);
  const Vec2 a = c.correction(p1, v1), b = c.correction(p2, v2);
  EXPECT_NEAR(a[0], b[0], 1e-9);
  EXPECT_NEAR(a[1], b[1], 1e-9);
  const Vec3 want = truth(l1.point);
  EXPECT_NEAR(l1.point[0] + a[0], want[0], 1e-3);
  EXPECT_NEAR(l1.point[2] + a[1], want[2], 1e-3);
  // Its Jacobian w.r.t. the release state, against central differences.
  Eigen::Matrix<double, 2, 6> J;
  c.correction(p1, v1, &J);
  for (int k = 0; k < 6; ++k) {
    Vec3 pa = p1, pb = p1, va = v1, vb = v1;
    (k < 3 ? pa[k] : va[k - 3]) += 1e-6;
    (k < 3 ? pb[k] : vb[k - 3]) -= 1e-6;
    const Vec2 ca = c.correction(pa, va), cb = c.correction(pb, vb);
    EXPECT_NEAR(J(0, k), (ca[0] - cb[0]) / 2e-6, 1e-5) << k;
    EXPECT_NEAR(J(1, k), (ca[1] - cb[1]) / 2e-6, 1e-5) << k;
  }
  const Calibration back = calibration_from_json(to_json(c));
  EXPECT_EQ(back.basis, CalibrationBasis::landing);
  EXPECT_NEAR(back.correction(p1, v1)[1], a[1], 1e-12);
  // choose_calibration fits on the landing basis by default, and learns this.
  const CalibrationChoice choice = choose_calibration(throws, 0.15);
  EXPECT_NE(choice.chosen, "none");
  EXPECT_EQ(choice.calibration.basis, CalibrationBasis::landing);
  EXPECT_LT(choice.calibration.rms_after_m, 0.2 * choice.rms_model_m);
}

TEST(Calibration, PracticeThrowsAreStoredCompactlyAndOlderFilesAreRead) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<PracticeThrow> throws;
  for (int i = 0; i < 20; ++i) {
    PracticeThrow t = random_practice_throw(rng, false);
    t.landing[0] += 0.02 + 0.01 * u(rng);
    throws.push_back(t);
  }
  const Calibration c = fit_local_calibration(throws, 0.15);
  const Calibration back = calibration_from_json(to_json(c));
  ASSERT_EQ(back.samples.size(), throws.size());
  for (std::size_t i = 0; i < throws.size(); ++i)
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(back.samples[i].release_v[static_cast<std::size_t>(a)],
                  throws[i].release_v[static_cast<std::size_t>(a)], 1e-5);
      EXPECT_NEAR(back.samples[i].landing[static_cast<std::size_t>(a)],
                  throws[i].landing[static_cast<std::size_t>(a)], 1e-5);
    }
  // Written to 10 um, 240 practice throws (6 rounds of 40) take well under the model file's 64 KiB
  // attachment, which also holds the envelope and the families' bases (with every digit, 200 did not fit).
  std::vector<PracticeThrow> many;
  for (int i = 0; i < 12; ++i) many.insert(many.end(), throws.begin(), throws.end());
  EXPECT_LT(to_json(fit_local_calibration(many, 0.15)).size(), 32u * 1024);
  // A file written before the rows (one object per practice throw) is read as it was.
  auto old = nlohmann::json::parse(to_json(c));
  for (auto& t : old["samples"])
    t = nlohmann::json{{"release_p", {t[0], t[1], t[2]}},
                       {"release_v", {t[3], t[4], t[5]}},
                       {"predicted_landing", {t[6], t[7], t[8]}},
                       {"landing", {t[9], t[10], t[11]}}};
  const Calibration older = calibration_from_json(old.dump());
  ASSERT_EQ(older.samples.size(), throws.size());
  EXPECT_DOUBLE_EQ(older.samples[3].landing[2], back.samples[3].landing[2]);
  old["samples"][0]["landing"] = "far";
  EXPECT_THROW(calibration_from_json(old.dump()), std::invalid_argument);
  // A row of the wrong length, or with a word in it, is refused.
  auto bad = nlohmann::json::parse(to_json(c));
  bad["samples"][0].erase(11);
  EXPECT_THROW(calibration_from_json(bad.dump()), std::invalid_argument);
  bad = nlohmann::json::parse(to_json(c));
  bad["samples"][0][4] = "fast";
  EXPECT_THROW(calibration_from_json(bad.dump()), std::invalid_argument);
}

// family_from_json refuses f's JSON after edit, naming what `says`.
void expect_family_refused(const ThrowFamily& f, const std::function<void(nlohmann::json&)>& edit,
                           const std::string& says) {
  auto j = nlohmann::json::parse(to_json(f));
  edit(j);
  try {
    (void)family_from_json(j.dump());
    ADD_FAILURE() << "accepted: " << says;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
  }
}

TEST(ThrowFamily, RoundTripsRefusesWhatCannotBeOneAndPicksTheNearest) {
  ThrowFamily f;
  f.base.runup_deg = {10, 20, 0, -10, 0, 0, 0};
  f.base.burst = {Vec7{-150, 100, 0, 80, 0, 0, 0}, Vec7{}};
  f.base.hand_open_step = 80;
  f.centre = {0.1, 0.0, 0.55};
  f.runup = true;
  f.made_with = "test";
  PracticeThrow t;
  t.predicted_landing = {0.1, 0.0, 0.5};
  t.landing = {0.12, 0.0, 0.52};
  f.calibration = fit_calibration({t, t, t}, 1e-3);
  const ThrowFamily back = family_from_json(to_json(f));
  EXPECT_EQ(back.base.hand_open_step, 80);
  EXPECT_EQ(back.base.burst.size(), 2u);
  EXPECT_EQ(back.joints, f.joints);
  EXPECT_TRUE(back.runup);
  EXPECT_DOUBLE_EQ(back.regularisation, f.regularisation);
  EXPECT_DOUBLE_EQ(back.zone_margin_m, f.zone_margin_m);
  ASSERT_TRUE(back.calibration);
  EXPECT_EQ(back.calibration->throws, 3);
  const auto refused = [&](const std::function<void(nlohmann::json&)>& edit, const std::string& says) {
    expect_family_refused(f, edit, says);
  };
  refused([](auto& j) { j["base"]["hand_open_step"] = -1; }, "no hand_open_step");
  refused([](auto& j) { j["joints"] = {false, false, false, false, false, false, false}; }, "no joint");
  refused([](auto& j) { j["regularisation"] = -1; }, "regularisation");
  refused([](auto& j) { j["zone_margin_m"] = -0.1; }, "zone_margin_m");
  refused([](auto& j) { j.erase("centre"); }, "centre");
  refused([](auto& j) { j["base"]["burst_steps"] = 0; }, "throw family");
  refused([](auto& j) { j["hand_open_search"] = -1; }, "hand_open_search");
  refused([](auto& j) { j["hand_open_search"] = 11; }, "hand_open_search");
  {  // the hand-open search round-trips; a family written before it had none searches nothing
    ThrowFamily s = f;
    s.hand_open_search = 3;
    EXPECT_EQ(family_from_json(to_json(s)).hand_open_search, 3);
    auto j = nlohmann::json::parse(to_json(s));
    j.erase("hand_open_search");
    EXPECT_EQ(family_from_json(j.dump()).hand_open_search, 0);
  }
  {  // the delay its base was planned over round-trips; older files have none; one that is none is refused
    ThrowFamily s = f;
    s.base_release_delay = ReleaseDelay{0.37, 0.0, 0.37, 0.37};
    const ThrowFamily b = family_from_json(to_json(s));
    ASSERT_TRUE(b.base_release_delay);
    EXPECT_EQ(b.base_release_delay->sd_s, 0.0);
    EXPECT_FALSE(family_from_json(to_json(f)).base_release_delay);
    auto j = nlohmann::json::parse(to_json(s));
    j.erase("base_release_delay");
    EXPECT_FALSE(family_from_json(j.dump()).base_release_delay);
    expect_family_refused(
        s, [](auto& e) { e["base_release_delay"]["min_s"] = 0.5; }, "base_release_delay");
    expect_family_refused(
        s, [](auto& e) { e["base_release_delay"].erase("sd_s"); }, "throw family");
    s.planned_after_round = 2;  // and the round after which it was planned again (older files: never)
    EXPECT_EQ(family_from_json(to_json(s)).planned_after_round, 2);
    j.erase("planned_after_round");
    EXPECT_EQ(family_from_json(j.dump()).planned_after_round, 0);
    expect_family_refused(
        s, [](auto& e) { e["planned_after_round"] = -1; }, "planned_after_round");
  }
  ThrowFamily g = f;
  g.centre = {-0.4, 0.0, 0.5};
  const std::vector<ThrowFamily> both{f, g};
  EXPECT_EQ(nearest_family(both, {-0.3, 0.0, 0.6}), &both[1]);
  EXPECT_EQ(nearest_family(both, {0.0, 0.0, 0.6}), &both[0]);
  EXPECT_EQ(nearest_family({}, {0.0, 0.0, 0.6}), nullptr);
}

TEST(PathResidual, IsTheMeanOverTheReleaseWindowOfTheThrowsThatCoverIt) {
  Primitive base;  // the default step counts: 100 run-up, 15 pause, 30 burst, 30 tail
  base.hand_open_step = 90;
  const ReleaseDelay delay{0.37, 0.025, 0.32, 0.425};
  const auto [first, last] = release_steps(base, 2, delay, 0.01);
  // Hand-open 88..92, the ball free 32..42.5 steps later, palm_at's neighbours either side.
  EXPECT_EQ(first, 88 + 32 - 3);
  EXPECT_EQ(last, 92 + 43 + 2);
  // Wider than the plan: clamped to its steps.
  Primitive late = base;
  late.hand_open_step = base.steps() - 40;
  EXPECT_EQ(release_steps(late, 2, delay, 0.01).second, base.steps() - 1);

  const auto K = static_cast<std::size_t>(base.steps());
  const auto path = [&](double dx, double dy, bool hole) {
    std::vector<std::optional<Vec3>> measured(K);
    std::vector<Vec3> model(K);
    for (std::size_t k = 0; k < K; ++k) {
      model[k] = {0.01 * static_cast<double>(k), 0.5, 0.2};
      measured[k] = Vec3{model[k][0] + dx * static_cast<double>(k), 0.5 + dy, 0.2};
    }
    if (hole) measured[static_cast<std::size_t>(first + 4)].reset();  // the tracker lost a sample
    return MeasuredPath{measured, model};
  };
  const auto mean = [&](const std::vector<MeasuredPath>& paths) {
    std::vector<const MeasuredPath*> each;
    for (const MeasuredPath& p : paths) each.push_back(&p);
    return mean_path_residual(each, {first, last}, 2);
  };
  // Two throws measured; one with a hole in the window is left out (and so are its offsets).
  const auto r = mean({path(1e-4, 0.01, false), path(3e-4, 0.03, false), path(1, 1, true)});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->throws, 2);
  EXPECT_EQ(r->first_step, first);
  ASSERT_EQ(r->offset.size(), static_cast<std::size_t>(last - first + 1));
  for (std::size_t i = 0; i < r->offset.size(); ++i) {
    EXPECT_NEAR(r->offset[i][0], 2e-4 * static_cast<double>(first + static_cast<int>(i)), 1e-12);
    EXPECT_NEAR(r->offset[i][1], 0.02, 1e-12);
    EXPECT_NEAR(r->offset[i][2], 0.0, 1e-12);
  }
  // Too few throws cover the window: nothing learned.
  EXPECT_FALSE(mean({path(1e-4, 0.01, false), path(1, 1, true)}));
  // add_to adds the offsets to their steps only.
  RowMatrix Y = RowMatrix::Zero(static_cast<Eigen::Index>(K), 3);
  r->add_to(Y);
  EXPECT_DOUBLE_EQ(Y(first - 1, 1), 0.0);
  EXPECT_NEAR(Y(first, 1), 0.02, 1e-12);
  EXPECT_NEAR(Y(last, 1), 0.02, 1e-12);
  EXPECT_DOUBLE_EQ(Y(last + 1, 1), 0.0);
}

TEST(PathResidual, TravelsWithItsFamilyAndAFileWithABadOneIsRefused) {
  ThrowFamily f;
  f.base.hand_open_step = 80;
  f.centre = {0.1, 0.0, 0.55};
  EXPECT_FALSE(family_from_json(to_json(f)).path_residual);  // none learned
  PathResidual r;
  r.first_step = 110;
  r.throws = 12;
  r.offset = {{0.001234567, -0.02, 0.0}, {0.002, -0.021, 0.0005}};
  f.path_residual = r;
  const ThrowFamily back = family_from_json(to_json(f));
  ASSERT_TRUE(back.path_residual);
  EXPECT_EQ(back.path_residual->first_step, 110);
  EXPECT_EQ(back.path_residual->throws, 12);
  ASSERT_EQ(back.path_residual->offset.size(), 2u);
  EXPECT_NEAR(back.path_residual->offset[0][0], 0.001234567, 1e-5);  // to 10 um
  EXPECT_DOUBLE_EQ(back.path_residual->offset[1][1], -0.021);
  {  // a family written before it has none
    auto j = nlohmann::json::parse(to_json(f));
    j.erase("path_residual");
    EXPECT_FALSE(family_from_json(j.dump()).path_residual);
  }
  const auto refused = [&](const std::function<void(nlohmann::json&)>& edit, const std::string& says) {
    expect_family_refused(f, edit, says);
  };
  refused([](auto& j) { j["path_residual"]["first_step"] = -1; }, "first_step");
  refused([](auto& j) { j["path_residual"]["first_step"] = 100000; }, "first_step");
  refused([](auto& j) { j["path_residual"]["offset_m"] = nlohmann::json::array(); }, "offset_m");
  refused([](auto& j) { j["path_residual"]["offset_m"][0][1] = 2.0; }, "offset_m");
  refused([](auto& j) { j["path_residual"]["throws"] = 0; }, "throws");
  refused([](auto& j) { j["path_residual"].erase("offset_m"); }, "throw family");
}

TEST(Envelope, HullContainsAndSignedDistance) {
  const std::vector<Vec2> pts{{0, 0}, {1, 0}, {1, 1}, {0, 1}, {0.5, 0.5}, {0.2, 0.9}};
  const auto hull = convex_hull(pts);
  ASSERT_EQ(hull.size(), 4u);
  Envelope e;
  e.boundary = hull;
  EXPECT_TRUE(e.contains({0.5, 0.5}));
  EXPECT_FALSE(e.contains({1.5, 0.5}));
  EXPECT_NEAR(e.signed_distance({0.5, 0.4}), 0.4, 1e-12);
  EXPECT_NEAR(e.signed_distance({1.3, 0.5}), -0.3, 1e-12);
}

}  // namespace
}  // namespace lancio::throwing
