#pragma once
// Plain dynamic-size reference implementations of the NARX and LSTM of model.hpp, for tests and benchmarks:
// MatrixXd/VectorXd, histories in std::vector, the weights read by index from the documented flat layout (not
// through the views the kernels use). Allocates freely; not for the loop.
#include <Eigen/Core>
#include <cmath>
#include <vector>

#include "lancio/common/model.hpp"

namespace lancio::model::reference {

// Reads a row-major rows x cols block at w[at], advancing at.
inline Eigen::MatrixXd read_matrix(const Model& m, std::size_t& at, int rows, int cols) {
  Eigen::MatrixXd a(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) a(r, c) = m.weights[at++];
  return a;
}
inline Eigen::VectorXd read_vector(const Model& m, std::size_t& at, int n) {
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v(i) = m.weights[at++];
  return v;
}

struct Norm {
  Eigen::VectorXd in_offset, in_scale, out_offset, out_scale;
  explicit Norm(const Model& m)
      : in_offset(Eigen::Map<const Eigen::VectorXd>(m.input_norm.offset.data(), 7)),
        in_scale(Eigen::Map<const Eigen::VectorXd>(m.input_norm.scale.data(), 7)),
        out_offset(Eigen::Map<const Eigen::VectorXd>(m.output_norm.offset.data(), 3)),
        out_scale(Eigen::Map<const Eigen::VectorXd>(m.output_norm.scale.data(), 3)) {}
  Eigen::VectorXd in(const Eigen::VectorXd& u) const { return (u - in_offset).cwiseQuotient(in_scale); }
  Eigen::VectorXd out_n(const Eigen::VectorXd& y) const { return (y - out_offset).cwiseQuotient(out_scale); }
  Eigen::VectorXd out(const Eigen::VectorXd& yn) const { return yn.cwiseProduct(out_scale) + out_offset; }
};

class Narx {
 public:
  explicit Narx(const Model& m) : norm_(m), ny_(m.output_delays), nu_(m.input_delays) {
    const int h = m.hidden, r = 3 * ny_ + 7 * nu_;
    std::size_t at = 0;
    w1_ = read_matrix(m, at, h, r);
    b1_ = read_vector(m, at, h);
    w2_ = read_matrix(m, at, 3, h);
    b2_ = read_vector(m, at, 3);
  }
  void reset(const Eigen::VectorXd& y0, const Eigen::VectorXd& u0) {
    ys_.assign(ny_, norm_.out_n(y0));  // back() is y(t)
    us_.assign(nu_, norm_.in(u0));     // back() is u(t-1)
  }
  // Closed loop: y(t+1) from u(t), fed back.
  Eigen::VectorXd step(const Eigen::VectorXd& u) {
    us_.push_back(norm_.in(u));
    us_.erase(us_.begin());
    Eigen::VectorXd r(3 * ny_ + 7 * nu_);
    for (int k = 0; k < ny_; ++k) r.segment(3 * k, 3) = ys_[ys_.size() - 1 - k];
    for (int k = 0; k < nu_; ++k) r.segment(3 * ny_ + 7 * k, 7) = us_[us_.size() - 1 - k];
    Eigen::VectorXd a = w1_ * r + b1_;
    for (int i = 0; i < a.size(); ++i) a(i) = std::tanh(a(i));
    Eigen::VectorXd yn = w2_ * a + b2_;
    ys_.push_back(yn);
    ys_.erase(ys_.begin());
    return norm_.out(yn);
  }
  // Series-parallel: y(t) replaced by the measurement first.
  Eigen::VectorXd step(const Eigen::VectorXd& u, const Eigen::VectorXd& y_now) {
    ys_.back() = norm_.out_n(y_now);
    return step(u);
  }

 private:
  Norm norm_;
  int ny_, nu_;
  Eigen::MatrixXd w1_, w2_;
  Eigen::VectorXd b1_, b2_;
  std::vector<Eigen::VectorXd> ys_, us_;
};

class Lstm {
 public:
  explicit Lstm(const Model& m) : norm_(m), n_(m.hidden) {
    std::size_t at = 0;
    w_ih_ = read_matrix(m, at, 4 * n_, 7);
    w_hh_ = read_matrix(m, at, 4 * n_, n_);
    b_ = read_vector(m, at, 4 * n_);
    w_out_ = read_matrix(m, at, 3, n_);
    b_out_ = read_vector(m, at, 3);
    reset();
  }
  void reset() {
    h_ = Eigen::VectorXd::Zero(n_);
    c_ = Eigen::VectorXd::Zero(n_);
  }
  Eigen::VectorXd step(const Eigen::VectorXd& u) {
    const Eigen::VectorXd z = w_ih_ * norm_.in(u) + w_hh_ * h_ + b_;
    auto sigmoid = [](double x) { return 1.0 / (1.0 + std::exp(-x)); };
    for (int k = 0; k < n_; ++k) {
      const double i = sigmoid(z(k)), f = sigmoid(z(n_ + k)), g = std::tanh(z(2 * n_ + k)),
                   o = sigmoid(z(3 * n_ + k));
      c_(k) = f * c_(k) + i * g;
      h_(k) = o * std::tanh(c_(k));
    }
    return norm_.out(w_out_ * h_ + b_out_);
  }

 private:
  Norm norm_;
  int n_;
  Eigen::MatrixXd w_ih_, w_hh_, w_out_;
  Eigen::VectorXd b_, b_out_, h_, c_;
};

}  // namespace lancio::model::reference
