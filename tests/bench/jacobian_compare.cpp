// How good is a learned model's input Jacobian for online error compensation? Compares, along recorded
// babbling trials, the Jacobian lancio-rt's Compensator uses (model::Predictor::jacobian: the palm's response
// jacobian_steps ahead to each joint's command raised over the trial's next commands, per degree of commanded
// motion, from the in-loop model driven closed loop since the trial's start, as in a plan) with the arm's own
// forward-kinematics Jacobian at the measured joints (lancio-sim's left_v2 DH chain, hil/arm; exact for the
// `ideal` profile, whose TRUTH is that chain).
//
// For each sample it reports the relative error |J_model - J_fk| / |J_fk| (Frobenius), the angle between the
// palm motions the two predict for the damped least-squares correction of a unit error, and the eigenvalues
// of M = J_fk J_model^# (J^# = J^T (J J^T + damping^2 I)^-1): the error dynamics of the correction are e' =
// -gain M e, so it converges where every eigenvalue has a positive real part, and at the gain's rate where
// they are near 1. Run by hand; the figures go to docs/performance.md with the command.
//
//   jacobian_compare MODEL.lncm DATASET.lncd [--steps 10] [--every 50] [--damping-mm 1] [--trials N]
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "lancio/common/inference.hpp"
#include "lancio/common/model.hpp"
#include "lancio/host/dataset.hpp"
#include "lancio/host/planio.hpp"
#include "lancio/sim/arm_world.hpp"

namespace {

using namespace lancio;
using Mat37 = Eigen::Matrix<double, 3, robot::kArmJoints>;

// d palm / d q (m per deg) of the DH chain at q (deg), central differences of 1e-3 deg.
Mat37 fk_jacobian(const robot::PerArmJoint<double>& q_deg) {
  Mat37 j;
  const double h = 1e-3;
  for (int c = 0; c < robot::kArmJoints; ++c) {
    robot::PerArmJoint<double> lo, hi;
    for (int k = 0; k < robot::kArmJoints; ++k) lo[k] = hi[k] = q_deg[k] * M_PI / 180.0;
    lo[c] -= h * M_PI / 180.0;
    hi[c] += h * M_PI / 180.0;
    j.col(c) = (sim::palm_forward_kinematics(hi) - sim::palm_forward_kinematics(lo)) / (2 * h);
  }
  return j;
}

Eigen::Matrix<double, robot::kArmJoints, 3> dls(const Mat37& j, double damping) {
  return j.transpose() * (j * j.transpose() + damping * damping * Eigen::Matrix3d::Identity()).inverse();
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(
        stderr, "usage: %s MODEL.lncm DATASET.lncd [--steps 10] [--every 50] [--damping-mm 1] [--trials N]\n",
        argv[0]);
    return 2;
  }
  int steps = 10, every = 50, max_trials = 1 << 30;
  double damping = 0.001;
  for (int i = 3; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--steps"))
      steps = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--every"))
      every = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--damping-mm"))
      damping = std::atof(argv[i + 1]) * 1e-3;
    else if (!std::strcmp(argv[i], "--trials"))
      max_trials = std::atoi(argv[i + 1]);
    else {
      std::fprintf(stderr, "unknown option %s\n", argv[i]);
      return 2;
    }
  }
  auto m = std::make_unique<model::Model>();
  model::ModelError me;
  const auto bytes = host::read_file(argv[1]);
  if (!model::parse(bytes, *m, me)) {
    std::fprintf(stderr, "%s: %.*s: %.*s\n", argv[1], static_cast<int>(me.field.size()), me.field.data(),
                 static_cast<int>(me.reason.size()), me.reason.data());
    return 1;
  }
  model::Predictor pred;
  if (!pred.configure(*m).ok()) return 1;
  const dataset::DatasetReader data(argv[2]);
  const double dt = m->dt_us * 1e-6;
  std::array<bool, model::kInputs> all;
  all.fill(true);

  std::vector<double> rel, angle_deg, eig_min_re, eig_max_abs, gain_ratio, fk_eig_min;
  int trials = 0, converging = 0;
  for (const auto& t : data.trials()) {
    if (trials++ >= max_trials) break;
    const int n = static_cast<int>(t.steps.size());
    pred.reset(robot::kSetupPalm, model::Command{});
    std::vector<model::Command> u(static_cast<std::size_t>(n));
    for (int k = 0; k < n; ++k) u[static_cast<std::size_t>(k)] = t.steps[static_cast<std::size_t>(k)].command;
    for (int k = 0; k + steps < n; ++k) {
      if (k > 0 && k % every == 0) {
        model::PalmJacobian jm_a;
        if (!pred.jacobian(std::span<const model::Command>(u.data() + k, static_cast<std::size_t>(steps)),
                           all, 1.0, dt, jm_a))
          continue;
        Mat37 jm;
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < robot::kArmJoints; ++c) jm(r, c) = jm_a[r][c];
        const Mat37 jf = fk_jacobian(t.steps[static_cast<std::size_t>(k)].joints);
        rel.push_back((jm - jf).norm() / jf.norm());
        const Eigen::Matrix3d mm = jf * dls(jm, damping);
        const Eigen::Matrix3d mf = jf * dls(jf, damping);  // what the arm's own Jacobian would give
        const Eigen::Vector3cd ev = mm.eigenvalues();
        double lo = 1e9, hi = 0;
        for (int i = 0; i < 3; ++i) lo = std::min(lo, ev[i].real()), hi = std::max(hi, std::abs(ev[i]));
        eig_min_re.push_back(lo);
        fk_eig_min.push_back(mf.eigenvalues().real().minCoeff());
        eig_max_abs.push_back(hi);
        if (lo > 0) ++converging;
        // For unit errors along x, y, z: the angle between the palm motion the model's correction gives and
        // the error, and its size against the FK correction's.
        for (int a = 0; a < 3; ++a) {
          const Eigen::Vector3d got = mm.col(a), ideal = mf.col(a);
          angle_deg.push_back(
              std::acos(std::clamp(got.normalized().dot(Eigen::Vector3d::Unit(a)), -1.0, 1.0)) * 180 / M_PI);
          gain_ratio.push_back(got.dot(Eigen::Vector3d::Unit(a)) / ideal.dot(Eigen::Vector3d::Unit(a)));
        }
      }
      (void)pred.step(u[static_cast<std::size_t>(k)]);
    }
  }
  const std::size_t samples = rel.size();
  std::printf(
      "model %s, %zu samples from %d trials (every %d steps, Jacobian over %d steps, damping %.2f mm/deg)\n",
      argv[1], samples, std::min(trials, static_cast<int>(data.trials().size())), every, steps,
      damping * 1e3);
  std::printf("relative error |Jm - Jfk| / |Jfk|: median %.3f, p90 %.3f, max %.3f\n", quantile(rel, 0.5),
              quantile(rel, 0.9), quantile(rel, 1.0));
  std::printf(
      "angle between the corrected palm motion and a unit error (deg): median %.1f, p90 %.1f, max %.1f\n",
      quantile(angle_deg, 0.5), quantile(angle_deg, 0.9), quantile(angle_deg, 1.0));
  std::printf(
      "its size along the error, relative to the FK Jacobian's correction: median %.2f, p10 %.2f, p90 %.2f\n",
      quantile(gain_ratio, 0.5), quantile(gain_ratio, 0.1), quantile(gain_ratio, 0.9));
  std::printf(
      "eig(Jfk Jm#): min real part median %.2f, p10 %.2f, min %.2f; max |eig| median %.2f, max %.2f\n",
      quantile(eig_min_re, 0.5), quantile(eig_min_re, 0.1), quantile(eig_min_re, 0.0),
      quantile(eig_max_abs, 0.5), quantile(eig_max_abs, 1.0));
  std::printf("converging (every eigenvalue with a positive real part): %d of %zu\n", converging, samples);
  std::printf("for comparison, eig(Jfk Jfk#) (the damping alone): min median %.2f, p10 %.2f, min %.2f\n",
              quantile(fk_eig_min, 0.5), quantile(fk_eig_min, 0.1), quantile(fk_eig_min, 0.0));
  return 0;
}
