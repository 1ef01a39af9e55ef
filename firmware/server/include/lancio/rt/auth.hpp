#pragma once
// Key files and HMAC-SHA256 for the command server (libsodium's crypto_auth_hmacsha256). The key format and
// what is signed are defined in common/command.hpp. Not real-time (server thread only).
#include <cstdint>
#include <span>
#include <string>

#include "lancio/common/command.hpp"

namespace lancio::rt::auth {

// Whether this build has libsodium (otherwise keys, signing and TCP are refused).
bool available();

// Reads a key file: 32 raw bytes or 64 hex characters; the file must be a regular file not accessible by
// others. Throws std::runtime_error naming the file and what is wrong (missing, short, world-readable, ...).
command::Key load_key_file(const std::string& path);

// HMAC-SHA256(key, input) into tag (32 bytes).
void sign(const command::Key& key, std::span<const std::uint8_t> input, std::span<std::uint8_t> tag);
// Constant-time check of a tag.
bool verify(const command::Key& key, std::span<const std::uint8_t> input, std::span<const std::uint8_t> tag);

}  // namespace lancio::rt::auth
