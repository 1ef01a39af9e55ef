#pragma once
// CRC-32 (IEEE 802.3, reflected, poly 0xEDB88320), as zlib's crc32(): the checksum of plans and models.
// Real-time safe: table built at compile time, no allocation.
#include <cstddef>
#include <cstdint>
#include <span>

namespace lancio {

std::uint32_t crc32(std::span<const std::uint8_t> bytes, std::uint32_t previous = 0);

}  // namespace lancio
