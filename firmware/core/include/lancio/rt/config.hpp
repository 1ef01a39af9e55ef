#pragma once
// lancio-rt's configuration (the app fills it from TOML and flags; tests build it directly). Plain values, set
// once at configure time, never changed by the loop.
#include <array>
#include <cstdint>
#include <limits>

#include "lancio/common/plan.hpp"
#include "lancio/common/protocol.hpp"

namespace lancio::rt {

inline constexpr int kHandJoints = 9;  // joints 7..15: hand_finger + the 8 hand joints

struct RtConfig {
  std::uint32_t dt_us = 10000;  // the control tick (= plan and model step)

  // Postures (deg) and the palm at the setup posture (m, world frame; the in-loop model starts there).
  std::array<double, 7> setup_deg = {-30, 30, 20, 50, 0, 0, 0};
  std::array<double, 3> setup_palm = {0.1141, 0.5582, 0.2639};
  std::array<double, kHandJoints> hand_open_deg = {20, 10, 10, 10, 10, 10, 10, 10, 10};
  double hand_open_speed_deg_s = 100;
  // The grasp the next plan starts with after a hand-open (icub-facts.md "Hand": hand_sequences.ini's close).
  std::array<double, kHandJoints> hand_closed_deg = {0, 90, 50, 50, 50, 60, 50, 70, 150};
  double hand_close_speed_deg_s = 100;

  // Joint soft limits (deg): the supervisor's and the boards' SET_MIN/MAX_POSITION. Defaults: 2 deg inside the
  // iCub left arm's stops (-95.5/8, 9/160, -32/80, 15/106, -60/60, -80/25, -20/25).
  std::array<double, 7> soft_min_deg = {-93.5, 11, -30, 17, -58, -78, -18};
  std::array<double, 7> soft_max_deg = {6, 158, 78, 104, 58, 23, 23};
  // Command limits: |deg/s| of velocity joints (also the boards' SET_MAX_VELOCITY), |Nm| of torque joints.
  std::array<double, 7> max_velocity_deg_s = {100, 100, 100, 100, 100, 100, 100};
  std::array<double, 7> max_torque_nm = {8, 8, 8, 8, 2, 2, 2};
  double acceleration_deg_s2 = 5000;  // VELOCITY_MOVE acceleration field
  std::int16_t velocity_timeout_ms = 100;  // SET_VEL_TIMEOUT: the boards' own second line of defence
  std::uint32_t bcast_mask = can::bcast_bit(can::PeriodicType::position) | can::bcast_bit(can::PeriodicType::status) |
                             can::bcast_bit(can::PeriodicType::velocity) | can::bcast_bit(can::PeriodicType::torque);

  // Cartesian safety zone (m, world frame, Y up). DESIGN.md: Y in [0.47, 0.80]; X and Z unbounded by default.
  double zone_y_min = 0.47, zone_y_max = 0.80;
  double zone_x_min = -std::numeric_limits<double>::infinity(), zone_x_max = std::numeric_limits<double>::infinity();
  double zone_z_min = -std::numeric_limits<double>::infinity(), zone_z_max = std::numeric_limits<double>::infinity();

  // Supervision.
  int silence_ticks = 3;              // no POSITION frame from a board for this many ticks: board_silent
  double model_deviation_m = 0.05;    // |measured - predicted palm| beyond this: model_deviation (<= 0: off)
  bool require_tracker = true;        // a plan needs PALM frames: tracker_silent after tracker_silence_ticks
  int tracker_silence_ticks = 10;
  bool fault_on_error_warning = false;  // CAN error-warning state counts as a fault (error-passive always does)
  int tx_fail_ticks = 3;              // consecutive ticks whose frames could not all be queued: can_error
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
  bool check_board_types = true;      // boards 1-2 BLL, 3-8 4DC
  // Before discovery, listen this long for frames of another bus master (host commands, TICKs, board-info
  // requests): if any, lancio-rt refuses to start (0: do not listen).
  int foreign_master_listen_ms = 200;
  // A joint whose board reports another mode than the one commanded for this many ticks is sent its mode
  // again (the SET_CONTROL_MODE was lost); so is a setup POSITION_MOVE to a joint that has not moved for as
  // long.
  int resend_after_ticks = 30;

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
