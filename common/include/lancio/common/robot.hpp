#pragma once
// The arm lancio drives, described once: the iCub left arm (7 DOF) and its hand. Every binary takes its
// defaults from here: lancio-rt (what it enforces), the planner, babbling, the experiments and lancio-sim. A
// configuration file (lancio-rt's TOML, common/config) may change the configurable values; the facts without
// a key (hardware limits, release delay) are not configurable. Sources are named beside each value; the facts
// and their paths are collected in ../shared/reference/icub-facts.md.
//
// World frame (the thesis's): X lateral, Y up, Z forward, metres. Joint angles in degrees, the iCub's sign
// and zero. Plain constants: real-time safe to read.
#include <array>
#include <limits>
#include <string_view>

namespace lancio::robot {

// ---- arm joints
// -------------------------------------------------------------------------------------------------
inline constexpr int kArmJoints = 7;  // joints 0..6 on the bus; 7 is hand_finger, 8..15 the rest of the hand
template <typename T>
using PerArmJoint = std::array<T, kArmJoints>;  // one value per arm joint, index = joint number

// icub-main iKin (iKinFwd.cpp, iCubArm type left_v2), the names of the arm's joints.
inline constexpr PerArmJoint<std::string_view> kArmJointNames = {
    "shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_prosup", "wrist_pitch", "wrist_yaw"};

// Hardware limits (the joints' stops): robots-configuration iCubGenova02 left_arm-eb1-j0_3-mc.xml and
// left_arm-eb2-j4_15-mc.xml. lancio-sim puts its ODE stops here; a configuration's soft limits must lie
// inside.
inline constexpr PerArmJoint<double> kHardwareMinDeg = {-95.5, 9, -32, 15, -60, -80, -20};
inline constexpr PerArmJoint<double> kHardwareMaxDeg = {8, 160, 80, 106, 60, 25, 25};

// Soft limits (lancio-rt's supervisor and the boards' SET_MIN/MAX_POSITION): lancio's choice, 2 deg inside
// the stops, so a joint faults before it hits one: (-93.5, 11, -30, 17, -58, -78, -18) .. (6, 158, 78, 104,
// 58, 23, 23).
inline constexpr double kSoftLimitInsetDeg = 2;
namespace detail {
constexpr PerArmJoint<double> shifted(PerArmJoint<double> a, double by) {
  for (double& v : a) v += by;
  return a;
}
}  // namespace detail
inline constexpr PerArmJoint<double> kSoftMinDeg = detail::shifted(kHardwareMinDeg, +kSoftLimitInsetDeg);
inline constexpr PerArmJoint<double> kSoftMaxDeg = detail::shifted(kHardwareMaxDeg, -kSoftLimitInsetDeg);

// Command limit of velocity joints (deg/s; also the boards' SET_MAX_VELOCITY). Shoulder and elbow: 200, the
// iCub maintainers' guidance for the arm ("shouldn't overcome 200 deg/s peak", robotology/community issue
// 194; users saw shoulder pitch plateau near 200 deg/s, and the MC4/BLL velocity loop's PWM limit caps the
// joints at about 170-210 deg/s). Wrists: 100, icub-main CanBusMotionControl's default jntVelMax; no source
// supports more.
inline constexpr PerArmJoint<double> kMaxVelocityDegS = {200, 200, 200, 200, 100, 100, 100};

// No joint can be commanded faster than its motor turns unloaded: back-EMF 0.041 V s/rad at 48 V through the
// 100:1 reduction gives about 670 deg/s (robots-icebox iCubGenova01 motorSpecs/icub_left_arm.xml). A
// configured velocity limit above it is a typo, not a faster arm.
inline constexpr double kNoLoadSpeedDegS = 670;

// Torque: the boards' TorqueMax, the full scale of SET_DESIRED_TORQUE (robots-configuration
// iCubTemplateV1_1_1 conf/icub_left_arm.ini: 8 Nm joints 0-3, 2 Nm joints 4-7). The default command limit of
// torque joints.
inline constexpr PerArmJoint<double> kTorqueMaxNm = {8, 8, 8, 8, 2, 2, 2};

// VELOCITY_MOVE acceleration field: lancio's choice, high enough that a step command reaches 200 deg/s in 40
// ms.
inline constexpr double kAccelerationDegS2 = 5000;
// SET_VEL_TIMEOUT: the boards zero a velocity move not refreshed within it; shipped iCub configs use 100 ms
// (the firmware's built-in default is 2000 ms).
inline constexpr int kVelocityTimeoutMs = 100;

// ---- setup posture, safety zone (the thesis)
// ---------------------------------------------------------------------- Every plan starts at the setup
// posture, where the palm is at SETUP (thesis, section 4.1).
inline constexpr PerArmJoint<double> kSetupDeg = {-30, 30, 20, 50, 0, 0, 0};
inline constexpr std::array<double, 3> kSetupPalm = {0.1141, 0.5582, 0.2639};  // m, world frame

// Cartesian safety zone of the palm (m): Y in [0.47, 0.80] (the thesis's workbench), X and Z unbounded.
struct Zone {
  double x_min = -std::numeric_limits<double>::infinity(), x_max = std::numeric_limits<double>::infinity();
  double y_min = 0.47, y_max = 0.80;
  double z_min = -std::numeric_limits<double>::infinity(), z_max = std::numeric_limits<double>::infinity();

  constexpr bool contains(const std::array<double, 3>& p) const {
    return p[0] >= x_min && p[0] <= x_max && p[1] >= y_min && p[1] <= y_max && p[2] >= z_min && p[2] <= z_max;
  }
};
inline constexpr Zone kZone{};

// ---- hand (joints 7..15)
// ------------------------------------------------------------------------------------------
inline constexpr int kHandFirstJoint = 7;
inline constexpr int kHandJoints = 9;  // hand_finger, thumb_oppose, thumb_proximal, thumb_distal,
                                       // index_proximal, index_distal, middle_proximal, middle_distal, pinky
template <typename T>
using PerHandJoint = std::array<T, kHandJoints>;  // index = joint number - kHandFirstJoint
// Limits (robots-configuration iCubGenova02), deg.
inline constexpr PerHandJoint<double> kHandMinDeg = {0, 10, 0, 0, 0, 0, 0, 0, 0};
inline constexpr PerHandJoint<double> kHandMaxDeg = {60, 90, 90, 180, 90, 180, 90, 180, 270};
// Open and closed postures: icub-main app/actionsRenderingEngine/conf/hand_sequences.ini (open at 80-100
// deg/s).
inline constexpr PerHandJoint<double> kHandOpenDeg = {20, 10, 10, 10, 10, 10, 10, 10, 10};
inline constexpr PerHandJoint<double> kHandClosedDeg = {0, 90, 50, 50, 50, 60, 50, 70, 150};
inline constexpr double kHandOpenSpeedDegS = 100;

// ---- the hand's release delay (the thesis, measured on the iCub) ------------------------------------------
// From the hand-open command to the ball leaving the palm: 0.37 s mean, spread +-0.05 s, at most 0.425 s.
// lancio-rt therefore sends the hand-open command 0.46 s before a plan's release step. As a distribution (the
// throw planner weighs its landing over it): a normal of sd 0.025 s (the +-0.05 s as two sd; lancio-sim's
// icub hand is calibrated on it) cut to [0.32, 0.425] s.
inline constexpr double kReleaseDelayMeanS = 0.37;
inline constexpr double kReleaseDelaySpreadS = 0.05;
inline constexpr double kReleaseDelaySdS = 0.025;
inline constexpr double kReleaseDelayMinS = 0.32;
inline constexpr double kReleaseDelayMaxS = 0.425;
inline constexpr double kHandOpenLeadS = 0.46;

// ---- consistency of the defaults above (a wrong edit fails the build, not a robot)
// ---------------------------------
namespace detail {
constexpr bool defaults_consistent() {
  for (int j = 0; j < kArmJoints; ++j) {
    if (!(kSoftMinDeg[j] < kSoftMaxDeg[j])) return false;
    if (!(kSoftMinDeg[j] <= kSetupDeg[j] && kSetupDeg[j] <= kSoftMaxDeg[j])) return false;
    if (!(kMaxVelocityDegS[j] > 0 && kMaxVelocityDegS[j] <= kNoLoadSpeedDegS)) return false;
  }
  for (int h = 0; h < kHandJoints; ++h)
    if (!(kHandMinDeg[h] <= kHandOpenDeg[h] && kHandOpenDeg[h] <= kHandMaxDeg[h])) return false;
  return kZone.contains(kSetupPalm) &&
         kReleaseDelayMeanS + kReleaseDelaySpreadS <= kReleaseDelayMaxS + 1e-12 &&
         kReleaseDelayMaxS < kHandOpenLeadS;
}
}  // namespace detail
static_assert(detail::defaults_consistent(), "lancio::robot: the defaults contradict each other");

}  // namespace lancio::robot
