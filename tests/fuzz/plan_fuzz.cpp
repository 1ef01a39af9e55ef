// Fuzz target: plan::parse (and plan::validate) on arbitrary bytes, raw and with the CRC resealed.
// Invariants: never crashes or reads outside the input; a parsed plan serializes to bytes that parse again to
// the same plan.
#include <cstring>
#include <memory>
#include <vector>

#include "fuzz_check.hpp"
#include "lancio/common/crc32.hpp"
#include "lancio/common/plan.hpp"

using namespace lancio;

static int one_input(const std::uint8_t* data, std::size_t size) {
  static auto plan = std::make_unique<plan::Plan>();
  static auto again = std::make_unique<plan::Plan>();
  static std::vector<std::uint8_t> buffer(plan::kMaxBytes);
  plan::PlanError error;
  if (!plan::parse(std::span<const std::uint8_t>(data, size), *plan, error)) {
    LANCIO_FUZZ_CHECK(!error.field.empty() && !error.reason.empty());
    return 0;
  }
  const std::size_t n = plan::serialize(*plan, buffer);
  // A plan is written in the oldest version that holds it: a version-2 input whose correction is automatic
  // comes back as version 1, 4 bytes shorter (no flags word); every other plan byte for byte as long.
  const bool v2_automatic =
      size >= 6 && (data[4] | (data[5] << 8)) == 2 && plan->correction == plan::Correction::automatic;
  LANCIO_FUZZ_CHECK(n == (v2_automatic ? size - 4 : size));
  LANCIO_FUZZ_CHECK(plan::parse(std::span<const std::uint8_t>(buffer.data(), n), *again, error));
  LANCIO_FUZZ_CHECK(again->steps == plan->steps && again->dt_us == plan->dt_us &&
                    again->release_step == plan->release_step &&
                    again->model_fingerprint == plan->model_fingerprint);
  LANCIO_FUZZ_CHECK(
      std::memcmp(again->commands.data(), plan->commands.data(), sizeof(double) * 7 * plan->steps) == 0);
  plan::PlanLimits limits;
  limits.max_velocity_deg_s.fill(100.0);
  limits.max_torque_nm.fill(5.0);
  (void)plan::validate(*plan, limits, error);
  return 0;
}

// Each input twice: as it is, and with its trailing CRC-32 recomputed, so the fuzzer also reaches every check
// behind the CRC.
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  one_input(data, size);
  if (size < 8) return 0;
  static std::vector<std::uint8_t> sealed;
  sealed.assign(data, data + size);
  const std::uint32_t crc = crc32(std::span<const std::uint8_t>(sealed.data(), size - 4));
  for (int i = 0; i < 4; ++i) sealed[size - 4 + i] = static_cast<std::uint8_t>(crc >> (8 * i));
  return one_input(sealed.data(), size);
}
