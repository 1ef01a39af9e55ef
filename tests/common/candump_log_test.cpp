// candump -l log lines: exact text, round trips, malformed input, no allocation.
#include "lancio/common/candump_log.hpp"

#include <gtest/gtest.h>

#include <array>
#include <random>
#include <string>
#include <string_view>

#include "alloc_counter.hpp"
#include "lancio/common/protocol.hpp"

namespace lancio::can {
namespace {

std::string format(std::int64_t ns, std::string_view iface, const Frame& f, bool err = false) {
  std::array<char, kCandumpLineMax> buf{};
  const auto r = format_candump_line(buf, ns, iface, f, err);
  EXPECT_TRUE(r.ok()) << to_string(r.error());
  if (!r.ok()) return {};
  EXPECT_EQ(buf[r.value()], '\0');
  return std::string(buf.data(), r.value());
}

TEST(CandumpLog, FormatsLikeCandump) {
  Frame f;
  f.id = 0x123;
  f.len = 4;
  f.data = {0xDE, 0xAD, 0xBE, 0xEF};
  EXPECT_EQ(format(1700000000123456000, "vcan0", f), "(1700000000.123456) vcan0 123#DEADBEEF\n");
  // Seconds zero-padded to 10 digits, microseconds to 6 (candump's %010lu.%06lu); ns are truncated.
  f.id = 0x001;
  f.len = 0;
  EXPECT_EQ(format(1'000'999, "can0", f), "(0000000000.001000) can0 001#\n");
  // A real lancio frame.
  EXPECT_EQ(format(5'000'000'000, "can1", encode(TickFrame{1000, 10000})),
            "(0000000005.000000) can1 601#E803000010270000\n");
  // Error frames: 8-digit id with CAN_ERR_FLAG, as candump writes them.
  Frame e;
  e.id = 0x004;  // CAN_ERR_CRTL
  e.len = 8;
  e.data[1] = 0x04;
  EXPECT_EQ(format(0, "vcan0", e, true), "(0000000000.000000) vcan0 20000004#0004000000000000\n");
  // The same frame marked the way frames to send are (kErrorFrameFlag in the id), with or without the flag
  // arg.
  e.id = kErrorFrameFlag | 0x004;
  EXPECT_EQ(format(0, "vcan0", e, false), "(0000000000.000000) vcan0 20000004#0004000000000000\n");
  EXPECT_EQ(format(0, "vcan0", e, true), "(0000000000.000000) vcan0 20000004#0004000000000000\n");
  e.id = kErrorFrameFlag | 0x40;  // CAN_ERR_BUSOFF, as lancio-sim injects it
  const auto p = parse_candump_line(format(1, "vcan0", e));
  ASSERT_TRUE(p.ok());
  EXPECT_TRUE(p->error_frame);
  EXPECT_EQ(p->frame.id, 0x40u);
}

TEST(CandumpLog, RejectsBadArgumentsAndWritesNothing) {
  std::array<char, kCandumpLineMax> buf{};
  buf.fill('x');
  Frame f;
  f.id = 0x123;
  f.len = 2;
  EXPECT_EQ(format_candump_line(buf, -1, "vcan0", f).error(), Errc::invalid_argument);
  EXPECT_EQ(format_candump_line(buf, 0, "", f).error(), Errc::invalid_argument);
  EXPECT_EQ(format_candump_line(buf, 0, "vc an0", f).error(), Errc::invalid_argument);
  EXPECT_EQ(format_candump_line(buf, 0, "vcan#0", f).error(), Errc::invalid_argument);
  Frame big = f;
  big.id = 0x800;
  EXPECT_EQ(format_candump_line(buf, 0, "vcan0", big).error(), Errc::out_of_range);
  big = f;
  big.len = 9;
  EXPECT_EQ(format_candump_line(buf, 0, "vcan0", big).error(), Errc::out_of_range);
  EXPECT_EQ(buf[0], 'x') << "argument errors touch nothing";
  // Too small a buffer: an error and an empty string, never a half line.
  std::array<char, 20> small{};
  EXPECT_EQ(format_candump_line(small, 0, "vcan0", f).error(), Errc::invalid_argument);
  EXPECT_EQ(small[0], '\0');
  std::array<char, 0> none{};
  EXPECT_EQ(format_candump_line(none, 0, "vcan0", f).error(), Errc::invalid_argument);
  // Exactly enough: the line, its newline and the NUL.
  const std::string_view want = "(0000000000.000000) vcan0 123#0000\n";
  std::array<char, 36> exact{};
  ASSERT_EQ(want.size() + 1, exact.size());
  const auto r = format_candump_line(exact, 0, "vcan0", f);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(std::string_view(exact.data(), r.value()), want);
}

TEST(CandumpLog, WorstCaseFitsTheMaximum) {
  Frame f;
  f.id = 0x1FFFFFFF;
  f.len = 8;
  f.data.fill(0xFF);
  std::array<char, kCandumpLineMax> buf{};
  const auto r =
      format_candump_line(buf, std::numeric_limits<std::int64_t>::max(), "abcdefghijklmno", f, true);
  ASSERT_TRUE(r.ok());
  EXPECT_LT(r.value(), kCandumpLineMax);
}

TEST(CandumpLog, Parses) {
  const auto r = parse_candump_line("(1700000000.123456) vcan0 123#DEADBEEF\n");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->timestamp_ns, 1700000000123456000);
  EXPECT_EQ(r->iface, "vcan0");
  EXPECT_FALSE(r->error_frame);
  EXPECT_EQ(r->frame.id, 0x123u);
  EXPECT_EQ(r->frame.len, 4);
  EXPECT_EQ(r->frame.data[0], 0xDE);
  EXPECT_EQ(r->frame.data[3], 0xEF);
  EXPECT_EQ(r->frame.data[4], 0x00);
  // Lowercase hex, '.' separators, CRLF, short fractions, no data, spaces.
  const auto s = parse_candump_line("(12.5)  can0   7d0#ff.04.01.02.03\r\n");
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->timestamp_ns, 12'500'000'000);
  EXPECT_EQ(s->iface, "can0");
  EXPECT_EQ(s->frame.id, 0x7D0u);
  EXPECT_EQ(s->frame.len, 5);
  EXPECT_EQ(s->frame.data, (std::array<std::uint8_t, 8>{0xFF, 0x04, 0x01, 0x02, 0x03, 0, 0, 0}));
  const auto e = parse_candump_line("(0000000000.000000) vcan0 001#");
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->frame.len, 0);
  const auto err = parse_candump_line("(0000000001.000000) vcan0 20000004#0004000000000000");
  ASSERT_TRUE(err.ok());
  EXPECT_TRUE(err->error_frame);
  EXPECT_EQ(err->frame.id, 0x004u);
  EXPECT_EQ(err->frame.len, 8);
}

TEST(CandumpLog, RejectsMalformedLines) {
  const char* bad[] = {
      "",
      "vcan0 123#00",
      "(1700000000.123456)vcan0 123#00",
      "(1700000000) vcan0 123#00",
      "(1700000000.) vcan0 123#00",
      "(.123) vcan0 123#00",
      "(1700000000.1234567890) vcan0 123#00",
      "(99999999999.0) vcan0 123#00",
      "(1700000000.123456 vcan0 123#00",
      "(1700000000.123456) vcan0",
      "(1700000000.123456) vcan0 123",
      "(1700000000.123456) vcan0 12#00",
      "(1700000000.123456) vcan0 1234#00",
      "(1700000000.123456) vcan0 800#00",
      "(1700000000.123456) vcan0 12G#00",
      "(1700000000.123456) vcan0 123#0",
      "(1700000000.123456) vcan0 123#0G",
      "(1700000000.123456) vcan0 123#00 trailing",
  };
  for (const char* line : bad) EXPECT_EQ(parse_candump_line(line).error(), Errc::invalid_argument) << line;
  EXPECT_EQ(parse_candump_line("(1.0) vcan0 123#000102030405060708").error(), Errc::bad_length);
  EXPECT_EQ(parse_candump_line("(1.0) vcan0 12345678#00").error(), Errc::out_of_range);  // 29-bit id
  EXPECT_EQ(parse_candump_line("(1.0) vcan0 123#R").error(), Errc::out_of_range);
  EXPECT_EQ(parse_candump_line("(1.0) vcan0 123##1DEAD").error(), Errc::out_of_range);  // CAN FD
}

TEST(CandumpLog, RoundTripsRandomFrames) {
  std::mt19937_64 rng(5);
  for (int i = 0; i < 20000; ++i) {
    Frame f;
    const bool err = i % 10 == 0;
    f.id = static_cast<std::uint32_t>(rng() & (err ? 0x1FFFFFFFu : 0x7FFu));
    f.len = static_cast<std::uint8_t>(rng() % 9);
    for (std::size_t b = 0; b < f.len; ++b) f.data[b] = static_cast<std::uint8_t>(rng());
    const std::int64_t us = static_cast<std::int64_t>(rng() % 9'000'000'000'000'000ull) / 1000;
    const std::string line = format(us * 1000, i % 2 ? "vcan0" : "can12", f, err);
    const auto p = parse_candump_line(line);
    ASSERT_TRUE(p.ok()) << line;
    EXPECT_EQ(p->timestamp_ns, us * 1000);
    EXPECT_EQ(p->iface, i % 2 ? "vcan0" : "can12");
    EXPECT_EQ(p->frame, f) << line;
    EXPECT_EQ(p->error_frame, err);
  }
}

TEST(CandumpLog, RandomTextNeverCrashes) {
  std::mt19937 rng(8);
  const char alphabet[] = "(0123456789.) #abcdefABCDEFRxX\r\n";
  std::string s;
  for (int i = 0; i < 50000; ++i) {
    s.assign(rng() % 60, ' ');
    for (auto& c : s) c = alphabet[rng() % (sizeof alphabet - 1)];
    if (i % 3 == 0) s = "(1700000000.123456) vcan0 " + s;
    const auto r = parse_candump_line(s);
    if (r.ok()) {
      EXPECT_LE(r->frame.len, 8);
      EXPECT_FALSE(r->iface.empty());
    }
  }
}

TEST(CandumpLog, DoesNotAllocate) {
  std::array<char, kCandumpLineMax> buf{};
  const Frame f = encode(PalmFrame{1141, 5582, 2639, 7});
  const ::lancio::test::AllocationGuard guard;
  const auto n = format_candump_line(buf, 1700000000123456789, "vcan0", f);
  const auto p = parse_candump_line(std::string_view(buf.data(), n.ok() ? n.value() : 0));
  EXPECT_EQ(guard.allocations(), 0u);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->frame, f);
  EXPECT_EQ(p->timestamp_ns, 1700000000123456000);
}

}  // namespace
}  // namespace lancio::can
