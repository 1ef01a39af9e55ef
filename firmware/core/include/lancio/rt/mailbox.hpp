#pragma once
// The loop side of lancio-rt's command path (firmware/README.md "server/"): what the command server thread
// hands to the real-time loop and what it gets back. Header-only, lock-free, no allocation.
//
//   server thread (one)                                   loop thread (one)
//   -------------------                                   -----------------
//   LoadedPlan* slot = store.acquire_staged();            each tick:
//   parse + check into *slot (or release_staged())          Request r;
//   prepare_upload(*slot, limits)
//   mailbox.post({RequestType::upload, id})                 if (mailbox.poll(r)) { ... handle ...
//   mailbox.take_response(resp) until true                     upload: store.accept_staged() (O(1) swap)
//                                                                      or store.reject_staged()
//                                                              mailbox.respond(resp); }
//
// Ownership of the two plan slots is carried by one atomic state (free -> filling -> posted -> free): the
// server writes the staged slot only between acquire_staged() and the post of its Upload, the loop reads it
// only after it saw that Upload. The active slot is the loop's alone. A loop that rejects an upload leaves
// the active plan untouched and the staged slot free again.
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <span>
#include <string_view>

#include "lancio/common/inference.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"

namespace lancio::rt {

// ---- lifecycle and faults ---------------------------------------------------------------------------------
enum class State : std::uint8_t {
  boot = 0,         // process started, bus not yet open
  discovering = 1,  // asking boards 1..8 for their bootloader info
  configuring = 2,  // limits, velocity timeout, broadcast policy, control modes
  ready = 3,        // holding at the setup posture, plans accepted
  running = 4,      // executing a plan (see Phase)
  holding = 5,      // a plan finished or was aborted: holding position, plans accepted
  fault = 6,        // latched fault: zero velocity, hold; plans refused until reset
  stopped = 7,      // safe stop on exit (SIGINT/SIGTERM)
};

enum class Phase : std::uint8_t {
  none = 0,
  setup_move = 1,  // POSITION_MOVE to the setup posture, waiting until settled
  execute = 2,     // streaming the plan's per-step commands
  final_hold = 3,  // the plan ended: holding position
};

// Why the supervisor (or the lifecycle) stopped the arm. Stable numbers: they go into telemetry and status.
enum class FaultCode : std::uint16_t {
  none = 0,
  joint_limit = 1,            // a measured joint position outside its soft limits
  command_limit = 2,          // a command outside the configured command limits
  safety_zone_measured = 3,   // the tracker's palm outside the Cartesian safety zone
  safety_zone_predicted = 4,  // the plan's or the in-loop model's predicted palm outside the safety zone
  board_silent = 5,           // no POSITION frame from a board for `silence_ticks` ticks
  can_error = 6,              // CAN error frame(s) / a bus send or receive error
  bus_off = 7,                // the controller went bus-off
  interface_down = 8,         // the CAN interface went down or disappeared
  model_deviation = 9,        // |measured - predicted palm| beyond the threshold
  board_fault = 10,           // a board reports a fault or hwFault in its STATUS frame
  setup_timeout = 11,         // the move to the setup posture did not settle in time
  tracker_silent = 12,        // no PALM frame while a plan runs
  lockstep_timeout = 13,      // lockstep: no TICK_DONE from the simulator in time
  discovery = 14,             // a board missing or of the wrong type at start-up (never latched in the loop)
  configuration = 15,         // configuring a board failed
  foreign_master = 16,        // frames only a bus master sends (host commands, TICK) came from another master
  implausible_reading =
      17,  // a joint, PALM or STATUS reading implausible `implausible_readings` times in a row
};

constexpr std::string_view to_string(FaultCode f) {
  switch (f) {
    case FaultCode::none:
      return "none";
    case FaultCode::joint_limit:
      return "joint_limit";
    case FaultCode::command_limit:
      return "command_limit";
    case FaultCode::safety_zone_measured:
      return "safety_zone_measured";
    case FaultCode::safety_zone_predicted:
      return "safety_zone_predicted";
    case FaultCode::board_silent:
      return "board_silent";
    case FaultCode::can_error:
      return "can_error";
    case FaultCode::bus_off:
      return "bus_off";
    case FaultCode::interface_down:
      return "interface_down";
    case FaultCode::model_deviation:
      return "model_deviation";
    case FaultCode::board_fault:
      return "board_fault";
    case FaultCode::setup_timeout:
      return "setup_timeout";
    case FaultCode::tracker_silent:
      return "tracker_silent";
    case FaultCode::lockstep_timeout:
      return "lockstep_timeout";
    case FaultCode::discovery:
      return "discovery";
    case FaultCode::configuration:
      return "configuration";
    case FaultCode::foreign_master:
      return "foreign_master";
    case FaultCode::implausible_reading:
      return "implausible_reading";
  }
  return "unknown";
}
constexpr std::string_view to_string(State s) {
  switch (s) {
    case State::boot:
      return "boot";
    case State::discovering:
      return "discovering";
    case State::configuring:
      return "configuring";
    case State::ready:
      return "ready";
    case State::running:
      return "running";
    case State::holding:
      return "holding";
    case State::fault:
      return "fault";
    case State::stopped:
      return "stopped";
  }
  return "unknown";
}
constexpr std::string_view to_string(Phase p) {
  switch (p) {
    case Phase::none:
      return "none";
    case Phase::setup_move:
      return "setup_move";
    case Phase::execute:
      return "execute";
    case Phase::final_hold:
      return "final_hold";
  }
  return "unknown";
}

// Copies text into a fixed char buffer, truncating, always NUL-terminated. Real-time safe.
template <std::size_t N>
inline void copy_text(char (&out)[N], std::string_view text) {
  const std::size_t n = text.size() < N - 1 ? text.size() : N - 1;
  std::memcpy(out, text.data(), n);
  out[n] = '\0';
}

// ---- plans ------------------------------------------------------------------------------------------------
// A plan with the model that made it, as the loop runs it. Big (about 640 KB): static storage only. Whoever
// fills the staged slot (the command server, lancio-rt's --plan) also prepares it (prepare_upload below): the
// loop's upload then only checks its own state and swaps the slot in. Not copyable: the predictor points at
// `model`.
struct LoadedPlan {
  LoadedPlan() = default;
  LoadedPlan(const LoadedPlan&) = delete;
  LoadedPlan& operator=(const LoadedPlan&) = delete;

  plan::Plan plan;
  model::Model model;
  bool has_model = false;              // false: no in-loop prediction (telemetry's predicted palm is NaN)
  std::uint64_t plan_fingerprint = 0;  // set by whoever fills the slot: plan_fingerprint(bytes) of the upload
  // Set by prepare_upload.
  bool prepared = false;   // prepare_upload ran on what the slot holds now
  char refusal[128] = {};  // why the loop must refuse it ("" = acceptable), as the upload's answer says it
  model::Predictor
      predictor;  // bound to `model` when has_model and accepted; stepped by the loop once active
};

// Prepares a filled staged slot for the loop, on the thread that filled it (not the loop: O(plan + model)):
// checks the plan against the controller's limits and the model against the plan (its step, its fingerprint,
// the online correction it asks for) and binds the predictor to the model. What it finds wrong goes into
// slot.refusal, which the loop answers the upload with (after its own checks: a latched fault, a running
// plan). No allocation.
inline void prepare_upload(LoadedPlan& slot, const plan::PlanLimits& limits) {
  slot.prepared = true;
  slot.refusal[0] = '\0';
  char* out = slot.refusal;
  constexpr std::size_t n = sizeof slot.refusal;
  plan::PlanError pe;
  model::ModelError me;
  const plan::Plan& p = slot.plan;
  if (!plan::validate(p, limits, pe)) {
    if (pe.joint >= 0)
      std::snprintf(out, n, "plan refused: %.*s (step %d, joint %d): %.*s", static_cast<int>(pe.field.size()),
                    pe.field.data(), pe.index, pe.joint, static_cast<int>(pe.reason.size()),
                    pe.reason.data());
    else
      std::snprintf(out, n, "plan refused: %.*s: %.*s", static_cast<int>(pe.field.size()), pe.field.data(),
                    static_cast<int>(pe.reason.size()), pe.reason.data());
  } else if (!slot.has_model && p.correction == plan::Correction::on) {
    std::snprintf(
        out, n, "%s",
        "plan refused: it asks for online correction (correction on), which runs through its model: "
        "upload it with the model");
  } else if (slot.has_model && slot.model.dt_us != p.dt_us) {
    std::snprintf(out, n, "plan refused: model step %u us differs from the plan's %u us", slot.model.dt_us,
                  p.dt_us);
  } else if (slot.has_model && p.model_fingerprint != 0 &&
             model::fingerprint(slot.model) != p.model_fingerprint) {
    std::snprintf(out, n, "plan refused: the model's fingerprint %016llx is not the plan's %016llx",
                  static_cast<unsigned long long>(model::fingerprint(slot.model)),
                  static_cast<unsigned long long>(p.model_fingerprint));
  } else if (slot.has_model && !slot.predictor.configure(slot.model, &me)) {
    std::snprintf(out, n, "plan refused: model %.*s: %.*s", static_cast<int>(me.field.size()),
                  me.field.data(), static_cast<int>(me.reason.size()), me.reason.data());
  }
}

// FNV-1a 64 of a plan's bytes, never 0 (0 = "no plan"). Not for the loop (O(bytes)), but no allocation.
inline std::uint64_t plan_fingerprint(std::span<const std::uint8_t> bytes) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (std::uint8_t b : bytes) {
    h ^= b;
    h *= 0x100000001b3ull;
  }
  return h == 0 ? 1 : h;
}

// Two slots, active and staged. See the top of this file for who may touch what when.
class PlanStore {
 public:
  // Server thread. The staged slot to fill, or nullptr while an upload is posted and not yet answered (or the
  // slot is already acquired). Lock-free.
  LoadedPlan* acquire_staged() {
    Slot expected = Slot::free;
    if (!staged_state_.compare_exchange_strong(expected, Slot::filling, std::memory_order_acquire))
      return nullptr;
    LoadedPlan& slot = slots_[staged_index()];
    slot.prepared = false;  // until prepare_upload has seen what is filled in now
    return &slot;
  }
  // Server thread. Gives the acquired slot back without posting (parse or validation failed).
  void release_staged() {
    Slot expected = Slot::filling;
    staged_state_.compare_exchange_strong(expected, Slot::free, std::memory_order_release);
  }
  // Server thread. Marks the filled slot as posted; Mailbox::post of an upload does this itself.
  void mark_posted() { staged_state_.store(Slot::posted, std::memory_order_release); }
  bool staged_posted() const { return staged_state_.load(std::memory_order_acquire) == Slot::posted; }

  // Loop. The staged slot of a posted upload (prepared by whoever filled it). Real-time safe.
  const LoadedPlan& staged() const { return slots_[staged_index()]; }
  LoadedPlan& staged_mutable() { return slots_[staged_index()]; }
  // Loop. Makes the staged slot active (O(1), no copy); the old active slot becomes the free staged slot.
  // Only valid while an upload is posted. Real-time safe.
  void accept_staged() {
    active_.store(staged_index(), std::memory_order_relaxed);
    staged_state_.store(Slot::free, std::memory_order_release);
  }
  // Loop. Refuses the posted upload: the active plan is untouched, the staged slot free again. Real-time
  // safe.
  void reject_staged() { staged_state_.store(Slot::free, std::memory_order_release); }

  // Loop. Whether a plan was ever accepted, and the active one. Real-time safe.
  bool has_active() const { return active_.load(std::memory_order_relaxed) >= 0; }
  const LoadedPlan& active() const {
    return slots_[active_.load(std::memory_order_relaxed) < 0 ? 0 : active_.load(std::memory_order_relaxed)];
  }
  LoadedPlan& active_mutable() {
    return slots_[active_.load(std::memory_order_relaxed) < 0 ? 0 : active_.load(std::memory_order_relaxed)];
  }

 private:
  enum class Slot : std::uint8_t { free, filling, posted };
  int staged_index() const { return active_.load(std::memory_order_relaxed) == 0 ? 1 : 0; }

  std::array<LoadedPlan, 2> slots_{};
  std::atomic<int> active_{-1};  // written by the loop only (in accept_staged, while the server waits)
  std::atomic<Slot> staged_state_{Slot::free};
};

// ---- requests and responses -------------------------------------------------------------------------------
enum class RequestType : std::uint8_t {
  upload = 0,  // the staged slot holds a parsed, prepared plan (prepare_upload): accept it or refuse
  start = 1,   // run the active plan (move to setup, settle, execute, hold)
  abort = 2,   // stop the running plan now: zero velocity, hold position (state holding; no fault)
  status = 3,  // just report
  reset = 4,   // clear a latched fault (reconfigures the boards, holds where the arm is)
};

struct Request {
  RequestType type = RequestType::status;
  std::uint32_t id = 0;  // chosen by the server, echoed in the Response
};

struct StatusReport {
  State state = State::boot;
  Phase phase = Phase::none;
  std::uint64_t tick = 0;       // loop ticks since start
  std::int32_t plan_step = -1;  // the step executing, -1 when none
  std::int32_t plan_steps = 0;  // steps of the active plan (0: none)
  bool has_plan = false;        // an accepted plan is active
  FaultCode fault = FaultCode::none;
  char fault_reason[96] = {};           // e.g. "joint 3 at 107.2 deg, soft limit [15, 106]"
  std::uint64_t plan_fingerprint = 0;   // LoadedPlan::plan_fingerprint of the active plan
  std::uint64_t model_fingerprint = 0;  // the plan's model_fingerprint
  std::uint64_t overruns = 0;           // real-time deadlines missed (skipped, never bursted)
  std::uint64_t telemetry_drops = 0;    // records the telemetry ring had no room for
  std::uint64_t can_log_drops = 0;      // frames the --log-can ring had no room for
  bool palm_valid = false;              // a PALM frame was received
  double measured_palm[3] = {0, 0, 0};  // m, world frame: the tracker's last PALM
  bool predicted_valid = false;         // the in-loop model ran this tick
  double predicted_palm[3] = {0, 0, 0};
  bool ball_known = false;      // a BALL frame (HIL) was received
  std::uint8_t ball_state = 0;  // can::BallState: 0 held, 1 flying, 2 landed
  double ball[3] = {0, 0, 0};   // m
  // Readings dropped as physically impossible since start (BoardManager::plausibility()).
  std::uint64_t implausible_joint = 0;   // arm joint positions that jumped further than the joint can move
  std::uint64_t implausible_palm = 0;    // PALM positions that jumped further than the palm can move
  std::uint64_t unconfirmed_status = 0;  // STATUS frames contradicted by the board's next STATUS
  std::uint64_t foreign_frames = 0;      // frames only a bus master sends, received from another one
  std::uint64_t resent_commands = 0;     // mode switches and setup moves sent again (a board missed them)
};

struct Response {
  std::uint32_t id = 0;  // the Request's id
  bool accepted = false;
  char reason[128] = {};  // why it was refused ("" when accepted), e.g. "commands[12][3]: exceeds 80 deg/s"
  StatusReport status;    // the state right after the request was handled
};

// One request in flight at a time between one producer (the server) and one consumer (the loop), plus an
// abort path beside it: an abort never waits behind a request in flight (an upload, a slow loop answer).
class Mailbox {
 public:
  explicit Mailbox(PlanStore* store = nullptr) : store_(store) {}

  // Server thread. Posts a request; false (nothing posted) while the previous one is unanswered. An upload
  // marks the plan store's staged slot as posted. Lock-free, never blocks.
  bool post(const Request& request) {
    const std::uint32_t posted = req_seq_.load(std::memory_order_relaxed);
    if (resp_seq_.load(std::memory_order_acquire) != posted) return false;
    if (request.type == RequestType::upload && store_ != nullptr) store_->mark_posted();
    request_ = request;
    req_seq_.store(posted + 1, std::memory_order_release);
    return true;
  }
  // Server thread. The answer to the last post, if the loop gave it: false while it is still pending (call
  // again later; the server polls it between its socket events, with its own deadline). Lock-free, never
  // blocks.
  bool take_response(Response& out) const {
    if (resp_seq_.load(std::memory_order_acquire) != req_seq_.load(std::memory_order_relaxed)) return false;
    out = response_;
    return true;
  }
  // Server thread. Whether a posted request is still unanswered.
  bool pending() const {
    return resp_seq_.load(std::memory_order_acquire) != req_seq_.load(std::memory_order_acquire);
  }

  // Loop, once per tick. Takes the posted request, if any and not yet taken. Real-time safe (atomics only).
  bool poll(Request& out) {
    const std::uint32_t seq = req_seq_.load(std::memory_order_acquire);
    if (seq == taken_) return false;
    out = request_;
    taken_ = seq;
    return true;
  }
  // Loop. Answers the request last taken by poll(). Real-time safe.
  void respond(const Response& response) {
    response_ = response;
    resp_seq_.store(taken_, std::memory_order_release);
  }

  // ---- the abort path (independent of the request slot above) ----
  // Server thread. Asks the loop to abort; false (nothing posted) while an earlier abort is unanswered, whose
  // answer then serves this one too. Lock-free, never blocks.
  bool post_abort() {
    const std::uint32_t posted = abort_req_.load(std::memory_order_relaxed);
    if (abort_resp_.load(std::memory_order_acquire) != posted) return false;
    abort_req_.store(posted + 1, std::memory_order_release);
    return true;
  }
  // Server thread. Whether an abort is posted and not yet answered.
  bool abort_pending() const {
    return abort_resp_.load(std::memory_order_acquire) != abort_req_.load(std::memory_order_relaxed);
  }
  // Server thread. After post_abort: true once the loop has handled it; out is the status it left.
  bool abort_answered(StatusReport& out) const {
    if (abort_pending()) return false;
    out = abort_status_;
    return true;
  }
  // Loop, once per tick. Whether an abort was posted since the last call. Real-time safe (atomics only).
  bool poll_abort() {
    const std::uint32_t seq = abort_req_.load(std::memory_order_acquire);
    if (seq == abort_taken_) return false;
    abort_taken_ = seq;
    return true;
  }
  // Loop. Answers the abort last taken by poll_abort() with the status it left. Real-time safe.
  void respond_abort(const StatusReport& status) {
    abort_status_ = status;
    abort_resp_.store(abort_taken_, std::memory_order_release);
  }

 private:
  PlanStore* store_;
  Request request_{};
  Response response_{};
  std::atomic<std::uint32_t> req_seq_{0};     // written by the server
  std::atomic<std::uint32_t> resp_seq_{0};    // written by the loop
  std::uint32_t taken_ = 0;                   // loop only
  StatusReport abort_status_{};               // written by the loop before abort_resp_
  std::atomic<std::uint32_t> abort_req_{0};   // written by the server
  std::atomic<std::uint32_t> abort_resp_{0};  // written by the loop
  std::uint32_t abort_taken_ = 0;             // loop only
};

}  // namespace lancio::rt
