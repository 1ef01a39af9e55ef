#pragma once
// PlanExecutor: the move to the setup posture (POSITION_MOVE, then wait until settled), the plan's per-step
// commands (VELOCITY_MOVE for velocity joints, SET_DESIRED_TORQUE for torque joints), the hand-open
// POSITION_MOVE at step release_step - round(lead / dt), the hold at the end, and the fault reaction. It only
// encodes frames into a TxBuffer; the controller checks and sends them. Every per-tick function is real-time
// safe.
#include <array>
#include <cstdint>

#include "lancio/common/plan.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/common/rt_config.hpp"
#include "lancio/rt/board_manager.hpp"
#include "lancio/rt/mailbox.hpp"

namespace lancio::rt {

struct ExecStep {
  Phase phase = Phase::none;  // the phase this tick ran in
  int step = -1;              // the plan step whose commands go out this tick (execute), else -1
  robot::PerArmJoint<double> commands{};
  bool first = false;      // the first execute tick (control modes switch)
  bool hand_open = false;  // the hand-open command goes out this tick
  bool settled = false;    // the setup move settled this tick
  bool done = false;       // the plan's last step went out last tick: hold now
  bool timed_out = false;  // the setup move did not settle in config.setup_timeout_s
};

class PlanExecutor {
 public:
  // Configure time.
  void configure(const RtConfig& config);

  // Where the setup move starts: the measured posture, or (SIM_RESET just went out: the simulator put the arm
  // back at its start state) the setup posture with the hand closed, whatever the last readings said.
  enum class SetupFrom : std::uint8_t { measured, reset_start };
  // Real-time safe. Switches the arm joints to position mode and starts POSITION_MOVEs to the setup posture
  // (synchronised: every joint arrives together, the one that moves most at config.setup_speed_deg_s). If the
  // hand was opened since it last closed, it closes again (config.hand_closed_deg: the operator puts the ball
  // back during the move) and the move settles only once it is closed. With a plan, execution starts once
  // settled; without one (start-up, reset) the executor then idles. From reset_start the frames depend on the
  // configuration only (no zero-velocity frames, no hand close: every joint is in position mode there).
  void start_setup(const plan::Plan* plan, const BoardManager& boards, TxBuffer& tx, std::uint64_t tick,
                   SetupFrom from = SetupFrom::measured);
  // Real-time safe. Advances the active motion by one tick and says what this tick is (no frames).
  ExecStep advance(const BoardManager& boards, std::uint64_t tick);
  // Real-time safe. Encodes an execute step's frames: control modes on the first step, the commands, the
  // hand-open.
  void emit(const ExecStep& step, TxBuffer& tx);
  // Real-time safe. Holds every arm joint where it is: zero velocity to velocity-mode joints, then position
  // mode and POSITION_MOVE to the measured position. Ends any motion (phase final_hold when a plan was
  // running).
  void hold(const BoardManager& boards, TxBuffer& tx);
  // Real-time safe. The fault reaction: zero velocity to velocity-mode joints (every tick it is called),
  // position mode + POSITION_MOVE to the measured position for torque-mode joints (once). Ends any motion. A
  // joint whose board has confirmed another mode since it was commanded velocity mode gets no VELOCITY_MOVE
  // (the board would ignore it as wrong_mode).
  void fault_reaction(const BoardManager& boards, TxBuffer& tx);
  // Real-time safe. The board configuration (BoardManager::append_configuration, at start and on reset) put
  // every joint in position mode: what the executor believes it commanded must say so too.
  void configured(std::uint64_t tick);
  // Real-time safe. Frames a board missed: a joint whose board reports another mode than the one commanded
  // config.resend_after_ticks after it was commanded gets its SET_CONTROL_MODE again; during the setup move,
  // a joint that has not started to move (less than 5 % of its way after 30 % of the move's time, at least
  // resend_after_ticks) gets its POSITION_MOVE again. Call once per tick when not faulted.
  void resend(const BoardManager& boards, TxBuffer& tx, std::uint64_t tick);
  std::uint64_t resent() const { return resent_; }

  Phase phase() const { return phase_; }
  const plan::Plan* plan() const { return plan_; }
  int hand_open_step() const { return open_step_; }
  // Whether the hand-open went out and the hand has not been closed since.
  bool hand_open() const { return hand_open_sent_; }
  // The plan step whose commands went out last (execute phase), else -1.
  int current_step() const { return phase_ == Phase::execute ? next_step_ - 1 : -1; }
  can::ControlMode commanded_mode(int joint) const { return modes_[joint]; }
  // Real-time safe. The step at which the hand-open goes out for a plan (-1: no release).
  int hand_open_step_for(const plan::Plan& plan) const;

 private:
  void position_hold(int joint, const BoardManager& boards, TxBuffer& tx);
  // Whether the joint may be moving in velocity mode: commanded so, unless its board has since confirmed
  // another mode (it missed the switch, or restarted), or reported so by its board.
  bool in_velocity_mode(int joint, const BoardManager& boards) const;

  RtConfig config_{};
  const plan::Plan* plan_ = nullptr;
  Phase phase_ = Phase::none;
  std::uint64_t setup_start_tick_ = 0;
  int settle_count_ = 0;
  int next_step_ = 0;
  int open_step_ = -1;
  bool hand_open_sent_ = false;  // a hand-open went out since the last close
  bool closing_hand_ = false;    // this setup move closes the hand
  std::int16_t acc_raw_ = 1;
  robot::PerArmJoint<can::ControlMode> modes_{};   // what we last commanded per arm joint
  robot::PerArmJoint<std::uint64_t> mode_tick_{};  // when
  std::uint64_t tick_ = 0;                         // the tick of the last advance / start_setup
  // The setup move, for resending a POSITION_MOVE a board missed.
  robot::PerArmJoint<double> setup_from_deg_{}, setup_speed_{};
  std::uint64_t setup_check_ticks_ = 0, next_setup_check_ = 0;
  std::uint64_t resent_ = 0;
};

}  // namespace lancio::rt
