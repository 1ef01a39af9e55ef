#pragma once
// Compensator: online error compensation of a running plan (firmware/README.md "Error compensation"). Each
// tick of a plan that may be corrected, with its model in the loop, the palm error e = reference - measured
// (reference(): the plan's predicted palm for the palm the tracker measured, for a reach moved onto its
// target) becomes a damped least-squares resolved-rate correction of the velocity commands:
//
//   e' = e (1 - deadband / |e|) if |e| > deadband, else 0
//   v  = gain e' + (the reference's own motion over this step beyond the plan's prediction) / dt
//   J  = the model's input Jacobian (model::Predictor::jacobian: palm m per deg of commanded joint
//        motion, held over jacobian_steps of the plan's upcoming commands), velocity joints only
//   dq = J^T (J J^T + damping^2 I)^-1 v   (deg/s)
//
// where a joint nearer than joint_margin_deg to a soft limit that dq would push it toward is left out (its
// column dropped, dq solved again), then scaled as a whole so that no joint's correction exceeds
// max_correction_deg_s (the direction is kept), and per joint so that the corrected command stays within
// max_velocity_deg_s. Torque joints are never corrected. The plan's commands already move the palm along its
// prediction; the second term of v moves it along the shift of the reference toward the target, so the
// correction does not lag behind it. The supervisor checks the corrected commands as it checks any (command
// limits, and the palm, the joints and the deviation from the reference as they follow). Every per-tick
// function is real-time safe.
#include <array>
#include <cstdint>

#include "lancio/common/inference.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/common/rt_config.hpp"

namespace lancio::rt {

// What the compensator did in one tick.
struct CorrectionStep {
  bool active = false;                // the plan is being corrected (this tick was considered)
  bool applied = false;               // a correction went out (v was not zero and the Jacobian usable)
  bool limited = false;               // max_correction_deg_s, a command limit or joint_margin_deg cut it
  std::array<double, 3> reference{};  // the palm steered to (m), when active
  std::array<double, 3> error_m{};    // reference - measured palm (m), when active
  robot::PerArmJoint<double> delta_deg_s{};  // added to the plan's commands (0 for torque joints)
};

class Compensator {
 public:
  // The command change the Jacobian is probed with (deg/s, on every upcoming step).
  static constexpr double kProbeDegS = 1.0;

  // Configure time.
  void configure(const RtConfig& config) { config_ = config; }

  // Real-time safe. Adds the correction of plan step `step` to `commands` (its commands, in the plan's joint
  // modes) from the palm the tracker measured at the start of the step, through `predictor` (bound to the
  // plan's model, at its state before this step). Computes nothing when v is zero (the error inside the
  // deadband, the reference not shifting); reports not applied (and leaves the commands) when the Jacobian is
  // not finite.
  // `joints_deg`: the measured arm joints (NaN: unknown); a joint nearer than joint_margin_deg to a soft
  // limit gets no correction toward it (its column of J is dropped and the others take the correction).
  CorrectionStep correct(const plan::Plan& plan, int step, const model::Predictor& predictor,
                         const std::array<double, 3>& measured, const robot::PerArmJoint<double>& joints_deg,
                         robot::PerArmJoint<double>& commands) const;

  // Real-time safe. The palm the correction steers the tracker's reading to at the start of plan step k (0 ..
  // plan.steps; k = steps: after the last step): the plan's predicted palm at the end of step k - 1 (the
  // setup palm for k = 0) plus shift(k).
  std::array<double, 3> reference(const plan::Plan& plan, int k) const;
  // Real-time safe. For a plan without a release (a reach: its target is where the palm must end), s(k /
  // steps) (target - predicted final palm), that shortfall cut to target_shift_max_m; s is the minimum-jerk
  // ramp 10 t^3 - 15 t^4 + 6 t^5 (0 at the start, 1 at the end, no jump in speed). Zero for a throw.
  std::array<double, 3> shift(const plan::Plan& plan, int k) const;

  // Real-time safe. The damped least-squares joint rates for a palm velocity through a Jacobian (m per deg),
  // before the limits: J^T (J J^T + damping^2 I)^-1 v (deg/s for m/s). Exposed for tests.
  robot::PerArmJoint<double> resolved_rate(const model::PalmJacobian& jacobian,
                                           const std::array<double, 3>& palm_velocity) const;

 private:
  RtConfig config_{};
};

}  // namespace lancio::rt
