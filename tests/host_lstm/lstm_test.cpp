// Host LSTM: finite-difference gradients (weights, initial state, commands), agreement with the firmware's
// LstmKernel, model conversion and files, the dataset alignment.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <random>

#include "lancio/common/inference.hpp"
#include "lancio/host/lstm.hpp"
#include "lancio/host/lstm_train.hpp"
#include "synthetic.hpp"

namespace lancio::lstm {
namespace {

Matrix random_matrix(Eigen::Index r, Eigen::Index c, std::mt19937_64& rng, double scale = 1.0) {
  Matrix m(r, c);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = scale * (2 * test::u01(rng) - 1);
  return m;
}

// A loss with a non-trivial gradient everywhere: L = sum(W ⊙ y) + 0.5 * |y|^2.
double loss_of(const Matrix& y, const Matrix& w) {
  return (w.array() * y.array()).sum() + 0.5 * y.squaredNorm();
}

// Relative error of a gradient against finite differences: per component, relative to the component or
// (for components near zero) to 1e-3 of the largest one.
double relative_error(const Vector& g, const Vector& fd) {
  const double scale = std::max(g.cwiseAbs().maxCoeff(), fd.cwiseAbs().maxCoeff());
  double worst = 0;
  for (Eigen::Index i = 0; i < g.size(); ++i) {
    const double den = std::max({std::abs(g[i]), std::abs(fd[i]), 1e-3 * scale});
    worst = std::max(worst, std::abs(g[i] - fd[i]) / den);
  }
  return worst;
}

TEST(LstmGradient, WeightsAndInitialStateMatchFiniteDifferences) {
  std::mt19937_64 rng(7);
  const int H = 6;
  const Eigen::Index T = 13;
  Vector theta = init_parameters(H, 3) * 2.0;  // larger weights: saturating gates get exercised too
  const Matrix x = random_matrix(kInputs, T, rng);
  const Vector h0 = random_matrix(H, 1, rng, 0.5), c0 = random_matrix(H, 1, rng, 0.5);
  const Matrix w = random_matrix(kOutputs, T, rng);
  const Vector dhT = random_matrix(H, 1, rng, 0.3), dcT = random_matrix(H, 1, rng, 0.3);

  // Loss including a linear function of the final state, to check the dh_T / dc_T inputs.
  auto total = [&](const Vector& th, const Vector& hh, const Vector& cc) {
    Tape t;
    Matrix y;
    forward(th, H, x, hh, cc, t, y);
    return loss_of(y, w) + dhT.dot(t.h.col(T)) + dcT.dot(t.c.col(T));
  };
  Tape tape;
  Matrix y;
  forward(theta, H, x, h0, c0, tape, y);
  const Matrix dy = w + y;
  Vector g = Vector::Zero(theta.size()), dh0, dc0;
  Matrix dx;
  backward(theta, tape, dy, dhT, dcT, g, &dx, &dh0, &dc0);

  const double eps = 1e-6;
  Vector fd(theta.size());
  for (Eigen::Index i = 0; i < theta.size(); ++i) {
    Vector p = theta, m = theta;
    p[i] += eps;
    m[i] -= eps;
    fd[i] = (total(p, h0, c0) - total(m, h0, c0)) / (2 * eps);
  }
  EXPECT_LE(relative_error(g, fd), 1e-5);

  Vector fdh(H), fdc(H);
  for (int i = 0; i < H; ++i) {
    Vector p = h0, m = h0;
    p[i] += eps;
    m[i] -= eps;
    fdh[i] = (total(theta, p, c0) - total(theta, m, c0)) / (2 * eps);
    p = c0;
    m = c0;
    p[i] += eps;
    m[i] -= eps;
    fdc[i] = (total(theta, h0, p) - total(theta, h0, m)) / (2 * eps);
  }
  EXPECT_LE(relative_error(dh0, fdh), 1e-5);
  EXPECT_LE(relative_error(dc0, fdc), 1e-5);

  // Inputs.
  Vector gx = Eigen::Map<const Vector>(dx.data(), dx.size()), fdx(dx.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    Matrix xp = x, xm = x;
    xp.data()[i] += eps;
    xm.data()[i] -= eps;
    Tape t;
    Matrix yp, ym;
    forward(theta, H, xp, h0, c0, t, yp);
    const double lp = loss_of(yp, w) + dhT.dot(t.h.col(T)) + dcT.dot(t.c.col(T));
    forward(theta, H, xm, h0, c0, t, ym);
    const double lm = loss_of(ym, w) + dhT.dot(t.h.col(T)) + dcT.dot(t.c.col(T));
    fdx[i] = (lp - lm) / (2 * eps);
  }
  EXPECT_LE(relative_error(gx, fdx), 1e-5);
}

std::unique_ptr<model::Model> random_model(int hidden, std::uint64_t seed, bool command_integral = false) {
  Normalisation n;
  std::mt19937_64 rng(seed);
  n.command_integral = command_integral;
  for (int j = 0; command_integral && j < kInputs; ++j) {
    n.integral.offset[static_cast<std::size_t>(j)] = 2 * (2 * test::u01(rng) - 1);
    n.integral.scale[static_cast<std::size_t>(j)] = 1 + 4 * test::u01(rng);
  }
  for (int j = 0; j < kInputs; ++j) {
    n.input.offset[static_cast<std::size_t>(j)] = 5 * (2 * test::u01(rng) - 1);
    n.input.scale[static_cast<std::size_t>(j)] = 2 + 10 * test::u01(rng);
  }
  const double setup[3] = {0.1141, 0.5582, 0.2639};
  for (int a = 0; a < kOutputs; ++a) {
    n.output.offset[static_cast<std::size_t>(a)] = setup[a];
    n.output.scale[static_cast<std::size_t>(a)] = 0.02 + 0.05 * test::u01(rng);
  }
  return to_model(init_parameters(hidden, seed, command_integral) * 1.5, hidden, n);
}

class LstmCommands : public ::testing::TestWithParam<bool> {};

TEST_P(LstmCommands, GradientOfATrajectoryLossMatchesFiniteDifferences) {
  // The planner's use: a free run from zero state in physical units, loss on the final palm and on the
  // whole path; gradient w.r.t. every command u(0..K-1). With the command integral, u(k) also reaches every
  // later step through s(t).
  const auto m = random_model(9, 11, GetParam());
  Rollout ro(*m);
  const Eigen::Index K = 25;
  std::mt19937_64 rng(5);
  RowMatrix U(K, kInputs);
  for (Eigen::Index i = 0; i < U.size(); ++i) U.data()[i] = 20 * (2 * test::u01(rng) - 1);
  const Eigen::Vector3d target(0.15, 0.6, 0.3);
  RowMatrix wpath(K, kOutputs);
  for (Eigen::Index i = 0; i < wpath.size(); ++i) wpath.data()[i] = 2 * test::u01(rng) - 1;
  auto loss = [&](const RowMatrix& Y, RowMatrix* dY) {
    const Eigen::Vector3d e = Y.row(K - 1).transpose() - target;
    if (dY) {
      *dY = 0.1 * wpath;
      dY->row(K - 1) += 2 * e.transpose();
    }
    return e.squaredNorm() + 0.1 * (wpath.array() * Y.array()).sum();
  };
  const RowMatrix Y = ro.forward(U);
  RowMatrix dY;
  loss(Y, &dY);
  const RowMatrix dU = ro.command_gradient(dY);
  ASSERT_EQ(dU.rows(), K);
  ASSERT_EQ(dU.cols(), kInputs);

  Rollout probe(*m);
  Vector g(U.size()), fd(U.size());
  const double eps = 1e-5;  // commands are O(10) deg/s
  for (Eigen::Index k = 0; k < K; ++k)
    for (int j = 0; j < kInputs; ++j) {
      RowMatrix up = U, um = U;
      up(k, j) += eps;
      um(k, j) -= eps;
      const double lp = loss(probe.forward(up), nullptr), lm = loss(probe.forward(um), nullptr);
      g[k * kInputs + j] = dU(k, j);
      fd[k * kInputs + j] = (lp - lm) / (2 * eps);
    }
  EXPECT_LE(relative_error(g, fd), 1e-5);
  // The one-call form gives the same.
  RowMatrix dU2, Y2;
  const double l2 = ro.loss_and_gradient(
      U, [&](const RowMatrix& y, RowMatrix& d) { return loss(y, &d); }, &dU2, &Y2);
  EXPECT_EQ(l2, loss(Y, nullptr));
  EXPECT_TRUE(dU2 == dU);
  EXPECT_TRUE(Y2 == Y);
  // The last command only affects the last output: its gradient is not zero, nothing is shifted.
  EXPECT_GT(dU.row(K - 1).norm(), 0.0);
}

TEST_P(LstmCommands, HostForwardMatchesFirmwareKernel) {
  for (int hidden : {41, 128}) {
    const auto m = random_model(hidden, 100 + static_cast<std::uint64_t>(hidden), GetParam());
    ASSERT_EQ(m->command_integral, GetParam());
    // Through the file format, as the firmware would receive it. ctest runs both parameters at once: each its
    // own file (one shared name raced: one run's rename found the other's file gone).
    const auto path = std::filesystem::temp_directory_path() /
                      ("lancio_lstm_kernel_" + std::to_string(hidden) +
                       (GetParam() ? "_integral" : "_commands") + "_" + std::to_string(::getpid()) + ".lncm");
    save_model(path, *m);
    const auto loaded = load_model(path);
    std::filesystem::remove(path);

    static model::LstmKernel<> kernel;  // about 6 KB of state: static, as on the robot
    ASSERT_TRUE(static_cast<bool>(kernel.configure(*loaded)));
    kernel.reset();
    const Eigen::Index K = 300;
    std::mt19937_64 rng(9);
    RowMatrix U(K, kInputs);
    for (Eigen::Index i = 0; i < U.size(); ++i) U.data()[i] = 30 * (2 * test::u01(rng) - 1);
    Rollout ro(*m);
    const RowMatrix Y = ro.forward(U);
    double worst = 0;
    for (Eigen::Index k = 0; k < K; ++k) {
      model::Command u;
      for (int j = 0; j < kInputs; ++j) u[static_cast<std::size_t>(j)] = U(k, j);
      const model::Palm p = kernel.step(u);
      for (int a = 0; a < kOutputs; ++a)
        worst = std::max(worst, std::abs(p[static_cast<std::size_t>(a)] - Y(k, a)) / std::abs(Y(k, a)));
    }
    EXPECT_LE(worst, 1e-6) << "hidden " << hidden;
    EXPECT_LE(worst, 1e-12) << "hidden " << hidden << " (same equations: only rounding should differ)";
    // After a reset the kernel starts again from zero state and a zero integral.
    kernel.reset();
    model::Command u0;
    for (int j = 0; j < kInputs; ++j) u0[static_cast<std::size_t>(j)] = U(0, j);
    const model::Palm again = kernel.step(u0);
    for (int a = 0; a < kOutputs; ++a) EXPECT_EQ(again[static_cast<std::size_t>(a)], Y(0, a));
  }
}

INSTANTIATE_TEST_SUITE_P(WithAndWithoutTheCommandIntegral, LstmCommands, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& p) {
                           return p.param ? "integral" : "commands";
                         });

TEST(LstmModel, TheCommandIntegralAddsSevenInputColumnsAndRoundTripsThroughTheFile) {
  const auto m = random_model(17, 4, true);
  EXPECT_TRUE(m->command_integral);
  EXPECT_EQ(m->weight_count(), static_cast<std::size_t>(parameter_count(17, true)));
  EXPECT_EQ(parameter_count(17, true) - parameter_count(17), 4 * 17 * kInputs);
  const auto path = std::filesystem::temp_directory_path() / "lancio_lstm_integral.lncm";
  save_model(path, *m);
  const auto loaded = load_model(path);
  std::filesystem::remove(path);
  EXPECT_TRUE(loaded->command_integral);
  EXPECT_EQ(loaded->integral_norm.scale, m->integral_norm.scale);
  EXPECT_EQ(model::fingerprint(*loaded), model::fingerprint(*m));
  const Normalisation n = normalisation_of(*loaded);
  EXPECT_TRUE(n.command_integral);
  // W_ih is 4H x 14: row 1 starts after the 14 columns of row 0.
  const model::LstmWeights w = model::lstm_weights(static_cast<const model::Model&>(*loaded));
  EXPECT_EQ(w.w_ih.cols(), 2 * kInputs);
  EXPECT_EQ(w.w_ih(1, 0), parameters_of(*loaded)[2 * kInputs]);
  // Parameters of the other layout are refused.
  EXPECT_THROW(to_model(init_parameters(17, 1), 17, n), std::invalid_argument);
  // The inputs: rows 7..13 are the normalised running sums of u dt.
  Matrix u = Matrix::Constant(kInputs, 3, 10.0);
  const Matrix x = normalised_inputs(u, n, 0.01);
  ASSERT_EQ(x.rows(), 2 * kInputs);
  EXPECT_NEAR(x(kInputs, 2), (0.3 - n.integral.offset[0]) / n.integral.scale[0], 1e-12);
}

TEST(LstmModel, ConversionRoundTripsAndRefusesBadSizes) {
  const auto m = random_model(17, 3);
  model::ModelError e;
  EXPECT_TRUE(model::check(*m, e)) << e.field << " " << e.reason;
  EXPECT_EQ(m->kind, model::Kind::lstm);
  EXPECT_EQ(m->weight_count(), static_cast<std::size_t>(parameter_count(17)));
  const Vector theta = parameters_of(*m);
  const auto again = to_model(theta, 17, normalisation_of(*m));
  EXPECT_EQ(model::fingerprint(*m), model::fingerprint(*again));
  EXPECT_THROW(to_model(theta, 18, normalisation_of(*m)), std::invalid_argument);
  EXPECT_THROW(to_model(init_parameters(129, 1), 129, normalisation_of(*m)), std::invalid_argument);
  // The weight layout is the model file's: W_ih first (row-major), W_out's first row after b.
  const model::LstmWeights w = model::lstm_weights(static_cast<const model::Model&>(*m));
  const model::LstmLayout l = model::lstm_layout(17);
  EXPECT_EQ(w.w_ih(1, 0), theta[kInputs]);
  EXPECT_EQ(w.w_out(0, 2), theta[static_cast<Eigen::Index>(l.w_out) + 2]);
}

TEST(LstmData, SequencesAreAlignedWithTheDatasetConvention) {
  const auto trials = test::make_trials(2, 20, 4);
  const Sequence s = sequence_of(trials[0]);
  ASSERT_EQ(s.u.cols(), 19);
  for (Eigen::Index k = 0; k < 19; ++k) {
    EXPECT_EQ(s.u(3, k), trials[0].steps[static_cast<std::size_t>(k)].command[3]);
    EXPECT_EQ(s.y(1, k), trials[0].steps[static_cast<std::size_t>(k + 1)].palm[1]);  // u(k) -> y(k+1)
  }
  dataset::Trial one;
  one.steps.resize(1);
  EXPECT_EQ(sequence_of(one).u.cols(), 0);
}

}  // namespace
}  // namespace lancio::lstm
