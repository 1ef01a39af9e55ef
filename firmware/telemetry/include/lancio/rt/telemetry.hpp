#pragma once
// lancio-rt telemetry (firmware/README.md "telemetry/"): one TelemetryRecord per loop tick, pushed by the
// loop into a TelemetryRing (SPSC, never blocks, drops counted), drained by one TelemetryWriter thread that
// fans out to a binary file, a CSV file and at most one stream subscriber (the command server's telemetry
// stream).
//
// Binary file: a 16-byte header {"LNCT", version u16 = 2, record_bytes u16, 8 reserved bytes} then the
// records as they are in memory (little-endian, the layout below; static_asserts pin it).
// read_telemetry_file() and export_csv() read it back, and read version-1 files too (records of 240 bytes,
// before `correction`: it and `reference` read as NaN); `lancio-rt-telemetry FILE.bin OUT.csv` converts.
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include "lancio/common/robot.hpp"
#include "lancio/rt/spsc_ring.hpp"

namespace lancio::rt {

namespace telemetry_flags {
inline constexpr std::uint32_t hand_open_sent = 1u << 0;  // the hand-open command went out this tick
inline constexpr std::uint32_t hand_opened = 1u
                                             << 1;    // the hand-open command went out at or before this tick
inline constexpr std::uint32_t palm_valid = 1u << 2;  // measured_palm holds a tracker value
inline constexpr std::uint32_t predicted_valid = 1u << 3;  // predicted_palm holds an in-loop model prediction
inline constexpr std::uint32_t plan_palm_valid = 1u << 4;  // plan_palm holds the plan's prediction
inline constexpr std::uint32_t ball_known = 1u << 5;       // ball / ball_state hold a BALL frame (HIL)
inline constexpr std::uint32_t overrun = 1u << 6;          // this tick started after its deadline
inline constexpr std::uint32_t fault_latched = 1u << 7;    // the fault latched in this very tick
inline constexpr std::uint32_t commands_sent = 1u << 8;  // plan commands (not a hold/fault reaction) went out
inline constexpr std::uint32_t reading_dropped =
    1u << 9;  // an implausible reading was dropped since the last record
inline constexpr std::uint32_t corrected = 1u << 10;  // the plan step went out corrected (Compensator)
inline constexpr std::uint32_t correction_limited = 1u << 11;  // the correction was cut by a limit
}  // namespace telemetry_flags

// One loop tick. Palms in m (world frame, Y up). predicted_palm and plan_palm are the predictions for the
// measured_palm of the same record (the end of the previous plan step); commands are those sent this tick for
// plan_step, correction included (the plan's own command is commands - correction). Unknown values are NaN.
struct TelemetryRecord {
  std::uint64_t tick = 0;
  std::int64_t time_ns = 0;     // loop time (CLOCK_MONOTONIC in realtime, tick * dt in lockstep) since start
  std::uint8_t state = 0;       // rt::State
  std::uint8_t phase = 0;       // rt::Phase
  std::uint16_t fault = 0;      // rt::FaultCode (latched)
  std::int32_t plan_step = -1;  // the plan step whose commands went out this tick, -1 if none
  std::uint32_t flags = 0;      // telemetry_flags
  std::uint8_t ball_state = 0;  // can::BallState
  std::uint8_t reserved[3] = {0, 0, 0};
  robot::PerArmJoint<double> commands{};   // deg/s (velocity joints) or Nm (torque joints)
  robot::PerArmJoint<double> joint_deg{};  // measured arm joint positions
  std::array<double, 3> measured_palm{};   // tracker
  std::array<double, 3> predicted_palm{};  // in-loop model
  std::array<double, 3> plan_palm{};       // the plan's predicted palm
  std::array<double, 3> ball{};            // BALL frame (HIL)
  // Version 2: the online correction added to the plan's velocity commands (deg/s; 0 for torque joints and
  // inside the deadband), and the palm it steered measured_palm to (m: the plan's predicted palm, for a reach
  // moved onto its target); NaN when the step was not corrected.
  robot::PerArmJoint<double> correction{};
  std::array<double, 3> reference{};
};
static_assert(std::is_trivially_copyable_v<TelemetryRecord>);
static_assert(sizeof(TelemetryRecord) == 32 + 8 * (7 + 7 + 3 + 3 + 3 + 3 + 7 + 3),
              "telemetry layout changed: bump the version");
inline constexpr std::size_t kTelemetryRecordBytesV1 = 32 + 8 * (7 + 7 + 3 + 3 + 3 + 3);  // up to `ball`
static_assert(offsetof(TelemetryRecord, correction) == kTelemetryRecordBytesV1);

inline constexpr std::size_t kTelemetryCapacity = 4096;  // 40 s at 10 ms: the writer has plenty of slack
using TelemetryRing = SpscRing<TelemetryRecord, kTelemetryCapacity>;

inline constexpr std::uint16_t kTelemetryVersion = 2;
inline constexpr std::size_t kTelemetryHeaderBytes = 16;

// The CSV header line (no newline) and one record as a CSV line (no newline). Not real-time.
std::string telemetry_csv_header();
std::string telemetry_csv_line(const TelemetryRecord& r);

// Reads a binary telemetry file (version 1 or 2). Throws std::runtime_error naming the file and what is
// wrong. Not real-time.
std::vector<TelemetryRecord> read_telemetry_file(const std::string& path);
// Converts a binary telemetry file to CSV. Throws std::runtime_error. Returns the number of records.
std::size_t export_csv(const std::string& binary_path, const std::string& csv_path);

// The writer thread. Not real-time: runs beside the loop, allocates at start only (file buffers).
class TelemetryWriter {
 public:
  // A subscriber receives every record in batches, on the writer thread; it must not block for long.
  // Returning false unsubscribes it.
  using Subscriber = std::function<bool(std::span<const TelemetryRecord>)>;

  struct Options {
    std::string binary_path;  // "" = no binary file
    std::string csv_path;     // "" = no CSV file
    int poll_ms = 20;         // how often the ring is drained
  };

  explicit TelemetryWriter(TelemetryRing& ring) : ring_(ring) {}
  ~TelemetryWriter();
  TelemetryWriter(const TelemetryWriter&) = delete;
  TelemetryWriter& operator=(const TelemetryWriter&) = delete;

  // Opens the files and starts the thread. Throws std::runtime_error naming a file that cannot be written.
  void start(const Options& options);
  // Drains what is left, flushes, closes the files, joins. Idempotent.
  void stop();

  // Any thread. Replaces (or with an empty function, removes) the one stream subscriber.
  void set_subscriber(Subscriber subscriber);
  void clear_subscriber() { set_subscriber({}); }

  std::uint64_t written() const { return written_.load(std::memory_order_relaxed); }
  std::uint64_t dropped() const { return ring_.dropped(); }

 private:
  void run();
  void drain_once();

  TelemetryRing& ring_;
  Options options_;
  std::FILE* bin_ = nullptr;
  std::FILE* csv_ = nullptr;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::mutex subscriber_mutex_;
  Subscriber subscriber_;
  std::atomic<std::uint64_t> written_{0};
  std::array<TelemetryRecord, 256> batch_{};
};

}  // namespace lancio::rt
