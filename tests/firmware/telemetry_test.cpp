// rt_telemetry: the SPSC ring (drops counted), the writer (binary + CSV + one subscriber), CSV export, the
// candump log writer.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <thread>

#include "lancio/common/candump_log.hpp"
#include "lancio/rt/can_log.hpp"
#include "lancio/rt/telemetry.hpp"

using namespace lancio;

TEST(SpscRing, DropsWhenFullAndCounts) {
  rt::SpscRing<int, 4> ring;
  for (int i = 0; i < 6; ++i) (void)ring.push(i);
  EXPECT_EQ(ring.dropped(), 2u);
  int v = -1;
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(ring.pop(v));
    EXPECT_EQ(v, i);
  }
  EXPECT_FALSE(ring.pop(v));
}

TEST(SpscRing, TwoThreads) {
  auto ring = std::make_unique<rt::SpscRing<std::uint64_t, 1024>>();
  // Both sides yield while they wait: spinning flat out, the two threads can starve each other for whole time
  // slices on a loaded machine or under qemu (seen: minutes instead of a second).
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < 200000; ++i)
      while (!ring->push(i)) std::this_thread::yield();
  });
  std::uint64_t expect = 0, v;
  while (expect < 200000) {
    if (ring->pop(v)) {
      ASSERT_EQ(v, expect);
      ++expect;
    } else {
      std::this_thread::yield();
    }
  }
  producer.join();
}

TEST(TelemetryWriter, BinaryCsvAndSubscriber) {
  auto ring = std::make_unique<rt::TelemetryRing>();
  const std::string bin = ::testing::TempDir() + "/tel.bin", csv = ::testing::TempDir() + "/tel.csv",
                    csv2 = ::testing::TempDir() + "/tel2.csv";
  std::size_t streamed = 0;
  {
    rt::TelemetryWriter w(*ring);
    w.set_subscriber([&](std::span<const rt::TelemetryRecord> r) {
      streamed += r.size();
      return true;
    });
    w.start({bin, csv, 1});
    for (int i = 0; i < 1000; ++i) {
      rt::TelemetryRecord r;
      r.tick = static_cast<std::uint64_t>(i);
      r.time_ns = i * 10000000LL;
      r.plan_step = i;
      r.measured_palm = {0.1, 0.5 + i * 1e-4, 0.2};
      r.predicted_palm = {std::nan(""), 0, 0};
      ASSERT_TRUE(ring->push(r));
    }
    w.stop();
    EXPECT_EQ(w.written(), 1000u);
  }
  EXPECT_EQ(streamed, 1000u);
  const auto back = rt::read_telemetry_file(bin);
  ASSERT_EQ(back.size(), 1000u);
  EXPECT_EQ(back[999].plan_step, 999);
  EXPECT_DOUBLE_EQ(back[10].measured_palm[1], 0.5 + 10 * 1e-4);
  EXPECT_EQ(rt::export_csv(bin, csv2), 1000u);
  std::ifstream in(csv2);
  std::string header, line;
  std::getline(in, header);
  std::getline(in, line);
  EXPECT_EQ(header, rt::telemetry_csv_header());
  EXPECT_EQ(line.rfind("0,0.000000,", 0), 0u) << line;
  EXPECT_NE(line.find("nan"), std::string::npos);
  EXPECT_THROW(rt::read_telemetry_file(csv2), std::runtime_error);
}

TEST(TelemetryFile, RecordsTheCorrectionAndExportsIt) {
  auto ring = std::make_unique<rt::TelemetryRing>();
  const std::string bin = ::testing::TempDir() + "/tel-corr.bin",
                    csv = ::testing::TempDir() + "/tel-corr.csv";
  {
    rt::TelemetryWriter w(*ring);
    w.start({bin, "", 1});
    rt::TelemetryRecord r;
    r.tick = 5;
    r.flags = rt::telemetry_flags::corrected;
    r.correction = {1.5, -2.25, 0, 0, 0, 0, 0.125};
    ASSERT_TRUE(ring->push(r));
    w.stop();
  }
  const auto back = rt::read_telemetry_file(bin);
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].correction, (robot::PerArmJoint<double>{1.5, -2.25, 0, 0, 0, 0, 0.125}));
  EXPECT_EQ(rt::export_csv(bin, csv), 1u);
  std::ifstream in(csv);
  std::string header, line;
  std::getline(in, header);
  std::getline(in, line);
  // The correction columns come last: a reader of the older columns by position still finds them where they
  // were.
  EXPECT_NE(header.find(",ball_z,corr0,corr1,corr2,corr3,corr4,corr5,corr6"), std::string::npos) << header;
  EXPECT_NE(line.find(",1.5,-2.25,0,0,0,0,0.125"), std::string::npos) << line;
}

// A file written before the correction existed (version 1, 240-byte records) still reads, correction NaN.
TEST(TelemetryFile, ReadsVersionOneFiles) {
  const std::string bin = ::testing::TempDir() + "/tel-v1.bin";
  {
    std::ofstream f(bin, std::ios::binary);
    const unsigned char header[16] = {'L', 'N', 'C', 'T', 1, 0, 240, 0};
    f.write(reinterpret_cast<const char*>(header), 16);
    for (int i = 0; i < 3; ++i) {
      rt::TelemetryRecord r;
      r.tick = 100 + static_cast<std::uint64_t>(i);
      r.plan_step = i;
      r.ball = {1, 2, 3.5};
      f.write(reinterpret_cast<const char*>(&r), rt::kTelemetryRecordBytesV1);
    }
    f.write("torn", 4);
  }
  const auto back = rt::read_telemetry_file(bin);
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back[2].tick, 102u);
  EXPECT_EQ(back[2].plan_step, 2);
  EXPECT_EQ(back[2].ball[2], 3.5);
  for (double c : back[1].correction) EXPECT_TRUE(std::isnan(c));
  // A version-1 header with version 2's record size (or the reverse) is refused.
  {
    std::fstream f(bin, std::ios::binary | std::ios::in | std::ios::out);
    f.seekp(6);
    const unsigned char size[2] = {static_cast<unsigned char>(sizeof(rt::TelemetryRecord) & 0xFF),
                                   static_cast<unsigned char>(sizeof(rt::TelemetryRecord) >> 8)};
    f.write(reinterpret_cast<const char*>(size), 2);
  }
  EXPECT_THROW(rt::read_telemetry_file(bin), std::runtime_error);
}

TEST(CanLog, WritesCandumpLines) {
  auto ring = std::make_unique<rt::CanLogRing>();
  const std::string path = ::testing::TempDir() + "/can.log";
  {
    rt::CanLogWriter w(*ring);
    w.start(path, "vcan0", 1);
    can::Frame f;
    f.id = 0x00d;
    f.len = 2;
    f.data[0] = 9;
    f.data[1] = 2;
    ASSERT_TRUE(ring->push({1700000000123456000LL, f, true, false}));
    w.stop();
  }
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "(1700000000.123456) vcan0 00D#0902");
  const auto parsed = can::parse_candump_line(line);
  ASSERT_TRUE(parsed.ok());
  EXPECT_EQ(parsed->frame.id, 0x00du);
}
