// Fuzz target: can::decode (common/src/protocol.cpp) on arbitrary frames. Input: id (2 bytes LE, 11 bits),
// len (1 byte, mod 9), then up to 8 data bytes. Invariants (protocol.hpp): never crashes; for every frame
// that decodes, encode(decoded) reproduces its id, len and first len bytes.
#include <algorithm>

#include "fuzz_check.hpp"
#include "lancio/common/protocol.hpp"

using namespace lancio;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 3) return 0;
  can::Frame f;
  f.id = (static_cast<std::uint32_t>(data[0]) | static_cast<std::uint32_t>(data[1]) << 8) & 0x7FFu;
  f.len = static_cast<std::uint8_t>(data[2] % 9);
  std::copy_n(data + 3, std::min<std::size_t>(size - 3, 8), f.data.begin());
  const auto decoded = can::decode(f);
  if (!decoded.ok()) return 0;
  const can::Frame back = can::encode(*decoded);
  LANCIO_FUZZ_CHECK(back.id == f.id);
  LANCIO_FUZZ_CHECK(back.len == f.len);
  LANCIO_FUZZ_CHECK(std::equal(back.data.begin(), back.data.begin() + f.len, f.data.begin()));
  return 0;
}
