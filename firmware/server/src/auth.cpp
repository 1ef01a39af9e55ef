#include "lancio/rt/auth.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

#if LANCIO_HAVE_SODIUM
#include <sodium.h>
#endif

namespace lancio::rt::auth {

bool available() {
#if LANCIO_HAVE_SODIUM
  return sodium_init() >= 0;
#else
  return false;
#endif
}

command::Key load_key_file(const std::string& path) {
  const std::string what = "key file " + path + ": ";
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(what + "cannot open: " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int e = errno;
    ::close(fd);
    throw std::runtime_error(what + "cannot stat: " + std::strerror(e));
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    throw std::runtime_error(what + "is not a regular file");
  }
  if (const auto problem = command::key_mode_problem(static_cast<std::uint32_t>(st.st_mode));
      !problem.empty()) {
    ::close(fd);
    throw std::runtime_error(what + std::string(problem));
  }
  std::uint8_t buf[256];
  std::size_t n = 0;
  for (;;) {
    const ssize_t r = ::read(fd, buf + n, sizeof buf - n);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) {
      const int e = errno;
      ::close(fd);
      throw std::runtime_error(what + "cannot read: " + std::strerror(e));
    }
    if (r == 0) break;
    n += static_cast<std::size_t>(r);
    if (n == sizeof buf) break;
  }
  ::close(fd);
  command::Key key{};
  command::CommandError error;
  const bool ok = command::parse_key(std::span<const std::uint8_t>(buf, n), key, error);
#if LANCIO_HAVE_SODIUM
  sodium_memzero(buf, sizeof buf);
#else
  std::memset(buf, 0, sizeof buf);
#endif
  if (!ok) throw std::runtime_error(what + std::string(error.reason));
  return key;
}

void sign(const command::Key& key, std::span<const std::uint8_t> input, std::span<std::uint8_t> tag) {
#if LANCIO_HAVE_SODIUM
  if (tag.size() < command::kTagBytes) throw std::logic_error("auth::sign: tag room too small");
  crypto_auth_hmacsha256(tag.data(), input.data(), input.size(), key.data());
#else
  (void)key, (void)input, (void)tag;
  throw std::runtime_error("this lancio-rt was built without libsodium: no HMAC");
#endif
}

bool verify(const command::Key& key, std::span<const std::uint8_t> input, std::span<const std::uint8_t> tag) {
#if LANCIO_HAVE_SODIUM
  if (tag.size() != command::kTagBytes) return false;
  return crypto_auth_hmacsha256_verify(tag.data(), input.data(), input.size(), key.data()) == 0;
#else
  (void)key, (void)input, (void)tag;
  return false;
#endif
}

}  // namespace lancio::rt::auth
