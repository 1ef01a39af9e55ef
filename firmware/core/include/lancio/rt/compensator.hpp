#pragma once
// Compensator: online error compensation of a running plan (firmware/README.md "Error compensation"). Each
// tick of a plan that may be corrected, with its model in the loop, the palm error e = reference - measured
// (the plan's predicted palm for the palm the tracker measured: predicted_palm[k - 1] at step k, the setup
// palm at step 0) becomes a damped least-squares resolved-rate correction of the velocity commands:
//
//   e' = e (1 - deadband / |e|) if |e| > deadband, else 0 (and nothing is computed)
//   J  = the model's input Jacobian (model::Predictor::jacobian: palm m per deg of commanded joint motion,
//   held
//        over jacobian_steps of the plan's upcoming commands), velocity joints only
//   dq = gain J^T (J J^T + damping^2 I)^-1 e'   (deg/s)
//
// then scaled as a whole so that no joint's correction exceeds max_correction_deg_s (the direction is kept),
// and per joint so that the corrected command stays within max_velocity_deg_s. Torque joints are never
// corrected. The supervisor checks the corrected commands as it checks any (command limits, and the palm, the
// joints and the model's prediction as they follow). Every per-tick function is real-time safe.
#include <array>
#include <cstdint>

#include "lancio/common/inference.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/common/rt_config.hpp"

namespace lancio::rt {

// What the compensator did in one tick.
struct CorrectionStep {
  bool active = false;  // the plan is being corrected (this tick was considered)
  bool applied =
      false;  // a correction went out (the error exceeded the deadband and the Jacobian was usable)
  bool limited = false;                      // max_correction_deg_s or a command limit cut it
  std::array<double, 3> error_m{};           // reference - measured palm (m), when active
  robot::PerArmJoint<double> delta_deg_s{};  // added to the plan's commands (0 for torque joints)
};

class Compensator {
 public:
  // The command change the Jacobian is probed with (deg/s, on every upcoming step).
  static constexpr double kProbeDegS = 1.0;

  // Configure time.
  void configure(const RtConfig& config) { config_ = config; }

  // Real-time safe. Adds this tick's correction to `commands` (plan step `step`'s, in the plan's joint modes)
  // from the palm error reference - measured, through `predictor` (bound to the plan's model, at its state
  // before this step). Does nothing but report the error when |error| <= deadband; reports not applied (and
  // leaves the commands) when the Jacobian is not finite.
  CorrectionStep correct(const plan::Plan& plan, int step, const model::Predictor& predictor,
                         const std::array<double, 3>& reference, const std::array<double, 3>& measured,
                         robot::PerArmJoint<double>& commands) const;

  // Real-time safe. The damped least-squares correction for a palm error through a Jacobian (m per deg),
  // before the limits: gain J^T (J J^T + damping^2 I)^-1 error. Exposed for tests.
  robot::PerArmJoint<double> resolved_rate(const model::PalmJacobian& jacobian,
                                           const std::array<double, 3>& error) const;

 private:
  RtConfig config_{};
};

}  // namespace lancio::rt
