#pragma once
// lancio-rt's configuration: the controller's part of its TOML file, which common/config loads and validates
// for lancio-rt and for the host (tests build it directly). Plain values, set once at configure time, never
// changed by the loop. Defaults: the arm's description (lancio/common/robot.hpp).
#include <array>
#include <cstdint>

#include "lancio/common/plan.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::rt {

inline constexpr int kMaxJacobianSteps =
    50;  // [compensation] jacobian_steps at most (bounds the tick's cost)

// Online error compensation ([compensation], firmware/README.md "Error compensation"): while a plan that may
// be corrected runs with its model in the loop, each tick lancio-rt adds to the velocity commands a damped
// least-squares resolved-rate correction of the palm error (the plan's predicted palm - the tracker's),
// through the model's input Jacobian. Defaults measured on lancio-sim (docs/performance.md, "Error
// compensation").
struct CompensationConfig {
  bool enabled = true;  // false: no plan is corrected, whatever it says
  // The share of the palm error corrected per second (1/s): the error decays as exp(-gain t) where the
  // model's Jacobian is right.
  double gain_per_s = 20;
  // The largest correction per arm joint (deg/s); the corrected command also stays within max_velocity_deg_s.
  robot::PerArmJoint<double> max_correction_deg_s = {40, 40, 40, 40, 40, 40, 40};
  // Palm errors up to this are not corrected, larger ones by what exceeds it (m; the file says mm).
  double deadband_m = 0.0005;
  // A reach's reference ends at its target: the plan's predicted palm is moved toward the target by a
  // minimum-jerk share of the predicted shortfall (target - predicted final palm), all of it by the end, but
  // by at most this (m; the file says mm; 0: the predicted palm alone).
  double target_shift_max_m = 0.05;
  // The damping of the least squares (m of palm per deg; the file says mm/deg): directions in which the
  // model's palm moves much less than this per degree get little correction, so a near-singular Jacobian
  // cannot ask for large joint speeds.
  double damping_m_per_deg = 0.0005;
  // The Jacobian is the palm's response jacobian_steps ahead to a command change held that long (the boards'
  // velocity ramp and the joints' lag are inside it), per degree of commanded joint motion. Bounds the tick's
  // cost: (1 + velocity joints) x jacobian_steps model steps.
  int jacobian_steps = 20;
  // No correction moves a joint further toward a soft limit it is nearer than this (deg): the other joints
  // take the correction. The plan's own commands are the plan's (the supervisor faults at the limit).
  double joint_margin_deg = 3;
};

struct RtConfig {
  std::uint32_t dt_us = 10000;  // the control tick (= plan and model step)

  // Postures (deg) and the palm at the setup posture (m, world frame; the in-loop model starts there).
  robot::PerArmJoint<double> setup_deg = robot::kSetupDeg;
  std::array<double, 3> setup_palm = robot::kSetupPalm;
  robot::PerHandJoint<double> hand_open_deg = robot::kHandOpenDeg;
  double hand_open_speed_deg_s = robot::kHandOpenSpeedDegS;
  // The grasp the next plan starts with after a hand-open (the setup move closes the hand again).
  robot::PerHandJoint<double> hand_closed_deg = robot::kHandClosedDeg;
  double hand_close_speed_deg_s = robot::kHandOpenSpeedDegS;
  // The hand's release delay as a distribution ([hand] release_delay_*): not used by the loop (the plan's
  // release step and lead say when to open); the throw planner weighs a throw's landing over it.
  double release_delay_mean_s = robot::kReleaseDelayMeanS, release_delay_sd_s = robot::kReleaseDelaySdS;
  double release_delay_min_s = robot::kReleaseDelayMinS, release_delay_max_s = robot::kReleaseDelayMaxS;

  // Joint soft limits (deg): the supervisor's and the boards' SET_MIN/MAX_POSITION.
  robot::PerArmJoint<double> soft_min_deg = robot::kSoftMinDeg;
  robot::PerArmJoint<double> soft_max_deg = robot::kSoftMaxDeg;
  // Command limits: |deg/s| of velocity joints (also the boards' SET_MAX_VELOCITY), |Nm| of torque joints.
  robot::PerArmJoint<double> max_velocity_deg_s = robot::kMaxVelocityDegS;
  robot::PerArmJoint<double> max_torque_nm = robot::kTorqueMaxNm;
  double acceleration_deg_s2 = robot::kAccelerationDegS2;  // VELOCITY_MOVE acceleration field
  std::int16_t velocity_timeout_ms =
      robot::kVelocityTimeoutMs;  // SET_VEL_TIMEOUT: the boards' own second line
  std::uint32_t bcast_mask =
      can::bcast_bit(can::PeriodicType::position) | can::bcast_bit(can::PeriodicType::status) |
      can::bcast_bit(can::PeriodicType::velocity) | can::bcast_bit(can::PeriodicType::torque);

  // Cartesian safety zone (m, world frame, Y up): by default Y in [0.47, 0.80], X and Z unbounded.
  double zone_y_min = robot::kZone.y_min, zone_y_max = robot::kZone.y_max;
  double zone_x_min = robot::kZone.x_min, zone_x_max = robot::kZone.x_max;
  double zone_z_min = robot::kZone.z_min, zone_z_max = robot::kZone.z_max;

  // Supervision.
  int silence_ticks = 3;            // no POSITION frame from a board for this many ticks: board_silent
  double model_deviation_m = 0.05;  // |measured - predicted palm| beyond this: model_deviation (<= 0: off)
  bool require_tracker = true;      // a plan needs PALM frames: tracker_silent after tracker_silence_ticks
  int tracker_silence_ticks = 10;
  bool fault_on_error_warning =
      false;              // CAN error-warning state counts as a fault (error-passive always does)
  int tx_fail_ticks = 3;  // consecutive ticks whose frames could not all be queued: can_error
  // Plausibility of readings (a bit flip must not read as a joint at 92190 deg). An arm joint reading is
  // implausible when it lies further from the joint's last plausible reading than reading_speed_factor x its
  // max_velocity_deg_s x the time between them, plus reading_slack_deg; a PALM reading likewise with
  // palm_max_speed_m_s and palm_slack_m; a STATUS frame when the board's next STATUS contradicts it. An
  // implausible reading is counted and dropped; implausible_readings of them in a row (per joint, the palm,
  // per board) latch implausible_reading.
  double reading_speed_factor = 2.0;
  double reading_slack_deg = 0.5;
  double palm_max_speed_m_s = 5.0;
  double palm_slack_m = 0.002;
  int implausible_readings = 3;

  // Lifecycle.
  double setup_speed_deg_s = 20;      // POSITION_MOVE speed of the slowest joint to the setup posture
  double settle_tolerance_deg = 0.5;  // every arm joint this close to the setup posture ...
  int settle_ticks = 10;              // ... for this many consecutive ticks: settled
  double setup_timeout_s = 20;        // not settled by then: setup_timeout
  double configure_timeout_s = 1.0;   // every board streaming POSITION and STATUS in position mode by then
  int discovery_timeout_ms = 200;     // per board-info request
  int discovery_tries = 3;
  bool check_board_types = true;  // boards 1-2 BLL, 3-8 4DC
  // Before discovery, listen this long for frames of another bus master (host commands, TICKs, board-info
  // requests): if any, lancio-rt refuses to start (0: do not listen).
  int foreign_master_listen_ms = 200;
  // A joint whose board reports another mode than the one commanded for this many ticks is sent its mode
  // again (the SET_CONTROL_MODE was lost); so is a setup POSITION_MOVE to a joint that has not moved for as
  // long.
  int resend_after_ticks = 30;

  // HIL only (lockstep with lancio-sim; RtConfigFile bus.sim_reset): every plan start first sends SIM_RESET
  // (variant = the plan's fingerprint, folded to 32 bits), so the simulator puts the arm back at its start
  // state, and the setup move is made from the setup posture: a plan's run then depends on the plan alone,
  // not on what ran before.
  bool sim_reset = false;

  CompensationConfig compensation;

  int steps_for(double seconds) const { return static_cast<int>(seconds * 1e6 / dt_us + 0.5); }

  plan::PlanLimits plan_limits() const {
    plan::PlanLimits l;
    l.max_velocity_deg_s = max_velocity_deg_s;
    l.max_torque_nm = max_torque_nm;
    l.safety_y_min = zone_y_min;
    l.safety_y_max = zone_y_max;
    l.dt_us = dt_us;
    return l;
  }
};

}  // namespace lancio::rt
