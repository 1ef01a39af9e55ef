#pragma once
// The plan format (docs/design.md "Plan file (LNCP)"): what the host uploads and lancio-rt executes.
// Versioned, little-endian binary, CRC-32 checked, size-bounded. Parsing and validation never allocate and
// report the first field that is wrong; a failed parse leaves the output plan untouched.
//
// Byte layout (all little-endian):
//   0  magic "LNCP"   4  version u16 (1 or 2)   6  steps u16   8  dt_us u32   12 modes u8[7]
//   19 has_release u8 (0/1)   20 release_step u32   24 hand_open_lead_us u32   28 model_fingerprint u64
//   36 target f64[3]
//   version 2 only: 60 flags u32 (bits 0-1: Correction; the other bits must be zero)
//   then commands f64[steps][7], predicted_palm f64[steps][3], and the CRC-32 (u32) of every byte before it.
// A plan is written as version 1 when it uses no version-2 feature (correction automatic), so controllers
// that only read version 1 keep reading it and its bytes (and fingerprint) are those an older writer made. A
// version-1 plan reads as correction automatic.
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "lancio/common/error.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::plan {

inline constexpr int kMaxSteps = 1000;
inline constexpr std::uint16_t kVersion = 2;  // the newest version this code reads and writes
inline constexpr std::array<char, 4> kMagic = {'L', 'N', 'C', 'P'};
inline constexpr std::size_t kHeaderBytesV1 = 60;
inline constexpr std::size_t kHeaderBytes = 64;  // version 2: + flags u32
inline constexpr std::size_t kBytesPerStep = (robot::kArmJoints + 3) * 8;
inline constexpr std::size_t kMaxBytes = kHeaderBytes + kMaxSteps * kBytesPerStep + 4;
// The hand-open lead: 0.46 s (the hand needs at most 0.425 s), in microseconds.
inline constexpr std::uint32_t kDefaultLeadUs = static_cast<std::uint32_t>(robot::kHandOpenLeadS * 1e6 + 0.5);
static_assert(kDefaultLeadUs == 460000);

// Values are the ControlMode bytes of the protocol.
enum class JointMode : std::uint8_t { velocity = 0x02, torque = 0x03 };

// Whether lancio-rt may correct the plan while it runs (online error compensation: the velocity commands are
// corrected from the measured palm against predicted_palm, through the model in the loop; firmware/README.md
// "Error compensation"). The values are the bits of the version-2 flags.
//   automatic: corrected when the plan's trajectory was predicted by a model (model_fingerprint != 0) and it
//              releases nothing (a reach). Not a throw: the correction would change the palm's velocity at
//              the release, which the throw's landing depends on, and the hand-open timing is fixed in
//              advance. Not a plan no model predicted (e.g. imported from a CSV): its predicted_palm may be a
//              placeholder.
//   on / off:  the plan's designer decided.
// lancio-rt corrects only with the model in the loop and with [compensation] enabled (its configuration).
enum class Correction : std::uint8_t { automatic = 0, on = 1, off = 2 };

// A plan in memory. Fixed capacity (about 80 KB): keep one in static or caller-owned storage.
struct Plan {
  std::uint32_t dt_us = 10000;
  std::uint16_t steps = 0;
  robot::PerArmJoint<JointMode> modes{};
  // commands[k][j]: deg/s for a velocity joint, Nm for a torque joint, applied during step k.
  std::array<robot::PerArmJoint<double>, kMaxSteps> commands{};
  // predicted_palm[k]: the model's palm position (world frame, m) at the end of step k.
  std::array<std::array<double, 3>, kMaxSteps> predicted_palm{};
  std::array<double, 3> target{};  // m, world frame (reach: the final palm; throw: the landing target)
  std::int32_t release_step = -1;  // step at which the ball should leave the hand, -1 for none
  std::uint32_t hand_open_lead_us = kDefaultLeadUs;
  std::uint64_t model_fingerprint = 0;  // of the model that predicted the trajectory (0: none)
  Correction correction = Correction::automatic;

  constexpr Plan() { modes.fill(JointMode::velocity); }
  bool has_release() const { return release_step >= 0; }
  // Whether the plan allows online correction (Correction above). Real-time safe.
  bool may_correct() const {
    return correction == Correction::on ||
           (correction == Correction::automatic && model_fingerprint != 0 && !has_release());
  }
  // The version serialize() writes: 1 unless a version-2 field differs from its version-1 meaning.
  std::uint16_t format_version() const { return correction == Correction::automatic ? 1 : 2; }
};

// Why a plan was refused: the field at fault and a short human-readable reason.
struct PlanError {
  std::string_view field;   // e.g. "steps", "commands[12][3]", "crc"
  std::string_view reason;  // e.g. "exceeds 1000", "does not match the contents"
  int index = -1;           // the step (or -1) the field refers to
  int joint = -1;           // the joint (or -1)
};

// Bytes that serialize(plan) writes.
std::size_t serialized_size(const Plan& plan);

// Writes the plan into out (at least serialized_size bytes) with its CRC; returns the bytes written or 0
// if out is too small. Real-time safe.
std::size_t serialize(const Plan& plan, std::span<std::uint8_t> out);

// Parses and checks the format (magic, version 1 or 2, sizes, enum values and flags, finite numbers, release
// and lead within the plan, CRC). On success writes `out`; on failure fills `error` and leaves `out`
// untouched. Real-time safe: a first pass checks every field in the bytes, a second decodes into `out`.
bool parse(std::span<const std::uint8_t> bytes, Plan& out, PlanError& error);

// Physical bounds a controller checks a plan against before accepting it.
struct PlanLimits {
  robot::PerArmJoint<double> max_velocity_deg_s{};  // |command| bound of velocity joints
  robot::PerArmJoint<double> max_torque_nm{};       // |command| bound of torque joints
  double safety_y_min = robot::kZone.y_min,
         safety_y_max = robot::kZone.y_max;  // m: the Cartesian safety zone
  std::uint32_t dt_us = 10000;               // the controller's tick
};

// Checks a parsed plan against the controller's limits: dt, command bounds, and the predicted trajectory
// inside the safety zone. Real-time safe.
bool validate(const Plan& plan, const PlanLimits& limits, PlanError& error);

}  // namespace lancio::plan
