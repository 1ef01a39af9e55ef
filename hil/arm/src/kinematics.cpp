#include "kinematics.hpp"

#include <cmath>

#include "lancio/sim/arm_world.hpp"

namespace lancio::sim {
namespace detail {

// rotZ(q + offset) * transZ(d) * transX(a) * rotX(alpha), written out.
Eigen::Isometry3d dh_transform(const DhLink& l, double q) {
  const double th = q + l.offset;
  const double ct = std::cos(th), st = std::sin(th);
  const double ca = std::cos(l.alpha), sa = std::sin(l.alpha);
  Eigen::Matrix4d m;
  m << ct, -st * ca, st * sa, l.a * ct,  //
      st, ct * ca, -ct * sa, l.a * st,   //
      0.0, sa, ca, l.d,                  //
      0.0, 0.0, 0.0, 1.0;
  Eigen::Isometry3d t;
  t.matrix() = m;
  return t;
}

Eigen::Isometry3d h0() {
  Eigen::Matrix4d m;
  m << 0, -1, 0, 0,  //
      0, 0, -1, 0,   //
      1, 0, 0, 0,    //
      0, 0, 0, 1;
  Eigen::Isometry3d t;
  t.matrix() = m;
  return t;
}

Eigen::Vector3d palm_in_root(const robot::PerArmJoint<double>& q) {
  Eigen::Isometry3d t = h0();
  for (std::size_t j = 0; j < kDh.size(); ++j) t = t * dh_transform(kDh[j], j < 3 ? 0.0 : q[j - 3]);
  return t.translation();
}

Eigen::Isometry3d root_placement() {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = root_rotation();
  t.translation() = root_translation();
  return t;
}

void dh_frames(const robot::PerArmJoint<double>& q, Frames& frames) {
  Eigen::Isometry3d t = root_placement() * h0();
  for (std::size_t j = 0; j < kDh.size(); ++j) {
    t = t * dh_transform(kDh[j], j < 3 ? 0.0 : q[j - 3]);
    frames[j] = t;
  }
}

}  // namespace detail

// iCub root frame: x backward, y to the robot's right, z up. Thesis world: X lateral (to the robot's left, so
// the left arm is at +X), Y up, Z forward. X = -y_root, Y = z_root, Z = -x_root (a proper rotation, det +1).
Eigen::Matrix3d root_rotation() {
  Eigen::Matrix3d r;
  r << 0, -1, 0,  //
      0, 0, 1,    //
      -1, 0, 0;
  return r;
}

// Chosen so that palm_forward_kinematics(setup_posture()) = SETUP = robot::kSetupPalm (see README):
// t = SETUP - R * p_root(setup), about (-0.0338, 0.5420, -0.0417) m. Computed once (thread-safe static).
Eigen::Vector3d root_translation() {
  static const Eigen::Vector3d t = [] {
    const Eigen::Vector3d setup(robot::kSetupPalm[0], robot::kSetupPalm[1], robot::kSetupPalm[2]);
    return Eigen::Vector3d(setup - root_rotation() * detail::palm_in_root(ArmWorld::setup_posture()));
  }();
  return t;
}

Eigen::Vector3d palm_forward_kinematics(const robot::PerArmJoint<double>& q) {
  return root_rotation() * detail::palm_in_root(q) + root_translation();
}

}  // namespace lancio::sim
