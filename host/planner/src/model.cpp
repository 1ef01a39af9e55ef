// ForwardModel: the planner's view of a NARX or LSTM (same equations as the firmware kernels), with the
// gradient of a trajectory loss w.r.t. every command by back-propagation through time.
#include <stdexcept>
#include <string>

#include "lancio/host/lstm.hpp"
#include "lancio/host/narx.hpp"
#include "lancio/host/planner.hpp"

namespace lancio::planner {
namespace {

class NarxForward final : public ForwardModel {
 public:
  NarxForward(const model::Model& m, const Vec3& y0) : net_(narx::NarxNet::from_model(m)), y0_(y0) {
    fingerprint_ = model::fingerprint(m);
    input_norm_ = m.input_norm;
  }
  model::Kind kind() const override { return model::Kind::narx; }

  RowMatrix predict(const RowMatrix& U) override {
    const auto ro = narx::rollout(net_, narx::rest_state(net_, y0_), to_rows(U));
    return from_rows(ro.palm);
  }

  double loss_and_gradient(const RowMatrix& U, const TrajectoryLoss& loss, RowMatrix* dL_dU,
                           RowMatrix* Y) override {
    const auto commands = to_rows(U);
    const auto ro = narx::rollout(net_, narx::rest_state(net_, y0_), commands);
    const RowMatrix y = from_rows(ro.palm);
    RowMatrix dy = RowMatrix::Zero(y.rows(), 3);
    const double value = loss(y, dy);
    if (dL_dU) {
      std::vector<narx::Vec3> dl(ro.palm.size());
      for (std::size_t k = 0; k < dl.size(); ++k)
        for (int a = 0; a < 3; ++a) dl[k][static_cast<std::size_t>(a)] = dy(static_cast<Eigen::Index>(k), a);
      const auto g = narx::rollout_backward(net_, ro, dl);
      dL_dU->resize(U.rows(), robot::kArmJoints);
      for (std::size_t k = 0; k < g.size(); ++k)
        for (int j = 0; j < robot::kArmJoints; ++j)
          (*dL_dU)(static_cast<Eigen::Index>(k), j) = g[k][static_cast<std::size_t>(j)];
    }
    if (Y) *Y = y;
    return value;
  }

 private:
  static std::vector<narx::Vec7> to_rows(const RowMatrix& U) {
    if (U.cols() != 7) throw std::invalid_argument("planner: commands must have 7 columns");
    std::vector<narx::Vec7> rows(static_cast<std::size_t>(U.rows()));
    for (Eigen::Index k = 0; k < U.rows(); ++k)
      for (int j = 0; j < robot::kArmJoints; ++j)
        rows[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] = U(k, j);
    return rows;
  }
  static RowMatrix from_rows(const std::vector<narx::Vec3>& palm) {
    RowMatrix y(static_cast<Eigen::Index>(palm.size()), 3);
    for (std::size_t k = 0; k < palm.size(); ++k)
      for (int a = 0; a < 3; ++a) y(static_cast<Eigen::Index>(k), a) = palm[k][static_cast<std::size_t>(a)];
    return y;
  }

  narx::NarxNet net_;
  Vec3 y0_;
};

class LstmForward final : public ForwardModel {
 public:
  explicit LstmForward(const model::Model& m) : rollout_(m) {
    fingerprint_ = model::fingerprint(m);
    input_norm_ = m.input_norm;
  }
  model::Kind kind() const override { return model::Kind::lstm; }
  RowMatrix predict(const RowMatrix& U) override { return rollout_.forward(U); }
  double loss_and_gradient(const RowMatrix& U, const TrajectoryLoss& loss, RowMatrix* dL_dU,
                           RowMatrix* Y) override {
    lstm::RowMatrix du;
    lstm::RowMatrix y;
    const double value = rollout_.loss_and_gradient(
        U, [&](const lstm::RowMatrix& yy, lstm::RowMatrix& dy) { return loss(yy, dy); },
        dL_dU ? &du : nullptr, &y);
    if (dL_dU) *dL_dU = du;
    if (Y) *Y = y;
    return value;
  }

 private:
  lstm::Rollout rollout_;
};

}  // namespace

std::unique_ptr<ForwardModel> ForwardModel::create(const model::Model& m, const Vec3& setup_palm) {
  model::ModelError e;
  if (!model::check(m, e))
    throw std::invalid_argument("model: " + std::string(e.field) + " " + std::string(e.reason));
  if (m.kind == model::Kind::narx) return std::make_unique<NarxForward>(m, setup_palm);
  if (m.kind == model::Kind::lstm) return std::make_unique<LstmForward>(m);
  throw std::invalid_argument("model: kind is neither narx nor lstm");
}

}  // namespace lancio::planner
