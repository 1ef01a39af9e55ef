#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <sstream>

#include "lancio/common/inference.hpp"
#include "lancio/host/eval.hpp"
#include "lancio/host/narx.hpp"
#include "lancio/host/narx_train.hpp"
#include "synthetic.hpp"

namespace nx = lancio::narx;
namespace ds = lancio::dataset;
namespace robot = lancio::robot;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {

// Norm-wise relative error of a gradient against its finite-difference estimate.
double rel_error(const VectorXd& analytic, const VectorXd& fd) {
  const double scale = std::max({analytic.norm(), fd.norm(), 1e-12});
  return (analytic - fd).norm() / scale;
}

nx::NarxNet random_net(int hidden, int ny, int nu, std::uint64_t seed, bool command_integral = false) {
  nx::NarxNet n = lancio::testing::make_teacher(hidden, ny, nu, seed, true, command_integral);
  std::mt19937_64 rng(seed + 17);
  for (Eigen::Index i = 0; i < n.parameters().size(); ++i)
    n.parameters()[i] += lancio::testing::unif(rng, -0.3, 0.3);
  for (int j = 0; j < robot::kArmJoints; ++j) n.input_norm.offset[j] = lancio::testing::unif(rng, -2, 2);
  // Keep the output feedback weak enough for a stable (non-chaotic) closed loop: in a chaotic one, rounding
  // differences of 1 ulp grow without bound and no finite-difference or cross-implementation check means
  // much.
  for (int j = 0; j < 7 && command_integral; ++j)
    n.integral_norm.offset[j] = lancio::testing::unif(rng, -1, 1);
  const auto l = n.layout();
  for (int h = 0; h < hidden; ++h)
    for (int i = 0; i < 3 * ny; ++i)
      n.parameters()[static_cast<Eigen::Index>(l.w1) + h * l.regressors + i] *= 0.5;
  return n;
}

VectorXd random_vector(Eigen::Index n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  VectorXd v(n);
  for (Eigen::Index i = 0; i < n; ++i) v[i] = lancio::testing::unif(rng, -1.5, 1.5);
  return v;
}

// Loss of a trajectory: distance to a target at the end plus a weighted sum of all positions.
double traj_loss(const std::vector<nx::Vec3>& palm, std::vector<nx::Vec3>& grad) {
  const nx::Vec3 target = {0.15, 0.60, 0.30};
  double l = 0;
  grad.assign(palm.size(), nx::Vec3{});
  for (std::size_t k = 0; k < palm.size(); ++k)
    for (int a = 0; a < 3; ++a) {
      const double w = 0.1 * std::sin(static_cast<double>(k + 3 * a));
      l += w * (palm[k][a] - target[a]);  // relative to the target: keeps the loss small, FD accurate
      grad[k][a] += w;
    }
  const auto& y = palm.back();
  for (int a = 0; a < 3; ++a) {
    l += 100.0 * (y[a] - target[a]) * (y[a] - target[a]);
    grad.back()[a] += 200.0 * (y[a] - target[a]);
  }
  return l;
}

}  // namespace

TEST(Narx, WeightJacobianMatchesFiniteDifferences) {
  nx::NarxNet net = random_net(6, 2, 3, 1);
  const VectorXd r = random_vector(net.regressors(), 2);
  MatrixXd J(3, net.parameter_count());
  net.jacobian_params(r, J);
  const double h = 1e-6;
  MatrixXd F(3, net.parameter_count());
  for (int p = 0; p < net.parameter_count(); ++p) {
    nx::NarxNet a = net, b = net;
    a.parameters()[p] += h;
    b.parameters()[p] -= h;
    F.col(p) = (a.forward(r) - b.forward(r)) / (2 * h);
  }
  for (int o = 0; o < 3; ++o)
    EXPECT_LE(rel_error(J.row(o).transpose(), F.row(o).transpose()), 1e-5) << "output " << o;
  const MatrixXd Jr = net.jacobian_regressor(r);
  for (int i = 0; i < net.regressors(); ++i) {
    VectorXd ra = r, rb = r;
    ra[i] += h;
    rb[i] -= h;
    const Eigen::Vector3d fd = (net.forward(ra) - net.forward(rb)) / (2 * h);
    EXPECT_LE(rel_error(Jr.col(i), fd), 1e-5) << "regressor " << i;
  }
}

class NarxBoth : public ::testing::TestWithParam<bool> {};  // without / with the command integral
INSTANTIATE_TEST_SUITE_P(Regressors, NarxBoth, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool>& p) {
                           return p.param ? "command_integral" : "plain";
                         });

TEST_P(NarxBoth, RolloutCommandGradientMatchesFiniteDifferences) {
  nx::NarxNet net = random_net(8, 2, 2, 3, GetParam());
  const std::size_t K = 40;
  const auto u = lancio::testing::babble_commands(K, 3, 9);
  const nx::Vec3 y0 = robot::kSetupPalm;
  std::vector<nx::Vec7> grad;
  std::vector<nx::Vec3> traj;
  nx::rollout_loss_and_gradient(net, y0, u, traj_loss, &grad, &traj);
  ASSERT_EQ(grad.size(), K);
  ASSERT_EQ(traj.size(), K);
  VectorXd g(static_cast<Eigen::Index>(7 * K)), fd(static_cast<Eigen::Index>(7 * K));
  const double h = 1e-2;  // deg/s: commands are O(10) deg/s, and the gradients are small next to the loss
  for (std::size_t k = 0; k < K; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j) {
      auto up = u, um = u;
      up[k][j] += h;
      um[k][j] -= h;
      const double lp = nx::rollout_loss_and_gradient(net, y0, up, traj_loss, nullptr);
      const double lm = nx::rollout_loss_and_gradient(net, y0, um, traj_loss, nullptr);
      g[static_cast<Eigen::Index>(7 * k) + j] = grad[k][j];
      fd[static_cast<Eigen::Index>(7 * k) + j] = (lp - lm) / (2 * h);
    }
  EXPECT_LE(rel_error(g, fd), 1e-5);
  // Per command too (those that matter): every u_k influences the final position.
  for (std::size_t k = 0; k < K; ++k) {
    const auto seg = static_cast<Eigen::Index>(7 * k);
    EXPECT_LE(rel_error(g.segment(seg, 7), fd.segment(seg, 7)), 1e-5) << "step " << k;
  }
}

TEST_P(NarxBoth, RolloutWeightGradientsBpttAndForwardSensitivityMatchFiniteDifferences) {
  nx::NarxNet net = random_net(5, 3, 2, 5, GetParam());
  const std::size_t K = 30;
  const auto u = lancio::testing::babble_commands(K, 2, 11);
  nx::RolloutState start = nx::rest_state(net, {0.12, 0.55, 0.27});
  start.y_history[1] = {0.121, 0.551, 0.271};  // a measured history, not only the rest state
  start.u_history[0] = {1, -2, 3, 0, 0.5, 0, 1};
  start.command_integral = {0.5, -1, 2, 0, 0, 0.3, 0};  // a window that starts mid-trial
  auto loss_of = [&](const nx::NarxNet& n) {
    std::vector<nx::Vec3> dl;
    return traj_loss(nx::rollout(n, start, u).palm, dl);
  };
  const nx::Rollout ro = nx::rollout(net, start, u);
  std::vector<nx::Vec3> dl;
  traj_loss(ro.palm, dl);
  VectorXd g = VectorXd::Zero(net.parameter_count());
  nx::rollout_backward(net, ro, dl, &g);
  const MatrixXd S = nx::rollout_jacobian_params(net, start, u);  // d palm_n / d theta
  VectorXd fd(net.parameter_count());
  MatrixXd Sfd(S.rows(), S.cols());
  const double h = 1e-6;
  for (int p = 0; p < net.parameter_count(); ++p) {
    nx::NarxNet a = net, b = net;
    a.parameters()[p] += h;
    b.parameters()[p] -= h;
    fd[p] = (loss_of(a) - loss_of(b)) / (2 * h);
    const auto ra = nx::rollout(a, start, u), rb = nx::rollout(b, start, u);
    for (std::size_t k = 0; k < K; ++k)
      for (int c = 0; c < 3; ++c)
        Sfd(static_cast<Eigen::Index>(3 * k) + c, p) =
            (ra.palm[k][c] - rb.palm[k][c]) / (2 * h) / net.output_norm.scale[c];
  }
  EXPECT_LE(rel_error(g, fd), 1e-5);
  for (Eigen::Index row = 0; row < S.rows(); ++row)
    EXPECT_LE(rel_error(S.row(row).transpose(), Sfd.row(row).transpose()), 1e-5) << "row " << row;
}

TEST_P(NarxBoth, HostForwardPassMatchesFirmwareKernel) {
  for (auto [hidden, ny, nu] :
       {std::tuple{20, 2, 2}, std::tuple{7, 1, 1}, std::tuple{33, 4, 3}, std::tuple{64, 8, 8}}) {
    nx::NarxNet net = random_net(hidden, ny, nu, static_cast<std::uint64_t>(hidden), GetParam());
    // Through the file format, as the controller gets it.
    const auto m = net.to_model_ptr();
    std::vector<std::uint8_t> bytes(lancio::model::serialized_size(*m));
    ASSERT_EQ(lancio::model::serialize(*m, bytes), bytes.size());
    auto parsed = std::make_unique<lancio::model::Model>();
    lancio::model::ModelError e;
    ASSERT_TRUE(lancio::model::parse(bytes, *parsed, e)) << e.field << " " << e.reason;
    EXPECT_EQ(parsed->command_integral, GetParam());
    auto kernel = std::make_unique<lancio::model::NarxKernel<>>();
    ASSERT_TRUE(kernel->configure(*parsed));
    const nx::NarxNet back = nx::NarxNet::from_model(*parsed);
    EXPECT_EQ(back.parameters(), net.parameters());

    const std::size_t K = 500;
    const auto u = lancio::testing::babble_commands(K, 4, 77);
    const nx::Vec3 y0 = robot::kSetupPalm;
    // Closed loop.
    const nx::Rollout ro = nx::rollout(net, nx::rest_state(net, y0), u);
    kernel->reset(y0, lancio::model::Command{});
    double worst = 0;
    for (std::size_t k = 0; k < K; ++k) {
      const auto y = kernel->step(u[k]);
      for (int a = 0; a < 3; ++a)
        worst = std::max(worst, std::abs(y[a] - ro.palm[k][a]) / std::max(std::abs(ro.palm[k][a]), 1e-12));
    }
    EXPECT_LE(worst, 1e-6) << "closed loop, hidden " << hidden;
    // Open loop (series-parallel) on a trial: host regressor from the data vs kernel step(u, y_measured).
    ds::Trial t;
    for (std::size_t k = 0; k < K; ++k) {
      ds::Step s;
      s.command = u[k];
      s.palm = ro.palm[(k + 7) % K];
      t.steps.push_back(s);
    }
    kernel->reset(t.steps[0].palm, lancio::model::Command{});
    worst = 0;
    for (std::size_t k = 0; k + 1 < K; ++k) {
      const auto y = kernel->step(t.steps[k].command, t.steps[k].palm);
      const auto yh = net.denormalise_palm(net.forward(net.open_loop_regressor(t, k)));
      for (int a = 0; a < 3; ++a)
        worst = std::max(worst, std::abs(y[a] - yh[a]) / std::max(std::abs(yh[a]), 1e-12));
    }
    EXPECT_LE(worst, 1e-6) << "open loop, hidden " << hidden;
  }
}

// The open-loop normal equations, accumulated from the Jacobian's Kronecker structure without forming it,
// equal J^T J, J^T e and the SSE summed from the per-sample Jacobian rows (NarxNet::jacobian_params), on 1
// and 3 threads, with and without the command integral.
TEST_P(NarxBoth, OpenLoopNormalEquationsEqualTheJacobianProducts) {
  const bool integral = GetParam();
  const nx::NarxNet net = random_net(6, integral ? 1 : 2, 3, 41, integral);
  // Data from another network, so that the residuals are far from zero.
  const auto trials =
      lancio::testing::teacher_trials(random_net(6, integral ? 1 : 2, 3, 42, integral), 4, 60, 9);
  const int np = net.parameter_count();
  MatrixXd jtj = MatrixXd::Zero(np, np), jac(3, np);
  VectorXd jte = VectorXd::Zero(np);
  double sse = 0;
  for (const auto& t : trials)
    for (std::size_t k = 0; k + 1 < t.steps.size(); ++k) {
      const VectorXd r = net.open_loop_regressor(t, k);
      net.jacobian_params(r, jac);
      const Eigen::Vector3d e = net.forward(r) - net.normalise_palm(t.steps[k + 1].palm);
      jtj += jac.transpose() * jac;
      jte += jac.transpose() * e;
      sse += e.squaredNorm();
    }
  for (int threads : {1, 3}) {
    const nx::NormalEquations ne = nx::open_loop_normal_equations(net, trials, threads);
    ASSERT_EQ(ne.jtj.rows(), np);
    EXPECT_LE((ne.jtj - jtj).cwiseAbs().maxCoeff(), 1e-12 * jtj.cwiseAbs().maxCoeff())
        << threads << " threads";
    EXPECT_LE((ne.jtj - ne.jtj.transpose()).cwiseAbs().maxCoeff(), 0.0);
    EXPECT_LE((ne.jte - jte).cwiseAbs().maxCoeff(), 1e-12 * jte.cwiseAbs().maxCoeff());
    EXPECT_NEAR(ne.sse, sse, 1e-12 * sse);
  }
  EXPECT_GT(sse, 0.0);
}

// The closed-loop problem built by hand from each window's sensitivity matrix (rollout_jacobian_params) and
// residual: J^T J, J^T e and the SSE of [I; wv D1; wa D2] applied to both, D1 and D2 the first and second
// differences along the window (per output); with d = {} the position residuals alone.
namespace {
struct ClosedLoopReference {
  MatrixXd jtj;
  VectorXd jte;
  double sse = 0;
};
ClosedLoopReference closed_loop_reference(const nx::NarxNet& net, const std::vector<ds::Trial>& trials,
                                          const nx::Derivatives& d = {}) {
  const int np = net.parameter_count();
  ClosedLoopReference ref{MatrixXd::Zero(np, np), VectorXd::Zero(np), 0};
  for (const auto& t : trials) {
    std::vector<nx::Vec7> u;
    for (std::size_t k = 0; k + 1 < t.steps.size(); ++k) u.push_back(t.steps[k].command);
    const auto start = nx::rest_state(net, t.steps[0].palm);
    const MatrixXd S = nx::rollout_jacobian_params(net, start, u);
    const nx::Rollout ro = nx::rollout(net, start, u);
    const auto n = static_cast<Eigen::Index>(u.size());
    VectorXd e(3 * n);
    for (Eigen::Index k = 0; k < n; ++k)
      e.segment<3>(3 * k) = net.normalise_palm(ro.palm[static_cast<std::size_t>(k)]) -
                            net.normalise_palm(t.steps[static_cast<std::size_t>(k) + 1].palm);
    // The stacked operator: identity, then first differences (steps 1..n-1), then second (2..n-1).
    const Eigen::Index dv = d.velocity > 0 ? n - 1 : 0, da = d.acceleration > 0 ? n - 2 : 0;
    MatrixXd A = MatrixXd::Zero(3 * (n + dv + da), 3 * n);
    A.topRows(3 * n).setIdentity();
    for (Eigen::Index k = 1; k <= dv; ++k)
      for (int o = 0; o < 3; ++o) {
        A(3 * n + 3 * (k - 1) + o, 3 * k + o) = d.velocity;
        A(3 * n + 3 * (k - 1) + o, 3 * (k - 1) + o) = -d.velocity;
      }
    for (Eigen::Index k = 2; k < 2 + da; ++k)
      for (int o = 0; o < 3; ++o) {
        const Eigen::Index row = 3 * (n + dv) + 3 * (k - 2) + o;
        A(row, 3 * k + o) = d.acceleration;
        A(row, 3 * (k - 1) + o) = -2 * d.acceleration;
        A(row, 3 * (k - 2) + o) = d.acceleration;
      }
    const MatrixXd AS = A * S;
    const VectorXd Ae = A * e;
    ref.jtj += AS.transpose() * AS;
    ref.jte += AS.transpose() * Ae;
    ref.sse += Ae.squaredNorm();
  }
  return ref;
}
}  // namespace

// The closed-loop normal equations (rows gathered across windows into blocks) equal the products of each
// window's sensitivity matrix (rollout_jacobian_params); trials shorter than the horizon are one window each,
// from the rest state. J^T J is summed from single-precision block products: equal to float rounding; J^T e
// and the SSE are double.
TEST_P(NarxBoth, ClosedLoopNormalEquationsEqualTheSensitivityProducts) {
  const bool integral = GetParam();
  const nx::NarxNet net = random_net(5, 2, 2, 51, integral);
  const auto trials = lancio::testing::teacher_trials(random_net(5, 2, 2, 52, integral), 5, 120, 4);
  const auto [jtj, jte, sse] = closed_loop_reference(net, trials);
  for (int threads : {1, 3}) {
    const nx::NormalEquations ne = nx::closed_loop_normal_equations(net, trials, 200, 200, threads);
    ASSERT_EQ(ne.jtj.rows(), net.parameter_count());
    EXPECT_LE((ne.jtj - jtj).cwiseAbs().maxCoeff(), 1e-6 * jtj.cwiseAbs().maxCoeff())
        << threads << " threads";
    EXPECT_LE((ne.jte - jte).cwiseAbs().maxCoeff(), 1e-10 * jte.cwiseAbs().maxCoeff());
    EXPECT_NEAR(ne.sse, sse, 1e-10 * sse);
  }
  EXPECT_GT(sse, 0.0);
}

// With difference residuals the closed loop's problem is the differenced one of closed_loop_reference.
TEST_P(NarxBoth, ClosedLoopNormalEquationsWithDerivativesAreThoseOfTheDifferencedResiduals) {
  const bool integral = GetParam();
  const nx::NarxNet net = random_net(5, 2, 2, 61, integral);
  const auto trials = lancio::testing::teacher_trials(random_net(5, 2, 2, 62, integral), 4, 90, 4);
  const nx::Derivatives d{3.0, 7.0};
  const auto [jtj, jte, sse] = closed_loop_reference(net, trials, d);
  for (int threads : {1, 3}) {
    const nx::NormalEquations ne = nx::closed_loop_normal_equations(net, trials, 200, 200, threads, d);
    // J^T J from single-precision blocks: the weighted difference rows are larger, and so is the rounding.
    EXPECT_LE((ne.jtj - jtj).cwiseAbs().maxCoeff(), 1e-5 * jtj.cwiseAbs().maxCoeff())
        << threads << " threads";
    EXPECT_LE((ne.jte - jte).cwiseAbs().maxCoeff(), 1e-10 * jte.cwiseAbs().maxCoeff());
    EXPECT_NEAR(ne.sse, sse, 1e-10 * sse);
  }
  // And the differences do add to the problem: without them the SSE is the position residuals' alone.
  EXPECT_LT(nx::closed_loop_normal_equations(net, trials, 200, 200, 1).sse, sse);
}

TEST(Narx, LevenbergMarquardtLearnsATeacherToNearZeroError) {
  const nx::NarxNet teacher = lancio::testing::make_teacher(4, 2, 2, 21);
  const auto trials = lancio::testing::teacher_trials(teacher, 12, 300, 5);
  nx::TrainOptions o;
  o.hidden = 8;  // a student larger than the teacher (hidden 4 students stall in local minima for some seeds)
  o.ny = 2;
  o.nu = 2;
  o.epochs = 400;
  o.goal = 1e-10;  // normalised MSE: stop there
  o.cl_epochs = 5;
  o.cl_horizon = 100;
  o.val_ratio = 0.25;
  o.patience = 10;
  o.seed = 3;
  o.threads = 2;
  std::ostringstream progress;
  o.progress = &progress;
  nx::TrainReport rep;
  const nx::NarxNet student = nx::train_narx(trials, o, &rep);
  // A real assertion on the achieved error, in physical units through the firmware kernel.
  const auto m = student.to_model_ptr();
  const auto r = lancio::eval::evaluate(*m, trials);
  ASSERT_TRUE(r.one_step.has_value());
  EXPECT_LT(r.one_step->mean_mm, 0.002) << progress.str();
  EXPECT_LT(r.one_step->max_mm, 0.05) << progress.str();
  EXPECT_LT(r.free_run[1].pooled.max_mm, 0.05) << progress.str();   // free run, first second
  EXPECT_LT(r.free_run[3].pooled.mean_mm, 0.01) << progress.str();  // free run, whole trials
  EXPECT_LT(rep.open_train_mse, 1e-9);
  EXPECT_NE(progress.str().find("ETA"), std::string::npos);
  // The untrained initialisation is far from that.
  nx::NarxNet init(8, 2, 2);
  init.set_normalisation(trials);
  init.initialise(3);
  EXPECT_GT(nx::open_loop_mse(init, trials), 1e3 * rep.open_train_mse);
}

TEST(Narx, TrainingIsDeterministicForASeedWhateverTheThreadCount) {
  const nx::NarxNet teacher = lancio::testing::make_teacher(3, 2, 1, 8);
  const auto trials = lancio::testing::teacher_trials(teacher, 6, 120, 2);
  nx::TrainOptions o;
  o.hidden = 3;
  o.ny = 2;
  o.nu = 1;
  o.epochs = 15;
  o.cl_epochs = 3;
  o.threads = 2;
  o.seed = 99;
  const nx::NarxNet a = nx::train_narx(trials, o), b = nx::train_narx(trials, o);
  EXPECT_EQ(a.parameters(), b.parameters());
  // Bit-identical on 1, 3 and more threads than parts too: the work is split into fixed parts, reduced in
  // order.
  for (int threads : {1, 3, 2 * nx::kTrainParts}) {
    o.threads = threads;
    EXPECT_EQ(nx::train_narx(trials, o).parameters(), a.parameters()) << threads << " threads";
  }
  o.threads = 2;
  o.seed = 100;
  const nx::NarxNet c = nx::train_narx(trials, o);
  EXPECT_NE(a.parameters(), c.parameters());
}

// A teacher that sees the command integral (a posture-dependent response, like an arm far from the setup
// posture): a student with the integral learns it; one without it cannot.
TEST(Narx, TheCommandIntegralIsLearnedWhereThePostureMatters) {
  const nx::NarxNet teacher = lancio::testing::make_teacher(4, 2, 2, 31, true, true);
  const auto trials = lancio::testing::teacher_trials(teacher, 8, 200, 7);
  nx::TrainOptions o;
  o.hidden = 8;
  o.ny = 2;
  o.nu = 2;
  o.epochs = 100;
  o.goal = 1e-10;
  o.cl_epochs = 0;
  o.val_ratio = 0;
  o.seed = 3;
  o.threads = 2;
  o.command_integral = true;
  const nx::NarxNet with = nx::train_narx(trials, o);
  o.command_integral = false;
  const nx::NarxNet without = nx::train_narx(trials, o);
  const auto rw = lancio::eval::evaluate(*with.to_model_ptr(), trials);
  const auto rn = lancio::eval::evaluate(*without.to_model_ptr(), trials);
  ASSERT_TRUE(rw.one_step && rn.one_step);
  EXPECT_LT(rw.free_run[3].pooled.mean_mm, 0.1);  // whole trials, free run
  EXPECT_GT(rn.free_run[3].pooled.mean_mm, 10 * rw.free_run[3].pooled.mean_mm);
}
