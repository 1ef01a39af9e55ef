#pragma once
// The boards' view of an ArmWorld with no noise and no calibration error: what in-process tests and tools use
// to drive the physics through the board emulation without a bus (SimCore adds the icub profile's noise).
#include "lancio/sim/arm_world.hpp"
#include "lancio/sim/boards.hpp"

namespace lancio::sim {

class WorldPlant : public Plant {
 public:
  explicit WorldPlant(ArmWorld& w) : w_(w) {}
  double joint_position(int j) const override { return w_.position(j); }
  double joint_velocity(int j) const override { return w_.velocity(j); }
  void apply_torque(int j, double nm) override { w_.set_torque(j, nm); }
  void set_hand_joint(int j, double rad) override { w_.set_hand_position(j, rad); }

 private:
  ArmWorld& w_;
};

}  // namespace lancio::sim
