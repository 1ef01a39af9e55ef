// Fuzz target: model::parse on arbitrary bytes, raw and with the CRC resealed. Invariants: never crashes; a
// parsed model passes check(), serializes to bytes of the same size that parse again, with the same
// fingerprint.
#include <memory>
#include <vector>

#include "fuzz_check.hpp"
#include "lancio/common/crc32.hpp"
#include "lancio/common/model.hpp"

using namespace lancio;

static int one_input(const std::uint8_t* data, std::size_t size) {
  static auto m = std::make_unique<model::Model>();
  static auto again = std::make_unique<model::Model>();
  static std::vector<std::uint8_t> buffer(model::kMaxBytes);
  model::ModelError error;
  if (!model::parse(std::span<const std::uint8_t>(data, size), *m, error)) {
    LANCIO_FUZZ_CHECK(!error.field.empty() && !error.reason.empty());
    return 0;
  }
  LANCIO_FUZZ_CHECK(model::check(*m, error));
  const std::size_t n = model::serialize(*m, buffer);
  LANCIO_FUZZ_CHECK(n == size);
  LANCIO_FUZZ_CHECK(model::parse(std::span<const std::uint8_t>(buffer.data(), n), *again, error));
  LANCIO_FUZZ_CHECK(model::fingerprint(*m) == model::fingerprint(*again));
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
