// ForwardModel: the planner's rollout agrees with the firmware kernel (common/inference.hpp) that lancio-rt
// runs, and its BPTT gradient of a trajectory loss w.r.t. every command agrees with finite differences.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "models.hpp"

namespace lancio::planner {
namespace {

using test::kSetupPalm;

struct Case {
  const char* name;
  std::unique_ptr<model::Model> (*make)();
};
std::unique_ptr<model::Model> make_narx() {
  return test::narx_model(10, 2, 2, 3);
}
std::unique_ptr<model::Model> make_narx_deep() {
  return test::narx_model(8, 3, 4, 5);
}
std::unique_ptr<model::Model> make_lstm() {
  return test::lstm_model(10, 4);
}

class ForwardModelTest : public ::testing::TestWithParam<int> {
 protected:
  void SetUp() override {
    static const Case cases[] = {{"narx", make_narx}, {"narx_ny3_nu4", make_narx_deep}, {"lstm", make_lstm}};
    const Case& c = cases[GetParam()];
    model_ = c.make();
    fm_ = ForwardModel::create(*model_, kSetupPalm);
  }
  std::unique_ptr<model::Model> model_;
  std::unique_ptr<ForwardModel> fm_;
};

TEST_P(ForwardModelTest, KindFingerprintAndNormalisation) {
  EXPECT_EQ(fm_->kind(), model_->kind);
  EXPECT_EQ(fm_->fingerprint(), model::fingerprint(*model_));
  EXPECT_NE(fm_->fingerprint(), 0u);
  for (std::size_t j = 0; j < robot::kArmJoints; ++j) {
    EXPECT_EQ(fm_->input_normalisation().offset[j], model_->input_norm.offset[j]);
    EXPECT_EQ(fm_->input_normalisation().scale[j], model_->input_norm.scale[j]);
  }
}

TEST_P(ForwardModelTest, PredictAgreesWithTheFirmwareKernel) {
  const RowMatrix U = test::random_commands(60, 11, 40.0);
  const RowMatrix Y = fm_->predict(U);
  ASSERT_EQ(Y.rows(), 60);
  ASSERT_EQ(Y.cols(), 3);
  const RowMatrix ref = test::kernel_rollout(*model_, U);
  ASSERT_EQ(ref.rows(), 60);
  double worst = 0;
  for (Eigen::Index k = 0; k < 60; ++k)
    for (int a = 0; a < 3; ++a) worst = std::max(worst, std::abs(Y(k, a) - ref(k, a)));
  EXPECT_LE(worst, 1e-9);
  // The trajectory moves (a constant rollout would agree trivially).
  EXPECT_GT((Y.row(59) - Y.row(0)).norm(), 1e-4);
  // The model was not modified and a second call gives the same rows (no state carried between rollouts).
  EXPECT_EQ(fm_->predict(U), Y);
}

TEST_P(ForwardModelTest, PredictStartsFromTheSetupPostureAtRest) {
  // A zero command from rest: the first row is the kernel's first step after reset(setup, 0).
  const RowMatrix U = RowMatrix::Zero(5, 7);
  const RowMatrix Y = fm_->predict(U);
  const RowMatrix ref = test::kernel_rollout(*model_, U);
  for (Eigen::Index k = 0; k < 5; ++k)
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(Y(k, a), ref(k, a), 1e-12) << "k " << k << " axis " << a;
  if (model_->kind == model::Kind::narx) {
    // The NARX starts from the palm given to create(): another setup palm gives another first row.
    const Vec3 other{kSetupPalm[0] + 0.02, kSetupPalm[1] - 0.02, kSetupPalm[2] + 0.01};
    auto fm2 = ForwardModel::create(*model_, other);
    const RowMatrix Y2 = fm2->predict(U);
    const RowMatrix ref2 = test::kernel_rollout(*model_, U, other);
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(Y2(0, a), ref2(0, a), 1e-12);
    EXPECT_GT((Y2.row(0) - Y.row(0)).norm(), 1e-6);
  }
}

TEST_P(ForwardModelTest, LossGradientMatchesFiniteDifferences) {
  const int K = 30;
  const RowMatrix U = test::random_commands(K, 21, 30.0);
  const Vec3 p{0.15, 0.60, 0.30};
  std::mt19937_64 rng(5);
  RowMatrix W(K, 3);
  for (Eigen::Index i = 0; i < W.size(); ++i) W.data()[i] = test::unif(rng, -1, 1);
  // L = ||Y(K-1) - p||^2 + sum_k W(k) . Y(k) + 0.5 sum_k ||Y(k)||^2
  const TrajectoryLoss loss = [&](const RowMatrix& Y, RowMatrix& dY) {
    EXPECT_EQ(dY.rows(), Y.rows());
    EXPECT_EQ(dY.cols(), 3);
    EXPECT_EQ(dY.squaredNorm(), 0.0);  // pre-sized and zeroed
    double L = 0;
    for (int a = 0; a < 3; ++a) {
      const double e = Y(K - 1, a) - p[static_cast<std::size_t>(a)];
      L += e * e;
      dY(K - 1, a) += 2 * e;
    }
    for (Eigen::Index k = 0; k < Y.rows(); ++k)
      for (int a = 0; a < 3; ++a) {
        L += W(k, a) * Y(k, a) + 0.5 * Y(k, a) * Y(k, a);
        dY(k, a) += W(k, a) + Y(k, a);
      }
    return L;
  };
  RowMatrix G, Yout;
  const double L0 = fm_->loss_and_gradient(U, loss, &G, &Yout);
  ASSERT_EQ(G.rows(), K);
  ASSERT_EQ(G.cols(), 7);
  EXPECT_EQ(Yout, fm_->predict(U));
  RowMatrix dummy(K, 3);
  dummy.setZero();
  EXPECT_DOUBLE_EQ(L0, loss(fm_->predict(U), dummy));
  // The value without a gradient is the same.
  EXPECT_EQ(fm_->loss_and_gradient(U, loss, nullptr), L0);

  const double h = 1e-3;  // deg/s (the inputs are scaled by ~20 deg/s)
  RowMatrix FD(K, 7);
  for (Eigen::Index k = 0; k < K; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j) {
      RowMatrix Up = U, Um = U;
      Up(k, j) += h;
      Um(k, j) -= h;
      FD(k, j) =
          (fm_->loss_and_gradient(Up, loss, nullptr) - fm_->loss_and_gradient(Um, loss, nullptr)) / (2 * h);
    }
  EXPECT_LT(test::relative_error(test::flat(G), test::flat(FD)), 1e-5);
  EXPECT_GT(G.cwiseAbs().maxCoeff(), 1e-6);  // not a trivially zero gradient
  // The earliest command influences the final point through the recurrence (BPTT, not only the last step).
  EXPECT_GT(G.row(0).cwiseAbs().maxCoeff(), 1e-8);
}

std::string case_name(const ::testing::TestParamInfo<int>& i) {
  static const char* const names[] = {"narx", "narx_ny3_nu4", "lstm"};
  return names[i.param];
}
INSTANTIATE_TEST_SUITE_P(Models, ForwardModelTest, ::testing::Values(0, 1, 2), case_name);

TEST(ForwardModel, RefusesAnInvalidModel) {
  auto m = test::narx_model();
  m->output_norm.scale[1] = 0;  // fails model::check
  EXPECT_THROW(ForwardModel::create(*m, kSetupPalm), std::invalid_argument);
  auto l = test::lstm_model();
  l->weights[3] = std::nan("");
  EXPECT_THROW(ForwardModel::create(*l, kSetupPalm), std::invalid_argument);
  auto k = test::narx_model();
  k->kind = static_cast<model::Kind>(9);
  EXPECT_THROW(ForwardModel::create(*k, kSetupPalm), std::invalid_argument);
}

}  // namespace
}  // namespace lancio::planner
