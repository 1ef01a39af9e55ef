// Internal: the left_v2 DH chain and the world placement, shared by the FK and the ODE model.
#pragma once

#include <array>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "lancio/common/robot.hpp"

namespace lancio::sim::detail {

struct DhLink {
  double a, d, alpha, offset;
};

// Links 0..2: torso (blocked at 0); links 3..9: arm joints 0..6 (icub-facts.md, iKinFwd.cpp iCubArm left_v2).
inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kDeg = kPi / 180.0;
inline constexpr std::array<DhLink, 10> kDh{{
    {0.032, 0.0, kPi / 2, 0.0},
    {0.0, -0.0055, kPi / 2, -kPi / 2},
    {0.0233647, -0.1433, -kPi / 2, 105.0 * kDeg},
    {0.0, 0.10774, -kPi / 2, kPi / 2},
    {0.0, 0.0, kPi / 2, -kPi / 2},
    {0.015, 0.15228, -kPi / 2, 75.0 * kDeg},
    {-0.015, 0.0, kPi / 2, 0.0},
    {0.0, 0.1413, kPi / 2, -kPi / 2},
    {0.0, 0.0, kPi / 2, kPi / 2},
    {0.0625, -0.02598, 0.0, 0.0},
}};

// World pose of every DH frame, frames[j] = placement * H0 * T0 * ... * Tj (j = 0..9); frames[2] is the
// fixed torso frame whose z axis is the shoulder-pitch axis. Allocation-free.
using Frames = std::array<Eigen::Isometry3d, 10>;
void dh_frames(const robot::PerArmJoint<double>& q, Frames& frames);

// One DH link transform rotZ(q + offset) * transZ(d) * transX(a) * rotX(alpha); the base H0.
Eigen::Isometry3d dh_transform(const DhLink& l, double q);
Eigen::Isometry3d h0();
// Palm (frame 9 origin) in the iCub root frame; the world placement (root_rotation, root_translation).
Eigen::Vector3d palm_in_root(const robot::PerArmJoint<double>& q);
Eigen::Isometry3d root_placement();

}  // namespace lancio::sim::detail
