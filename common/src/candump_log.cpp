// candump -l log lines: format into a fixed buffer, parse from a view. No allocation, no exceptions.
#include "lancio/common/candump_log.hpp"

#include <cstdint>

namespace lancio::can {
namespace {

constexpr char kHex[] = "0123456789ABCDEF";
constexpr std::uint32_t kStdMask = 0x7FFu;
constexpr std::uint32_t kErrMask = 0x1FFFFFFFu;        // CAN_ERR_MASK / CAN_EFF_MASK
constexpr std::uint64_t kMaxSeconds = 9'223'372'036u;  // INT64_MAX / 1e9

// A bounded writer: remembers overflow instead of writing past the end.
struct Writer {
  std::span<char> out;
  std::size_t n = 0;
  bool overflow = false;

  void put(char c) {
    if (n < out.size()) {
      out[n++] = c;
    } else {
      overflow = true;
    }
  }
  void put(std::string_view s) {
    for (char c : s) put(c);
  }
  // Unsigned decimal, zero-padded to at least `width` digits.
  void dec(std::uint64_t v, int width) {
    char digits[20];
    int k = 0;
    do {
      digits[k++] = static_cast<char>('0' + v % 10);
      v /= 10;
    } while (v != 0);
    for (int i = k; i < width; ++i) put('0');
    while (k > 0) put(digits[--k]);
  }
  void hex(std::uint32_t v, int digits) {
    for (int i = digits - 1; i >= 0; --i) put(kHex[(v >> (4 * i)) & 0xFu]);
  }
};

bool bad_iface_char(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '#' || c == '(' || c == ')' || c == '\0';
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}
bool is_digit(char c) {
  return c >= '0' && c <= '9';
}
bool is_space(char c) {
  return c == ' ' || c == '\t';
}

}  // namespace

Result<std::size_t> format_candump_line(std::span<char> out, std::int64_t timestamp_ns,
                                        std::string_view iface, const Frame& frame, bool error_frame) {
  if (timestamp_ns < 0 || iface.empty()) return Errc::invalid_argument;
  for (char c : iface) {
    if (bad_iface_char(c)) return Errc::invalid_argument;
  }
  if (frame.len > 8) return Errc::out_of_range;
  // An error frame is flagged either by the caller (RxMeta::error_frame) or in the id itself
  // (kErrorFrameFlag, how frames to send are marked); either way the log shows the CAN_ERR_* bits with the
  // flag, as candump does.
  const bool err = error_frame || (frame.id & kErrorFrameFlag) != 0;
  const std::uint32_t id = err ? frame.id & ~kErrorFrameFlag : frame.id;
  if (id > (err ? kErrMask : kStdMask)) return Errc::out_of_range;

  const auto ns = static_cast<std::uint64_t>(timestamp_ns);
  Writer w{out};
  w.put('(');
  w.dec(ns / 1'000'000'000u, 10);  // candump: %010lu.%06lu
  w.put('.');
  w.dec(ns % 1'000'000'000u / 1000u, 6);
  w.put(") ");
  w.put(iface);
  w.put(' ');
  if (err) {
    w.hex(id | kErrorFrameFlag, 8);
  } else {
    w.hex(id, 3);
  }
  w.put('#');
  for (std::size_t i = 0; i < frame.len; ++i) w.hex(frame.data[i], 2);
  w.put('\n');
  const std::size_t len = w.n;
  w.put('\0');
  if (w.overflow) {
    if (!out.empty()) out[0] = '\0';  // leave no half line behind
    return Errc::invalid_argument;
  }
  return len;
}

Result<CandumpLine> parse_candump_line(std::string_view s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || is_space(s.back()))) s.remove_suffix(1);
  std::size_t i = 0;
  auto at_end = [&] { return i >= s.size(); };

  // "(sec.frac)"
  if (at_end() || s[i] != '(') return Errc::invalid_argument;
  ++i;
  std::uint64_t sec = 0;
  int sec_digits = 0;
  while (!at_end() && is_digit(s[i])) {
    if (++sec_digits > 10) return Errc::invalid_argument;  // no uint64 overflow below
    sec = sec * 10 + static_cast<std::uint64_t>(s[i++] - '0');
  }
  if (sec > kMaxSeconds) return Errc::invalid_argument;  // keeps sec * 1e9 + frac inside uint64
  if (sec_digits == 0 || at_end() || s[i] != '.') return Errc::invalid_argument;
  ++i;
  std::uint64_t frac = 0;
  int frac_digits = 0;
  while (!at_end() && is_digit(s[i])) {
    if (++frac_digits > 9) return Errc::invalid_argument;
    frac = frac * 10 + static_cast<std::uint64_t>(s[i++] - '0');
  }
  if (frac_digits == 0 || at_end() || s[i] != ')') return Errc::invalid_argument;
  ++i;
  for (int k = frac_digits; k < 9; ++k) frac *= 10;

  // " iface "
  if (at_end() || !is_space(s[i])) return Errc::invalid_argument;
  while (!at_end() && is_space(s[i])) ++i;
  const std::size_t iface_begin = i;
  while (!at_end() && !is_space(s[i])) ++i;
  CandumpLine line;
  line.iface = s.substr(iface_begin, i - iface_begin);
  if (line.iface.empty() || at_end()) return Errc::invalid_argument;
  while (!at_end() && is_space(s[i])) ++i;

  // "ID#"
  const std::size_t id_begin = i;
  std::uint32_t id = 0;
  while (!at_end() && hex_value(s[i]) >= 0) {
    if (i - id_begin >= 8) return Errc::invalid_argument;
    id = id << 4 | static_cast<std::uint32_t>(hex_value(s[i++]));
  }
  const std::size_t id_digits = i - id_begin;
  if (at_end() || s[i] != '#') return Errc::invalid_argument;
  ++i;
  if (id_digits == 3) {
    if (id > kStdMask) return Errc::invalid_argument;
  } else if (id_digits == 8) {
    if ((id & kErrorFrameFlag) == 0) return Errc::out_of_range;  // a 29-bit data frame
    line.error_frame = true;
    id &= kErrMask;
  } else {
    return Errc::invalid_argument;
  }
  line.frame.id = id;

  // data: hex pairs, optionally separated by '.'; "R..." is RTR, "#..." after '#' is CAN FD.
  if (!at_end() && (s[i] == 'R' || s[i] == 'r' || s[i] == '#')) return Errc::out_of_range;
  std::size_t n = 0;
  while (!at_end()) {
    if (s[i] == '.') {
      ++i;
      continue;
    }
    if (i + 1 >= s.size()) return Errc::invalid_argument;  // half a byte
    const int hi = hex_value(s[i]);
    const int lo = hex_value(s[i + 1]);
    if (hi < 0 || lo < 0) return Errc::invalid_argument;
    if (n == 8) return Errc::bad_length;
    line.frame.data[n++] = static_cast<std::uint8_t>(hi << 4 | lo);
    i += 2;
  }
  line.frame.len = static_cast<std::uint8_t>(n);
  const std::uint64_t ns = sec * 1'000'000'000u + frac;
  if (ns > static_cast<std::uint64_t>(INT64_MAX)) return Errc::invalid_argument;
  line.timestamp_ns = static_cast<std::int64_t>(ns);
  return line;
}

}  // namespace lancio::can
