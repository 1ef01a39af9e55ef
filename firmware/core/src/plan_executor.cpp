#include "lancio/rt/plan_executor.hpp"

#include <cmath>

namespace lancio::rt {

namespace {
can::Axis axis(int j) {
  return {can::board_of_joint(j), can::axis_of_joint(j)};
}
}  // namespace

void PlanExecutor::configure(const RtConfig& config) {
  config_ = config;
  acc_raw_ = can::acceleration_move_raw(config.acceleration_deg_s2 * can::kTicksPerDegree);
  modes_.fill(can::ControlMode::position);
  mode_tick_.fill(0);
  phase_ = Phase::none;
  plan_ = nullptr;
}

void PlanExecutor::configured(std::uint64_t tick) {
  modes_.fill(can::ControlMode::position);
  mode_tick_.fill(tick);
  tick_ = tick;
}

void PlanExecutor::resend(const BoardManager& boards, TxBuffer& tx, std::uint64_t tick) {
  const auto after = static_cast<std::uint64_t>(config_.resend_after_ticks);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const JointState& js = boards.joint(j);
    if (!js.status_known || js.mode == modes_[j] || tick < mode_tick_[j] + after) continue;
    tx.push(can::SetControlMode{axis(j), modes_[j]});
    mode_tick_[j] = tick;
    ++resent_;
  }
  if (phase_ != Phase::setup_move || tick < next_setup_check_) return;
  next_setup_check_ = tick + setup_check_ticks_;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const JointState& js = boards.joint(j);
    const double way = std::fabs(config_.setup_deg[j] - setup_from_deg_[j]);
    if (!js.position_known || way <= config_.settle_tolerance_deg) continue;
    if (std::fabs(js.position_deg - setup_from_deg_[j]) >= 0.05 * way) continue;
    // Not started: the POSITION_MOVE (or the switch to position mode before it) did not arrive.
    if (modes_[j] != can::ControlMode::position || js.mode != can::ControlMode::position) {
      tx.push(can::SetControlMode{axis(j), can::ControlMode::position});
      modes_[j] = can::ControlMode::position;
      mode_tick_[j] = tick;
    }
    tx.push(can::PositionMove{axis(j), can::degrees_to_ticks(config_.setup_deg[j]),
                              can::position_move_speed_raw(setup_speed_[j])});
    setup_from_deg_[j] = js.position_deg;
    ++resent_;
  }
}

int PlanExecutor::hand_open_step_for(const plan::Plan& p) const {
  if (!p.has_release()) return -1;
  const long lead_steps =
      std::lround(static_cast<double>(p.hand_open_lead_us) / static_cast<double>(p.dt_us));
  const long s = p.release_step - lead_steps;
  return s < 0 ? 0 : static_cast<int>(s);
}

void PlanExecutor::start_setup(const plan::Plan* plan, const BoardManager& boards, TxBuffer& tx,
                               std::uint64_t tick, SetupFrom from) {
  plan_ = plan;
  phase_ = Phase::setup_move;
  setup_start_tick_ = tick;
  settle_count_ = 0;
  next_step_ = 0;
  open_step_ = plan ? hand_open_step_for(*plan) : -1;
  const bool reset = from == SetupFrom::reset_start;
  auto from_deg = [&](int j) { return reset ? config_.setup_deg[j] : boards.joint(j).position_deg; };
  double longest = 0;
  for (int j = 0; j < robot::kArmJoints; ++j)
    longest = std::fmax(longest, std::fabs(config_.setup_deg[j] - from_deg(j)));
  const double duration = longest / config_.setup_speed_deg_s;  // s
  tick_ = tick;
  const double duration_ticks = duration * 1e6 / config_.dt_us;
  setup_check_ticks_ =
      static_cast<std::uint64_t>(std::fmax(config_.resend_after_ticks, 0.3 * duration_ticks));
  next_setup_check_ = tick + setup_check_ticks_;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const double dist = std::fabs(config_.setup_deg[j] - from_deg(j));
    const double speed = duration > 0 ? std::fmax(dist / duration, 0.5) : config_.setup_speed_deg_s;
    if (!reset && in_velocity_mode(j, boards)) tx.push(can::VelocityMove{axis(j), 0, acc_raw_});
    tx.push(can::SetControlMode{axis(j), can::ControlMode::position});
    modes_[j] = can::ControlMode::position;
    mode_tick_[j] = tick;
    setup_from_deg_[j] = from_deg(j);
    setup_speed_[j] = speed;
    tx.push(can::PositionMove{axis(j), can::degrees_to_ticks(config_.setup_deg[j]),
                              can::position_move_speed_raw(speed)});
  }
  if (reset) hand_open_sent_ = false;  // the simulator closed the hand on a new ball
  closing_hand_ = hand_open_sent_;
  if (closing_hand_) {
    for (int h = 0; h < robot::kHandJoints; ++h)
      tx.push(can::PositionMove{axis(robot::kHandFirstJoint + h),
                                can::degrees_to_ticks(config_.hand_closed_deg[h]),
                                can::position_move_speed_raw(config_.hand_close_speed_deg_s)});
  }
}

ExecStep PlanExecutor::advance(const BoardManager& boards, std::uint64_t tick) {
  tick_ = tick;
  ExecStep s;
  s.phase = phase_;
  switch (phase_) {
    case Phase::none:
    case Phase::final_hold:
      return s;
    case Phase::setup_move: {
      bool near = true;
      for (int j = 0; j < robot::kArmJoints; ++j) {
        const JointState& js = boards.joint(j);
        near = near && js.position_known &&
               std::fabs(js.position_deg - config_.setup_deg[j]) <= config_.settle_tolerance_deg;
      }
      for (int h = 0; closing_hand_ && h < robot::kHandJoints; ++h) {
        const JointState& js = boards.joint(robot::kHandFirstJoint + h);
        near = near && js.position_known &&
               std::fabs(js.position_deg - config_.hand_closed_deg[h]) <= config_.settle_tolerance_deg;
      }
      settle_count_ = near ? settle_count_ + 1 : 0;
      if (settle_count_ < config_.settle_ticks) {
        if (tick - setup_start_tick_ > static_cast<std::uint64_t>(config_.steps_for(config_.setup_timeout_s)))
          s.timed_out = true;
        return s;
      }
      s.settled = true;
      if (closing_hand_) hand_open_sent_ = closing_hand_ = false;
      if (plan_ == nullptr || plan_->steps == 0) {
        phase_ = Phase::none;
        return s;
      }
      phase_ = Phase::execute;
      s.first = true;
      [[fallthrough]];
    }
    case Phase::execute: {
      if (next_step_ >= plan_->steps) {
        s.phase = Phase::final_hold;
        s.done = true;
        return s;
      }
      s.phase = Phase::execute;
      s.step = next_step_++;
      s.commands = plan_->commands[s.step];
      s.hand_open = s.step == open_step_;
      return s;
    }
  }
  return s;
}

void PlanExecutor::emit(const ExecStep& s, TxBuffer& tx) {
  if (s.step < 0 || plan_ == nullptr) return;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const bool torque = plan_->modes[j] == plan::JointMode::torque;
    const can::ControlMode want = torque ? can::ControlMode::torque : can::ControlMode::velocity;
    if (s.first || modes_[j] != want) {
      tx.push(can::SetControlMode{axis(j), want});
      modes_[j] = want;
      mode_tick_[j] = tick_;
    }
    if (torque)
      tx.push(can::SetDesiredTorque{axis(j), can::torque_raw(j, s.commands[j])});
    else
      tx.push(
          can::VelocityMove{axis(j), can::velocity_move_raw(s.commands[j] * can::kTicksPerDegree), acc_raw_});
  }
  if (s.hand_open) {
    hand_open_sent_ = true;
    for (int h = 0; h < robot::kHandJoints; ++h)
      tx.push(can::PositionMove{axis(robot::kHandFirstJoint + h),
                                can::degrees_to_ticks(config_.hand_open_deg[h]),
                                can::position_move_speed_raw(config_.hand_open_speed_deg_s)});
  }
}

bool PlanExecutor::in_velocity_mode(int j, const BoardManager& boards) const {
  const JointState& js = boards.joint(j);
  if (js.status_known && js.mode == can::ControlMode::velocity) return true;
  if (modes_[j] != can::ControlMode::velocity) return false;
  // Two ticks for the switch to reach the board and its STATUS to come back.
  return !(js.status_known && js.status_tick > mode_tick_[j] + 2);
}

void PlanExecutor::position_hold(int j, const BoardManager& boards, TxBuffer& tx) {
  tx.push(can::SetControlMode{axis(j), can::ControlMode::position});
  modes_[j] = can::ControlMode::position;
  mode_tick_[j] = tick_;
  if (boards.joint(j).position_known)
    tx.push(can::PositionMove{axis(j), boards.joint(j).position_ticks, can::position_move_speed_raw(10.0)});
}

void PlanExecutor::hold(const BoardManager& boards, TxBuffer& tx) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    if (in_velocity_mode(j, boards)) tx.push(can::VelocityMove{axis(j), 0, acc_raw_});
    position_hold(j, boards, tx);
  }
  phase_ = phase_ == Phase::execute || phase_ == Phase::final_hold ? Phase::final_hold : Phase::none;
}

void PlanExecutor::fault_reaction(const BoardManager& boards, TxBuffer& tx) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    if (in_velocity_mode(j, boards))
      tx.push(can::VelocityMove{axis(j), 0, acc_raw_});
    else if (modes_[j] == can::ControlMode::torque)
      position_hold(j, boards, tx);
  }
  phase_ = Phase::none;
}

}  // namespace lancio::rt
