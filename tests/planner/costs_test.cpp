// The cost pieces (parabola closest approach, smoothness, knot basis) against direct computations and finite
// differences, and the reach / throw objectives' analytic gradients against finite differences of the same
// objective: at a random point, at the all-zero start, and where the zone and joint penalties are active.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <vector>

#include "models.hpp"

namespace lancio::planner {
namespace {

using test::kSetupPalm;
constexpr double kDegToRad = std::numbers::pi / 180.0;

// ---- parabola_distance2 -----------------------------------------------------------------------------------
Vec3 parabola_at(const Vec3& b, const Vec3& v, double g, double T) {
  return {b[0] + v[0] * T, b[1] + v[1] * T - 0.5 * g * T * T, b[2] + v[2] * T};
}
double d2(const Vec3& a, const Vec3& x) {
  return (a[0] - x[0]) * (a[0] - x[0]) + (a[1] - x[1]) * (a[1] - x[1]) + (a[2] - x[2]) * (a[2] - x[2]);
}

struct ParabolaCase {
  Vec3 b, v, x;
  double g;
  bool at_start;  // the closest approach is T* = 0 (target behind / above the start)
};

const ParabolaCase kParabolaCases[] = {
    // A throw forward and up to a floor target in front.
    {{0.1141, 0.5582, 0.2639}, {0.0, 1.0, 1.5}, {0.1141, 0.0, 1.2}, 9.81, false},
    // Sideways and down, target off the trajectory's plane.
    {{0.10, 0.60, 0.30}, {0.4, -0.2, 0.8}, {0.45, 0.05, 0.55}, 9.81, false},
    // Dropped from rest: the ball falls straight down past a target beside the vertical.
    {{0.10, 0.60, 0.30}, {0.0, 0.0, 0.0}, {0.12, 0.10, 0.31}, 9.81, false},
    // A lob with another gravity; target high in front (closest approach on the way up or near the apex).
    {{0.0, 0.5, 0.2}, {0.1, 2.5, 1.0}, {0.05, 0.75, 0.40}, 5.0, false},
    // Target behind and above the start while the ball flies forward and falls: T* = 0.
    {{0.10, 0.60, 0.30}, {0.0, 0.5, 2.0}, {0.10, 0.70, -0.50}, 9.81, true},
    // Target straight above a ball thrown down: T* = 0.
    {{0.0, 0.6, 0.3}, {0.2, -1.0, 0.3}, {-0.1, 0.9, 0.2}, 9.81, true},
};

TEST(ParabolaDistance, MatchesBruteForceOverFlightTime) {
  for (std::size_t c = 0; c < std::size(kParabolaCases); ++c) {
    const ParabolaCase& pc = kParabolaCases[c];
    double best = std::numeric_limits<double>::infinity(), best_t = -1;
    for (int i = 0; i <= 30000; ++i) {
      const double T = 1e-4 * i;
      const double d = d2(parabola_at(pc.b, pc.v, pc.g, T), pc.x);
      if (d < best) {
        best = d;
        best_t = T;
      }
    }
    double t_star = -1;
    Vec3 db{}, dv{};
    const double D = parabola_distance2(pc.b, pc.v, pc.x, pc.g, &t_star, &db, &dv);
    EXPECT_NEAR(D, best, 1e-8) << "case " << c;
    EXPECT_LE(D, best + 1e-12) << "case " << c << ": the exact minimum is at most the grid's";
    EXPECT_NEAR(t_star, best_t, 1e-3) << "case " << c;
    EXPECT_GE(t_star, 0.0);
    if (pc.at_start) {
      EXPECT_EQ(best_t, 0.0) << "case " << c << " is meant to have T* = 0";
      EXPECT_NEAR(t_star, 0.0, 1e-12) << "case " << c;
      EXPECT_NEAR(D, d2(pc.b, pc.x), 1e-15) << "case " << c;
    } else {
      EXPECT_GT(best_t, 0.01) << "case " << c << " is meant to have an interior T*";
    }
    // D is the squared distance at the returned T*.
    EXPECT_NEAR(D, d2(parabola_at(pc.b, pc.v, pc.g, t_star), pc.x), 1e-13) << "case " << c;
    // Without the optional outputs the value is the same.
    EXPECT_EQ(parabola_distance2(pc.b, pc.v, pc.x, pc.g), D);
  }
}

TEST(ParabolaDistance, GradientsMatchFiniteDifferences) {
  for (std::size_t c = 0; c < std::size(kParabolaCases); ++c) {
    const ParabolaCase& pc = kParabolaCases[c];
    Vec3 db{}, dv{};
    parabola_distance2(pc.b, pc.v, pc.x, pc.g, nullptr, &db, &dv);
    const double h = 1e-6;
    Eigen::VectorXd g(6), fd(6);
    for (int a = 0; a < 3; ++a) {
      Vec3 bp = pc.b, bm = pc.b, vp = pc.v, vm = pc.v;
      bp[static_cast<std::size_t>(a)] += h;
      bm[static_cast<std::size_t>(a)] -= h;
      vp[static_cast<std::size_t>(a)] += h;
      vm[static_cast<std::size_t>(a)] -= h;
      fd[a] = (parabola_distance2(bp, pc.v, pc.x, pc.g) - parabola_distance2(bm, pc.v, pc.x, pc.g)) / (2 * h);
      fd[3 + a] =
          (parabola_distance2(pc.b, vp, pc.x, pc.g) - parabola_distance2(pc.b, vm, pc.x, pc.g)) / (2 * h);
      g[a] = db[static_cast<std::size_t>(a)];
      g[3 + a] = dv[static_cast<std::size_t>(a)];
    }
    EXPECT_LT(test::relative_error(g, fd, 1e-4), 1e-5)
        << "case " << c << "\n analytic " << g.transpose() << "\n fd       " << fd.transpose();
    if (pc.at_start) {
      for (int a = 0; a < 3; ++a) EXPECT_NEAR(dv[static_cast<std::size_t>(a)], 0.0, 1e-12) << "case " << c;
    }
  }
}

// ---- smoothness -------------------------------------------------------------------------------------------
double direct_smoothness(const RowMatrix& U, double eps, bool rest_ends = false) {
  double s = 0;
  for (Eigen::Index k = 0; k + 1 < U.rows(); ++k)
    for (int j = 0; j < U.cols(); ++j) {
      const double d = (U(k + 1, j) - U(k, j)) * kDegToRad;
      s += d * d;
    }
  if (rest_ends)  // u(-1) = 0 -> u(0) and u(K-1) -> u(K) = 0
    for (int j = 0; j < U.cols(); ++j) {
      const double a = U(0, j) * kDegToRad, b = U(U.rows() - 1, j) * kDegToRad;
      s += a * a + b * b;
    }
  return std::sqrt(s + eps * eps);
}

TEST(Smoothness, RestEnds) {
  const RowMatrix U = test::random_commands(20, 8, 40.0);
  RowMatrix dU;
  const double v = smoothness(U, &dU, 1e-6, true);
  EXPECT_NEAR(v, direct_smoothness(U, 1e-6, true), 1e-12 * v);
  EXPECT_GT(v, smoothness(U) + 1e-3);
  ASSERT_EQ(dU.rows(), 20);
  ASSERT_EQ(dU.cols(), 7);
  const double h = 1e-4;
  RowMatrix FD(20, 7);
  for (Eigen::Index k = 0; k < 20; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j) {
      RowMatrix Up = U, Um = U;
      Up(k, j) += h;
      Um(k, j) -= h;
      FD(k, j) = (smoothness(Up, nullptr, 1e-6, true) - smoothness(Um, nullptr, 1e-6, true)) / (2 * h);
    }
  EXPECT_LT(test::relative_error(test::flat(dU), test::flat(FD)), 1e-6);
  // A constant non-zero command is no longer free: it starts from and returns to rest.
  const RowMatrix C = RowMatrix::Constant(10, 7, 30.0);
  EXPECT_NEAR(smoothness(C, nullptr, 0.0, true), std::sqrt(14.0) * 30.0 * kDegToRad, 1e-12);
}

TEST(Smoothness, ValueAndGradient) {
  const RowMatrix U = test::random_commands(25, 3, 50.0);
  for (double eps : {1e-6, 1e-3}) {
    RowMatrix dU;
    const double v = smoothness(U, &dU, eps);
    EXPECT_NEAR(v, direct_smoothness(U, eps), 1e-12 * v) << "eps " << eps;
    EXPECT_EQ(smoothness(U, nullptr, eps), v);
    ASSERT_EQ(dU.rows(), 25);
    ASSERT_EQ(dU.cols(), 7);
    const double h = 1e-4;  // deg/s
    RowMatrix FD(25, 7);
    for (Eigen::Index k = 0; k < 25; ++k)
      for (int j = 0; j < robot::kArmJoints; ++j) {
        RowMatrix Up = U, Um = U;
        Up(k, j) += h;
        Um(k, j) -= h;
        FD(k, j) = (smoothness(Up, nullptr, eps) - smoothness(Um, nullptr, eps)) / (2 * h);
      }
    EXPECT_LT(test::relative_error(test::flat(dU), test::flat(FD)), 1e-6) << "eps " << eps;
    // Analytic form: d/dU(k,j) = (pi/180) (d(k-1,j) - d(k,j)) / value, d(k) = (U(k+1) - U(k)) pi/180.
    for (int j = 0; j < robot::kArmJoints; ++j) {
      const double d0 = (U(1, j) - U(0, j)) * kDegToRad;
      EXPECT_NEAR(dU(0, j), -kDegToRad * d0 / v, 1e-12);
    }
  }
  // The default eps is 1e-6 rad/s.
  EXPECT_NEAR(smoothness(U), direct_smoothness(U, 1e-6), 1e-12);
  // Only differences count: a constant offset changes nothing.
  RowMatrix shifted = U.array() + 17.0;
  EXPECT_NEAR(smoothness(shifted), smoothness(U), 1e-12);
}

TEST(Smoothness, ZeroCommandsGiveEpsAndZeroGradient) {
  const RowMatrix Z = RowMatrix::Zero(40, 7);
  RowMatrix dU = RowMatrix::Constant(40, 7, 123.0);  // must be overwritten, not accumulated into
  const double v = smoothness(Z, &dU);
  EXPECT_NEAR(v, 1e-6, 1e-12);
  ASSERT_EQ(dU.rows(), 40);
  ASSERT_EQ(dU.cols(), 7);
  EXPECT_EQ(dU.cwiseAbs().maxCoeff(), 0.0);
  EXPECT_NEAR(smoothness(Z, nullptr, 1e-3), 1e-3, 1e-15);
  // A constant (non-zero) command is as smooth as zero.
  const RowMatrix C = RowMatrix::Constant(40, 7, 42.0);
  EXPECT_NEAR(smoothness(C), 1e-6, 1e-12);
}

// ---- knot_basis -------------------------------------------------------------------------------------------
// The header: `knots` values per joint at evenly spaced steps 0 = s_0 < ... < s_{n-1} = K-1, linearly
// interpolated in between. So every knot sits on a step (its column is 1 there), also when (K-1)/(n-1) is not
// an integer (e.g. K = 10, n = 3: steps 0, 4 or 5, 9).
void check_knot_basis(int K, int n) {
  SCOPED_TRACE("K " + std::to_string(K) + " n " + std::to_string(n));
  {
    const Eigen::MatrixXd B = knot_basis(K, n);
    ASSERT_EQ(B.rows(), K) << K << " " << n;
    ASSERT_EQ(B.cols(), n) << K << " " << n;
    for (int k = 0; k < K; ++k)
      EXPECT_NEAR(B.row(k).sum(), 1.0, 1e-12) << "K " << K << " n " << n << " k " << k;
    EXPECT_GE(B.minCoeff(), 0.0);
    // Knot steps: where column i is exactly 1 (and every other column 0).
    std::vector<int> s(static_cast<std::size_t>(n), -1);
    for (int i = 0; i < n; ++i)
      for (int k = 0; k < K; ++k)
        if (B(k, i) == 1.0) {
          s[static_cast<std::size_t>(i)] = k;
          EXPECT_NEAR(B.row(k).cwiseAbs().sum(), 1.0, 1e-15);
          break;
        }
    EXPECT_EQ(s.front(), 0) << "K " << K << " n " << n;
    EXPECT_EQ(s.back(), K - 1) << "K " << K << " n " << n;
    for (int i = 0; i < n; ++i) {
      ASSERT_GE(s[static_cast<std::size_t>(i)], 0)
          << "column " << i << " is never 1 (K " << K << " n " << n << ")";
      EXPECT_LE(std::abs(s[static_cast<std::size_t>(i)] - static_cast<double>(i) * (K - 1) / (n - 1)), 1.0)
          << "knot " << i << " not evenly spaced (K " << K << " n " << n << ")";
      if (i > 0) {
        EXPECT_GT(s[static_cast<std::size_t>(i)], s[static_cast<std::size_t>(i - 1)]);
      }
    }
    // Linear interpolation in between.
    for (int i = 0; i + 1 < n; ++i) {
      const int a = s[static_cast<std::size_t>(i)], b = s[static_cast<std::size_t>(i + 1)];
      for (int k = a; k <= b; ++k) {
        const double w = static_cast<double>(b - k) / (b - a);
        EXPECT_NEAR(B(k, i), w, 1e-12) << "K " << K << " n " << n << " k " << k;
        EXPECT_NEAR(B(k, i + 1), 1 - w, 1e-12) << "K " << K << " n " << n << " k " << k;
      }
    }
  }
}

TEST(KnotBasis, InterpolatesLinearlyBetweenEvenlySpacedKnots) {
  // (K-1)/(n-1) integer: knots every 1, 9, 11, 111 ... steps.
  for (const auto& [K, n] :
       {std::pair{3, 2}, {10, 2}, {10, 4}, {37, 10}, {100, 10}, {100, 4}, {1000, 10}, {1000, 28}})
    if (n < K) check_knot_basis(K, n);
}

TEST(KnotBasis, KnotsSitOnStepsWhenTheSpacingIsNotAnInteger) {
  for (const auto& [K, n] : {std::pair{10, 3}, {37, 6}, {50, 10}, {200, 10}, {1000, 11}, {101, 99}})
    check_knot_basis(K, n);
}

TEST(KnotBasis, IdentityForZeroOrAtLeastKKnots) {
  for (int K : {1, 2, 7, 100}) {
    for (int n : {0, K, K + 1, K + 50}) {
      const Eigen::MatrixXd B = knot_basis(K, n);
      ASSERT_EQ(B.rows(), K);
      ASSERT_EQ(B.cols(), K);
      EXPECT_TRUE(B.isIdentity(0.0)) << "K " << K << " n " << n;
    }
  }
}

// ---- objectives -------------------------------------------------------------------------------------------
constexpr robot::PerArmJoint<bool> kPlanned{true,  true, false, true,
                                            false, true, false};  // joints 0, 1, 3, 5
constexpr int kPlannedCount = 4;
constexpr int kJoint5Rank = 3;  // joint 5's position among the planned joints (joint-major variables)

std::vector<double> random_x(int count, std::uint64_t seed, double amp) {
  std::mt19937_64 rng(seed);
  std::vector<double> x(static_cast<std::size_t>(count));
  for (double& v : x) v = test::unif(rng, -amp, amp);
  return x;
}

Eigen::VectorXd fd_gradient(Objective& obj, const std::vector<double>& x, double h,
                            const std::function<void(const std::vector<double>&)>& check = {}) {
  Eigen::VectorXd fd(static_cast<Eigen::Index>(x.size()));
  for (std::size_t i = 0; i < x.size(); ++i) {
    std::vector<double> xp = x, xm = x;
    xp[i] += h;
    xm[i] -= h;
    if (check) {
      check(xp);
      check(xm);
    }
    fd[static_cast<Eigen::Index>(i)] = (obj.evaluate(xp, nullptr) - obj.evaluate(xm, nullptr)) / (2 * h);
  }
  return fd;
}

Eigen::VectorXd analytic_gradient(Objective& obj, const std::vector<double>& x, double* value = nullptr) {
  std::vector<double> g(x.size(), std::nan(""));
  const double v = obj.evaluate(x, &g);
  if (value) *value = v;
  EXPECT_EQ(obj.evaluate(x, nullptr), v) << "the value depends on whether the gradient is asked";
  return Eigen::Map<const Eigen::VectorXd>(g.data(), static_cast<Eigen::Index>(g.size()));
}

// Penalty-free costs computed directly from the header's formulas.
double reach_cost(ForwardModel& fm, const RowMatrix& U, const Vec3& target, double beta) {
  const RowMatrix Y = fm.predict(U);
  const Eigen::Index K = Y.rows();
  return d2(test::row3(Y, K - 1), target) + beta * smoothness(U);
}

struct Leave {
  int range_lo = 0, range_hi = 0;
  int best = -1;
  double best_d = 0, second_d = 0;
};
// D_k over the documented leave range [round(delay/dt), K-1-round((lead-delay)/dt)].
Leave best_leave(ForwardModel& fm, const RowMatrix& U, const ThrowOptions& o) {
  const RowMatrix Y = fm.predict(U);
  Leave l;
  const int K = static_cast<int>(Y.rows());
  l.range_lo = static_cast<int>(std::lround(o.hand_open_delay_s / kDt));
  l.range_hi = K - 1 - static_cast<int>(std::lround((o.hand_open_lead_s - o.hand_open_delay_s) / kDt));
  l.best_d = l.second_d = std::numeric_limits<double>::infinity();
  for (int k = std::max(l.range_lo, 1); k <= l.range_hi; ++k) {
    const Vec3 p = test::row3(Y, k), q = test::row3(Y, k - 1);
    const Vec3 b{p[0] + o.ball_offset[0], p[1] + o.ball_offset[1], p[2] + o.ball_offset[2]};
    const Vec3 v{(p[0] - q[0]) / kDt, (p[1] - q[1]) / kDt, (p[2] - q[2]) / kDt};
    const double D = parabola_distance2(b, v, o.target, o.gravity);
    if (D < l.best_d) {
      l.second_d = l.best_d;
      l.best_d = D;
      l.best = k;
    } else if (D < l.second_d) {
      l.second_d = D;
    }
  }
  return l;
}

// Checks commands_of: planned joints are B x (joint-major), the others 0.
void expect_commands_layout(const Objective& obj, const std::vector<double>& x, int K, int knots) {
  const RowMatrix U = obj.commands_of(x);
  ASSERT_EQ(U.rows(), K);
  ASSERT_EQ(U.cols(), 7);
  const Eigen::MatrixXd B = knot_basis(K, knots);
  const int n = static_cast<int>(B.cols());
  ASSERT_EQ(obj.variables(), kPlannedCount * n);
  int rank = 0;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    if (!kPlanned[static_cast<std::size_t>(j)]) {
      EXPECT_EQ(U.col(j).cwiseAbs().maxCoeff(), 0.0) << "joint " << j << " is not planned";
      continue;
    }
    const Eigen::VectorXd c = Eigen::Map<const Eigen::VectorXd>(x.data() + rank * n, n);
    const Eigen::VectorXd u = B * c;
    for (int k = 0; k < K; ++k) EXPECT_NEAR(U(k, j), u[k], 1e-12) << "joint " << j << " step " << k;
    ++rank;
  }
}

// A large-command point: every planned joint near +-90 deg/s, joint 5 (setup 0, soft max 23 - margin 3 deg)
// pushed positive for long enough to integrate past its soft limit.
std::vector<double> large_x(int n, std::uint64_t seed) {
  std::vector<double> x = random_x(kPlannedCount * n, seed, 90.0);
  std::mt19937_64 rng(seed + 1);
  for (int i = 0; i < n; ++i) x[static_cast<std::size_t>(kJoint5Rank * n + i)] = test::unif(rng, 70, 95);
  return x;
}

// Tightens the safety zone around the trajectory of U so the zone penalty is active at both bounds.
void tighten_zone(Limits& lim, ForwardModel& fm, const RowMatrix& U) {
  const RowMatrix Y = fm.predict(U);
  const double lo = Y.col(1).minCoeff(), hi = Y.col(1).maxCoeff();
  ASSERT_GT(hi - lo, 2e-3) << "the large commands should move the palm";
  lim.zone_y_min = lo + 0.3 * (hi - lo) - lim.zone_margin_m;
  lim.zone_y_max = hi - 0.3 * (hi - lo) + lim.zone_margin_m;
}

// Integrated excursion of joint j in deg: q_setup + dt * cumsum(u), its maximum.
double max_joint(const RowMatrix& U, int j, const Limits& lim) {
  double q = lim.setup_deg[static_cast<std::size_t>(j)], m = q;
  for (Eigen::Index k = 0; k < U.rows(); ++k) {
    q += kDt * U(k, j);
    m = std::max(m, q);
  }
  return m;
}

struct ObjCase {
  bool lstm;
  int knots;
};
class ObjectiveTest : public ::testing::TestWithParam<ObjCase> {
 protected:
  void SetUp() override {
    model_ = GetParam().lstm ? test::lstm_model(8, 2) : test::narx_model(8, 2, 2, 2);
    fm_ = ForwardModel::create(*model_, kSetupPalm);
  }
  std::unique_ptr<model::Model> model_;
  std::unique_ptr<ForwardModel> fm_;
};

TEST_P(ObjectiveTest, ReachGradientMatchesFiniteDifferences) {
  const int K = 40;
  ReachOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = K;
  o.knots = GetParam().knots;
  o.joints = kPlanned;
  o.beta = 0.02;
  o.target = {0.13, 0.57, 0.27};
  auto obj = reach_objective(*fm_, o);
  const int n = GetParam().knots ? GetParam().knots : K;
  ASSERT_EQ(obj->variables(), kPlannedCount * n);

  // 1. A random point with small commands: no penalty is active, the value is the documented reach cost.
  const std::vector<double> x = random_x(obj->variables(), 31, 15.0);
  expect_commands_layout(*obj, x, K, o.knots);
  double value = 0;
  const Eigen::VectorXd g = analytic_gradient(*obj, x, &value);
  EXPECT_NEAR(value, reach_cost(*fm_, obj->commands_of(x), o.target, o.beta), 1e-10 * value);
  EXPECT_LT(test::relative_error(g, fd_gradient(*obj, x, 1e-4)), 1e-4);

  // 2. The all-zero start (the smoothness term's kink is smoothed: the gradient exists and is finite).
  const std::vector<double> zero(static_cast<std::size_t>(obj->variables()), 0.0);
  const Eigen::VectorXd g0 = analytic_gradient(*obj, zero);
  EXPECT_TRUE(g0.allFinite());
  EXPECT_LT(test::relative_error(g0, fd_gradient(*obj, zero, 1e-4)), 1e-4);

  // 3. Large commands with a tightened zone: the zone penalty (both bounds) and joint 5's penalty are active.
  const std::vector<double> xl = large_x(n, 41);
  const RowMatrix Ul = obj->commands_of(xl);
  ReachOptions op = o;
  tighten_zone(op.limits, *fm_, Ul);
  ASSERT_FALSE(HasFatalFailure());
  ASSERT_GT(max_joint(Ul, 5, op.limits), op.limits.soft_max_deg[5] - op.limits.joint_margin_deg + 5.0);
  auto objp = reach_objective(*fm_, op);
  double vl = 0;
  const Eigen::VectorXd gl = analytic_gradient(*objp, xl, &vl);
  const double base = reach_cost(*fm_, Ul, o.target, o.beta);
  EXPECT_GT(vl, base + 1.0) << "penalties should be active at this point";
  EXPECT_LT(test::relative_error(gl, fd_gradient(*objp, xl, 1e-4)), 1e-4);

  // 4. The joint penalty alone (default zone): still above the plain cost, gradient still right.
  auto objj = reach_objective(*fm_, o);
  double vj = 0;
  const Eigen::VectorXd gj = analytic_gradient(*objj, xl, &vj);
  EXPECT_GT(vj, base + 1.0) << "joint 5's excursion penalty should be active";
  EXPECT_LT(test::relative_error(gj, fd_gradient(*objj, xl, 1e-4)), 1e-4);

  // 5. rest_ends: the smoothness term includes the steps from and back to rest.
  ReachOptions orest = o;
  orest.rest_ends = true;
  auto objr = reach_objective(*fm_, orest);
  double vr = 0;
  const Eigen::VectorXd gr = analytic_gradient(*objr, x, &vr);
  const RowMatrix Ux = obj->commands_of(x);
  const RowMatrix Yx = fm_->predict(Ux);
  EXPECT_NEAR(vr, d2(test::row3(Yx, K - 1), o.target) + o.beta * smoothness(Ux, nullptr, 1e-6, true),
              1e-10 * vr);
  EXPECT_LT(test::relative_error(gr, fd_gradient(*objr, x, 1e-4)), 1e-4);

  // 6. The palm speed bound: active at x (a bound below the fastest predicted step), it raises the cost by
  // the documented penalty and its gradient is right.
  const RowMatrix Ys = fm_->predict(obj->commands_of(x));
  double fastest = 0;
  for (Eigen::Index k = 0; k < Ys.rows(); ++k) {
    const Vec3 prev = k > 0 ? test::row3(Ys, k - 1) : o.limits.setup_palm;
    fastest = std::max(fastest, test::dist(test::row3(Ys, k), prev) / 0.01);
  }
  ASSERT_GT(fastest, 0.0);
  ReachOptions ospeed = o;
  ospeed.max_palm_speed_m_s = 0.5 * fastest;
  auto objs = reach_objective(*fm_, ospeed);
  double vs = 0;
  const Eigen::VectorXd gs = analytic_gradient(*objs, x, &vs);
  double expected_penalty = 0;
  for (Eigen::Index k = 0; k < Ys.rows(); ++k) {
    const Vec3 prev = k > 0 ? test::row3(Ys, k - 1) : o.limits.setup_palm;
    const double over = test::dist(test::row3(Ys, k), prev) / 0.01 - ospeed.max_palm_speed_m_s;
    if (over > 0) expected_penalty += 1e3 * over * over;
  }
  EXPECT_GT(expected_penalty, 0.0);
  EXPECT_NEAR(vs, value + expected_penalty, 1e-9 * (value + expected_penalty));
  EXPECT_LT(test::relative_error(gs, fd_gradient(*objs, x, 1e-4)), 1e-4);
}

TEST_P(ObjectiveTest, ThrowGradientMatchesFiniteDifferences) {
  const int K = 60;
  ThrowOptions o;
  o.max_palm_speed_m_s = 0;  // these random models move fast; the speed penalty has its own test
  o.steps = K;
  o.knots = GetParam().knots;
  o.joints = kPlanned;
  o.beta = 0.01;
  o.target = {0.15, 0.0, 0.55};
  o.ball_offset = {0.0, 0.03, 0.02};
  auto obj = throw_objective(*fm_, o);
  const int n = GetParam().knots ? GetParam().knots : K;
  ASSERT_EQ(obj->variables(), kPlannedCount * n);

  // The throw cost is min_k D_k: its gradient is D_k*'s, and finite differences only agree with it where the
  // best leave step k* is the same at every perturbed point. Each check below verifies that: every +-h point
  // has the same argmin as x over the documented leave range (computed independently from the rollout), and
  // the best D is clearly separated from the runner-up. No check at x = 0: a model at rest gives every step
  // the same D_k (a tie), where min_k D_k has no gradient.
  auto stable_at = [&](Objective& ob, const ThrowOptions& opt, const std::vector<double>& x0, double h) {
    const Leave l0 = best_leave(*fm_, ob.commands_of(x0), opt);
    EXPECT_GT(l0.second_d - l0.best_d, 1e-9) << "pick a point with a clear best leave step";
    return fd_gradient(ob, x0, h, [&, k0 = l0.best](const std::vector<double>& xp) {
      const Leave l = best_leave(*fm_, ob.commands_of(xp), opt);
      ASSERT_EQ(l.best, k0) << "the best leave step changed under a perturbation of " << h;
    });
  };

  // 1. A random point with moderate commands: no penalty, the value is min over the leave range of D_k plus
  //    beta * smoothness.
  const std::vector<double> x = random_x(obj->variables(), 51, 25.0);
  expect_commands_layout(*obj, x, K, o.knots);
  double value = 0;
  const Eigen::VectorXd g = analytic_gradient(*obj, x, &value);
  const RowMatrix U = obj->commands_of(x);
  const Leave l = best_leave(*fm_, U, o);
  EXPECT_EQ(l.range_lo, 37);
  EXPECT_EQ(l.range_hi, K - 1 - 9);
  EXPECT_NEAR(value, l.best_d + o.beta * smoothness(U), 1e-10 * value);
  EXPECT_LT(test::relative_error(g, stable_at(*obj, o, x, 1e-4)), 1e-4);

  // 2. Large commands, tightened zone, joint 5 beyond its soft limit: penalties active.
  const std::vector<double> xl = large_x(n, 61);
  const RowMatrix Ul = obj->commands_of(xl);
  ThrowOptions op = o;
  tighten_zone(op.limits, *fm_, Ul);
  ASSERT_FALSE(HasFatalFailure());
  auto objp = throw_objective(*fm_, op);
  double vl = 0;
  const Eigen::VectorXd gl = analytic_gradient(*objp, xl, &vl);
  const Leave ll = best_leave(*fm_, Ul, op);
  EXPECT_GT(vl, ll.best_d + o.beta * smoothness(Ul) + 1.0) << "penalties should be active at this point";
  EXPECT_LT(test::relative_error(gl, stable_at(*objp, op, xl, 1e-4)), 1e-4);
}

INSTANTIATE_TEST_SUITE_P(Models, ObjectiveTest,
                         ::testing::Values(ObjCase{false, 0}, ObjCase{false, 6}, ObjCase{true, 0},
                                           ObjCase{true, 6}),
                         [](const ::testing::TestParamInfo<ObjCase>& i) {
                           return std::string(i.param.lstm ? "lstm" : "narx") + "_knots" +
                                  std::to_string(i.param.knots);
                         });

}  // namespace
}  // namespace lancio::planner
