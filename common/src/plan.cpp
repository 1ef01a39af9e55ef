#include "lancio/common/plan.hpp"

#include "lancio/common/crc32.hpp"

#include <cmath>
#include <cstring>

#include "lancio/common/little_endian.hpp"

namespace lancio::plan {
namespace {

// Little-endian field access on byte spans (the format is LE on every host).
using le::get_f64;
using le::get_u16;
using le::get_u32;
using le::get_u64;
using le::put_f64;
using le::put_u16;
using le::put_u32;
using le::put_u64;

// Header layout (byte offsets).
constexpr std::size_t kOffMagic = 0, kOffVersion = 4, kOffSteps = 6, kOffDt = 8, kOffModes = 12,
                      kOffHasRelease = 19, kOffRelease = 20, kOffLead = 24, kOffFingerprint = 28,
                      kOffTarget = 36,
                      kOffFlags = 60;  // version 2
static_assert(kOffTarget + 3 * 8 == kHeaderBytesV1);
static_assert(kOffFlags + 4 == kHeaderBytes);
constexpr std::uint32_t kFlagsCorrectionMask = 0x3;

std::size_t header_bytes(std::uint16_t version) {
  return version >= 2 ? kHeaderBytes : kHeaderBytesV1;
}

bool fail(PlanError& e, std::string_view field, std::string_view reason, int index = -1, int joint = -1) {
  e = PlanError{field, reason, index, joint};
  return false;
}

}  // namespace

std::size_t serialized_size(const Plan& plan) {
  return header_bytes(plan.format_version()) + plan.steps * kBytesPerStep + 4;
}

std::size_t serialize(const Plan& plan, std::span<std::uint8_t> out) {
  const std::size_t size = serialized_size(plan);
  if (plan.steps > kMaxSteps || out.size() < size) return 0;
  std::uint8_t* p = out.data();
  const std::uint16_t version = plan.format_version();
  std::memcpy(p + kOffMagic, kMagic.data(), kMagic.size());
  put_u16(p + kOffVersion, version);
  put_u16(p + kOffSteps, plan.steps);
  put_u32(p + kOffDt, plan.dt_us);
  for (int j = 0; j < robot::kArmJoints; ++j) p[kOffModes + j] = static_cast<std::uint8_t>(plan.modes[j]);
  p[kOffHasRelease] = plan.has_release() ? 1 : 0;
  put_u32(p + kOffRelease, static_cast<std::uint32_t>(plan.has_release() ? plan.release_step : 0));
  put_u32(p + kOffLead, plan.hand_open_lead_us);
  put_u64(p + kOffFingerprint, plan.model_fingerprint);
  for (int a = 0; a < 3; ++a) put_f64(p + kOffTarget + 8 * a, plan.target[a]);
  if (version >= 2) put_u32(p + kOffFlags, static_cast<std::uint32_t>(plan.correction));
  std::uint8_t* q = p + header_bytes(version);
  for (int k = 0; k < plan.steps; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j, q += 8) put_f64(q, plan.commands[k][j]);
  for (int k = 0; k < plan.steps; ++k)
    for (int a = 0; a < 3; ++a, q += 8) put_f64(q, plan.predicted_palm[k][a]);
  put_u32(q, crc32(std::span<const std::uint8_t>(p, size - 4)));
  return size;
}

bool parse(std::span<const std::uint8_t> bytes, Plan& out, PlanError& error) {
  // Pass 1: check everything without touching `out`.
  if (bytes.size() < kHeaderBytesV1 + 4) return fail(error, "size", "shorter than the plan header");
  if (bytes.size() > kMaxBytes) return fail(error, "size", "larger than the largest plan (1000 steps)");
  const std::uint8_t* p = bytes.data();
  if (std::memcmp(p + kOffMagic, kMagic.data(), kMagic.size()) != 0)
    return fail(error, "magic", "not a lancio plan (expected LNCP)");
  const std::uint16_t version = get_u16(p + kOffVersion);
  if (version != 1 && version != 2)
    return fail(error, "version", "unsupported plan version (expected 1 or 2)");
  const std::size_t header = header_bytes(version);
  if (bytes.size() < header + 4) return fail(error, "size", "shorter than the plan header");
  const std::uint16_t steps = get_u16(p + kOffSteps);
  if (steps == 0) return fail(error, "steps", "is zero");
  if (steps > kMaxSteps) return fail(error, "steps", "exceeds 1000");
  if (bytes.size() != header + steps * kBytesPerStep + 4)
    return fail(error, "size", "does not match the step count");
  const std::size_t body = bytes.size() - 4;
  if (crc32(bytes.first(body)) != get_u32(p + body)) return fail(error, "crc", "does not match the contents");
  const std::uint32_t dt_us = get_u32(p + kOffDt);
  if (dt_us == 0 || dt_us > 1000000) return fail(error, "dt_us", "must be in 1..1000000 us");
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const std::uint8_t m = p[kOffModes + j];
    if (m != static_cast<std::uint8_t>(JointMode::velocity) &&
        m != static_cast<std::uint8_t>(JointMode::torque))
      return fail(error, "modes", "must be velocity (2) or torque (3)", -1, j);
  }
  const std::uint8_t has_release = p[kOffHasRelease];
  if (has_release > 1) return fail(error, "has_release", "must be 0 or 1");
  const auto release = static_cast<std::int32_t>(get_u32(p + kOffRelease));
  const std::uint32_t lead_us = get_u32(p + kOffLead);
  if (has_release) {
    if (release < 0 || release >= steps) return fail(error, "release_step", "outside the plan's steps");
    const auto lead_steps = static_cast<std::int64_t>(std::llround(static_cast<double>(lead_us) / dt_us));
    if (release - lead_steps < 0)
      return fail(error, "hand_open_lead_us", "opens the hand before the plan starts");
  }
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(get_f64(p + kOffTarget + 8 * a)))
      return fail(error, "target", "is not a finite number", -1, a);
  const std::uint32_t flags = version >= 2 ? get_u32(p + kOffFlags) : 0;
  if ((flags & ~kFlagsCorrectionMask) != 0)
    return fail(error, "flags", "unknown bits set (only bits 0-1, correction)");
  if ((flags & kFlagsCorrectionMask) > static_cast<std::uint32_t>(Correction::off))
    return fail(error, "flags", "correction must be 0 (automatic), 1 (on) or 2 (off)");
  const std::uint8_t* q = p + header;
  for (int k = 0; k < steps; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j, q += 8)
      if (!std::isfinite(get_f64(q))) return fail(error, "commands", "is not a finite number", k, j);
  for (int k = 0; k < steps; ++k)
    for (int a = 0; a < 3; ++a, q += 8)
      if (!std::isfinite(get_f64(q))) return fail(error, "predicted_palm", "is not a finite number", k, a);

  // Pass 2: decode.
  out.dt_us = dt_us;
  out.steps = steps;
  for (int j = 0; j < robot::kArmJoints; ++j) out.modes[j] = static_cast<JointMode>(p[kOffModes + j]);
  out.release_step = has_release ? release : -1;
  out.hand_open_lead_us = lead_us;
  out.model_fingerprint = get_u64(p + kOffFingerprint);
  for (int a = 0; a < 3; ++a) out.target[a] = get_f64(p + kOffTarget + 8 * a);
  out.correction = static_cast<Correction>(flags & kFlagsCorrectionMask);
  q = p + header;
  for (int k = 0; k < steps; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j, q += 8) out.commands[k][j] = get_f64(q);
  for (int k = 0; k < steps; ++k)
    for (int a = 0; a < 3; ++a, q += 8) out.predicted_palm[k][a] = get_f64(q);
  return true;
}

bool validate(const Plan& plan, const PlanLimits& limits, PlanError& error) {
  if (plan.dt_us != limits.dt_us) return fail(error, "dt_us", "differs from the controller's tick");
  for (int k = 0; k < plan.steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j) {
      const double c = std::fabs(plan.commands[k][j]);
      if (plan.modes[j] == JointMode::velocity && c > limits.max_velocity_deg_s[j])
        return fail(error, "commands", "velocity above the joint's limit", k, j);
      if (plan.modes[j] == JointMode::torque && c > limits.max_torque_nm[j])
        return fail(error, "commands", "torque above the joint's limit", k, j);
    }
    const double y = plan.predicted_palm[k][1];
    if (y < limits.safety_y_min || y > limits.safety_y_max)
      return fail(error, "predicted_palm", "leaves the safety zone (Y)", k, 1);
  }
  return true;
}

}  // namespace lancio::plan
