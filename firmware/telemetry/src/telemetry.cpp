#include "lancio/rt/telemetry.hpp"

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace lancio::rt {

namespace {
void put_u16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v & 0xFF);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
std::uint16_t get_u16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | p[1] << 8);
}

void append_double(std::string& s, double v) {
  char buf[40];
  if (std::isnan(v)) {
    s += ",nan";
    return;
  }
  std::snprintf(buf, sizeof buf, ",%.9g", v);
  s += buf;
}
}  // namespace

std::string telemetry_csv_header() {
  std::string h = "tick,time_s,state,phase,fault,plan_step,flags,ball_state";
  for (int j = 0; j < robot::kArmJoints; ++j) h += ",cmd" + std::to_string(j);
  for (int j = 0; j < robot::kArmJoints; ++j) h += ",q" + std::to_string(j) + "_deg";
  for (const char* name : {"palm", "pred", "plan", "ball"})
    for (const char* a : {"x", "y", "z"}) h += std::string(",") + name + "_" + a;
  for (int j = 0; j < robot::kArmJoints; ++j) h += ",corr" + std::to_string(j);
  for (const char* a : {"x", "y", "z"}) h += std::string(",ref_") + a;
  return h;
}

std::string telemetry_csv_line(const TelemetryRecord& r) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "%llu,%.6f,%u,%u,%u,%d,%u,%u", static_cast<unsigned long long>(r.tick),
                static_cast<double>(r.time_ns) * 1e-9, r.state, r.phase, r.fault, r.plan_step, r.flags,
                r.ball_state);
  std::string s = buf;
  for (double v : r.commands) append_double(s, v);
  for (double v : r.joint_deg) append_double(s, v);
  for (double v : r.measured_palm) append_double(s, v);
  for (double v : r.predicted_palm) append_double(s, v);
  for (double v : r.plan_palm) append_double(s, v);
  for (double v : r.ball) append_double(s, v);
  for (double v : r.correction) append_double(s, v);
  for (double v : r.reference) append_double(s, v);
  return s;
}

std::vector<TelemetryRecord> read_telemetry_file(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw std::runtime_error("telemetry file " + path + ": cannot open: " + std::strerror(errno));
  std::uint8_t header[kTelemetryHeaderBytes];
  if (std::fread(header, 1, sizeof header, f) != sizeof header) {
    std::fclose(f);
    throw std::runtime_error("telemetry file " + path + ": shorter than its 16-byte header");
  }
  if (std::memcmp(header, "LNCT", 4) != 0) {
    std::fclose(f);
    throw std::runtime_error("telemetry file " + path + ": bad magic (not a lancio-rt telemetry file)");
  }
  const std::uint16_t version = get_u16(header + 4), record_bytes = get_u16(header + 6);
  const std::size_t want = version == 1 ? kTelemetryRecordBytesV1 : sizeof(TelemetryRecord);
  if ((version != 1 && version != kTelemetryVersion) || record_bytes != want) {
    std::fclose(f);
    throw std::runtime_error(
        "telemetry file " + path + ": version " + std::to_string(version) + " / record size " +
        std::to_string(record_bytes) + " not supported (want 1 / " + std::to_string(kTelemetryRecordBytesV1) +
        " or " + std::to_string(kTelemetryVersion) + " / " + std::to_string(sizeof(TelemetryRecord)) + ")");
  }
  std::vector<TelemetryRecord> out;
  TelemetryRecord r;
  // Version 1 records are version 2's without `correction` and `reference` (NaN: not recorded). A torn last
  // record is dropped.
  r.correction.fill(std::nan(""));
  r.reference.fill(std::nan(""));
  while (std::fread(&r, want, 1, f) == 1) out.push_back(r);
  std::fclose(f);
  return out;
}

std::size_t export_csv(const std::string& binary_path, const std::string& csv_path) {
  const auto records = read_telemetry_file(binary_path);
  std::FILE* f = std::fopen(csv_path.c_str(), "w");
  if (!f)
    throw std::runtime_error("CSV file " + csv_path + ": cannot open for writing: " + std::strerror(errno));
  std::fprintf(f, "%s\n", telemetry_csv_header().c_str());
  for (const auto& r : records) std::fprintf(f, "%s\n", telemetry_csv_line(r).c_str());
  if (std::fclose(f) != 0) throw std::runtime_error("CSV file " + csv_path + ": write failed");
  return records.size();
}

TelemetryWriter::~TelemetryWriter() {
  stop();
}

void TelemetryWriter::start(const Options& options) {
  options_ = options;
  if (!options_.binary_path.empty()) {
    bin_ = std::fopen(options_.binary_path.c_str(), "wb");
    if (!bin_)
      throw std::runtime_error("telemetry file " + options_.binary_path +
                               ": cannot open for writing: " + std::strerror(errno));
    std::uint8_t header[kTelemetryHeaderBytes] = {'L', 'N', 'C', 'T'};
    put_u16(header + 4, kTelemetryVersion);
    put_u16(header + 6, static_cast<std::uint16_t>(sizeof(TelemetryRecord)));
    std::fwrite(header, 1, sizeof header, bin_);
  }
  if (!options_.csv_path.empty()) {
    csv_ = std::fopen(options_.csv_path.c_str(), "w");
    if (!csv_)
      throw std::runtime_error("telemetry CSV " + options_.csv_path +
                               ": cannot open for writing: " + std::strerror(errno));
    std::fprintf(csv_, "%s\n", telemetry_csv_header().c_str());
  }
  running_.store(true);
  thread_ = std::thread([this] { run(); });
}

void TelemetryWriter::stop() {
  if (thread_.joinable()) {
    running_.store(false);
    thread_.join();
  }
  drain_once();
  if (bin_) {
    std::fclose(bin_);
    bin_ = nullptr;
  }
  if (csv_) {
    std::fclose(csv_);
    csv_ = nullptr;
  }
}

void TelemetryWriter::set_subscriber(Subscriber subscriber) {
  std::lock_guard<std::mutex> lock(subscriber_mutex_);
  subscriber_ = std::move(subscriber);
}

void TelemetryWriter::run() {
  while (running_.load()) {
    drain_once();
    std::this_thread::sleep_for(std::chrono::milliseconds(options_.poll_ms));
  }
  drain_once();
}

void TelemetryWriter::drain_once() {
  for (;;) {
    const std::size_t n = ring_.pop(std::span<TelemetryRecord>(batch_));
    if (n == 0) break;
    const std::span<const TelemetryRecord> got(batch_.data(), n);
    if (bin_) std::fwrite(got.data(), sizeof(TelemetryRecord), n, bin_);
    if (csv_)
      for (const auto& r : got) std::fprintf(csv_, "%s\n", telemetry_csv_line(r).c_str());
    {
      std::lock_guard<std::mutex> lock(subscriber_mutex_);
      if (subscriber_ && !subscriber_(got)) subscriber_ = {};
    }
    written_.fetch_add(n, std::memory_order_relaxed);
  }
  if (bin_) std::fflush(bin_);
  if (csv_) std::fflush(csv_);
}

}  // namespace lancio::rt
