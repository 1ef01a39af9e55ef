// lancio-sim physics: an ODE model of the iCub left arm (7 DOF, left_v2 DH chain, torso fixed at 0),
// a kinematic hand (joints 7..15) and a ball. World frame of the thesis: X lateral, Y up, Z forward;
// the floor (landing plane) is Y = 0. See hil/arm/README.md for the placement and the setup posture.
//
// Not real-time safe to construct (allocates the ODE world); step() and the accessors do not allocate.
// Single-threaded and deterministic: the same calls give bit-identical results.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>

#include <Eigen/Core>

#include "lancio/common/robot.hpp"

namespace lancio::sim {

enum class BallState : std::uint8_t { held = 0, flying = 1, landed = 2 };

struct ArmParams {  // physical variations; defaults are the nominal arm
  // Nominal friction: plausible harmonic-drive figures (no identified iCub values are public), see README.
  robot::PerArmJoint<double> viscous_friction{0.1,  0.1,  0.08, 0.08,
                                              0.02, 0.02, 0.02};  // Nm s/rad per arm joint
  robot::PerArmJoint<double> coulomb_friction{0.05, 0.05, 0.03, 0.03, 0.01, 0.01, 0.01};  // Nm
  double mass_scale = 1.0;  // multiplies every link mass
  // The posture reset() puts the arm in (deg): lancio-rt's setup posture (lancio-sim --config), by default
  // the arm description's. The world placement is calibrated on the description's, whatever this is.
  robot::PerArmJoint<double> start_deg = robot::kSetupDeg;
  robot::PerArmJoint<double> initial_offset_rad{};  // added to start_deg by reset()
  // Addition: reflected rotor + gearbox inertia (armature) per joint, kg m^2, added to the moving link's
  // inertia about its joint axis. Harmonic-drive joints (100:1) reflect a large share of their inertia.
  robot::PerArmJoint<double> armature{0.02, 0.02, 0.01, 0.01, 0.002, 0.002, 0.002};
};

class ArmWorld {
 public:
  // Hand joints 7..15 (kinematic, position-controlled).
  static constexpr int kHandFirst = robot::kHandFirstJoint, kHandLast = kHandFirst + robot::kHandJoints - 1;
  static constexpr int kJoints = kHandLast + 1;  // arm + hand
  static constexpr double kStep = 0.001;         // s, one ODE step
  static constexpr double kBallMass = 0.057;     // kg
  static constexpr double kBallRadius = 0.033;   // m

  explicit ArmWorld(const ArmParams& params = {});
  ~ArmWorld();
  ArmWorld(const ArmWorld&) = delete;
  ArmWorld& operator=(const ArmWorld&) = delete;

  void reset();  // setup posture (+ offsets), zero velocity, zero torques, hand closed on the ball, ball
                 // held, time 0
  double position(
      int joint) const;  // rad, joints 0..15, robot joint convention (0 and sign of the iCub joint = DH q)
  double velocity(int joint) const;  // rad/s, joints 0..15
  void set_torque(int joint,
                  double nm);  // arm joints 0..6; held until changed (motor torque, before friction)
  void set_hand_position(
      int joint, double rad);    // joints 7..15; kinematic target reached at once (the boards do the profile)
  void release_ball();           // frees the ball: from now on ballistic with the palm's velocity
  void grip_ball();              // puts the ball back in the palm, held (the operator hands it back)
  void step();                   // advance kStep
  double time() const;           // s since reset
  Eigen::Vector3d palm() const;  // palm centre, world frame (Y up), from the simulated bodies
  BallState ball_state() const;
  Eigen::Vector3d ball_position() const;
  std::optional<Eigen::Vector3d> landing_point() const;  // where the ball first touched the floor (Y = 0)
  static double lower_limit(int joint);  // rad, real-arm limits for 0..6, hand limits for 7..15
  static double upper_limit(int joint);
  static robot::PerArmJoint<double> setup_posture();  // rad

  // Additions.
  Eigen::Vector3d palm_velocity() const;  // m/s, world frame, of the palm centre (from the bodies)
  Eigen::Vector3d ball_velocity() const;  // m/s, world frame (the palm's while held, zero once landed)
  double torque(int joint) const;         // the commanded motor torque of an arm joint
  const ArmParams& params() const;
  // Test/tool helper: puts the arm at q (clamped to the limits) with zero velocity, ball held; time
  // unchanged.
  void set_arm_state(const robot::PerArmJoint<double>& q);

  // A moment to come back to exactly (the simulator's time 0, for its SIM_RESET): the last set_arm_state
  // posture, the torques, the hand and the time. restart() puts all of it back and the arm at that posture at
  // rest with the ball held, as set_arm_state did then: the steps that follow are bit-identical to those
  // that followed it.
  struct RestartPoint {
    robot::PerArmJoint<double> q{}, torque{};
    robot::PerHandJoint<double> hand{}, hand_prev{}, hand_vel{};
    long steps = 0;
  };
  RestartPoint restart_point() const;
  void restart(const RestartPoint& point);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Forward kinematics of the left_v2 DH chain (torso at 0) with the documented world placement:
// palm centre in the world frame for arm joint angles q (rad). Pure, allocation-free.
Eigen::Vector3d palm_forward_kinematics(const robot::PerArmJoint<double>& q);

// World placement of the iCub root frame: p_world = kRootRotation * p_root + root_translation().
Eigen::Matrix3d root_rotation();
Eigen::Vector3d root_translation();

}  // namespace lancio::sim
