#include "lancio/host/dataset.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <map>
#include <ostream>
#include <random>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "lancio/common/crc32.hpp"

namespace lancio::dataset {
namespace {

constexpr std::array<char, 4> kFileMagic = {'L', 'N', 'C', 'D'};
constexpr std::array<char, 4> kRecordMagic = {'T', 'R', 'L', '1'};
constexpr std::size_t kValuesPerStep = 2 * robot::kArmJoints + kOutputs;
constexpr std::size_t kFixedPayload =
    4 + 8 + 1 + 1 + robot::kArmJoints + 1 + 2 + 4;  // before reason/steps: see header

// Little-endian byte buffer helpers.
struct Out {
  std::vector<std::uint8_t> b;
  template <typename T>
  void put(T v) {
    static_assert(std::is_trivially_copyable_v<T>);
    std::uint8_t tmp[sizeof(T)];
    std::memcpy(tmp, &v, sizeof(T));  // the host is little-endian (x86-64 / aarch64)
    b.insert(b.end(), tmp, tmp + sizeof(T));
  }
  void bytes(const void* p, std::size_t n) {
    const auto* c = static_cast<const std::uint8_t*>(p);
    b.insert(b.end(), c, c + n);
  }
};
static_assert(std::endian::native == std::endian::little, "dataset I/O assumes a little-endian host");

struct In {
  const std::uint8_t* p;
  std::size_t n, pos = 0;
  bool ok(std::size_t k) const { return pos + k <= n; }
  template <typename T>
  T get() {
    T v;
    std::memcpy(&v, p + pos, sizeof(T));
    pos += sizeof(T);
    return v;
  }
};

std::vector<std::uint8_t> encode_header(const DatasetInfo& info) {
  if (info.description.size() > kMaxDescriptionBytes) throw DatasetError("dataset description too long");
  Out o;
  o.bytes(kFileMagic.data(), 4);
  o.put<std::uint16_t>(kVersion);
  o.put<std::uint16_t>(0);
  o.put<std::uint32_t>(info.dt_us);
  o.put<std::uint32_t>(static_cast<std::uint32_t>(info.description.size()));
  o.bytes(info.description.data(), info.description.size());
  o.put<std::uint32_t>(crc32(o.b));
  return o.b;
}

std::vector<std::uint8_t> encode_record(const Trial& t) {
  if (t.steps.size() > kMaxStepsPerTrial) throw DatasetError("trial has too many steps");
  if (t.meta.reason.size() > 65535) throw DatasetError("discard reason too long");
  Out pl;
  pl.put<std::uint32_t>(t.meta.index);
  pl.put<std::uint64_t>(t.meta.seed);
  pl.put<std::uint8_t>(t.meta.sinusoids);
  pl.put<std::uint8_t>(t.meta.kept ? 1 : 0);
  for (auto m : t.meta.modes) pl.put<std::uint8_t>(static_cast<std::uint8_t>(m));
  pl.put<std::uint8_t>(0);
  pl.put<std::uint16_t>(static_cast<std::uint16_t>(t.meta.reason.size()));
  pl.bytes(t.meta.reason.data(), t.meta.reason.size());
  pl.put<std::uint32_t>(static_cast<std::uint32_t>(t.steps.size()));
  pl.b.reserve(pl.b.size() + t.steps.size() * kValuesPerStep * 8);
  for (const Step& s : t.steps) {
    for (double v : s.command) pl.put(v);
    for (double v : s.joints) pl.put(v);
    for (double v : s.palm) pl.put(v);
  }
  Out r;
  r.b.reserve(pl.b.size() + 12);
  r.bytes(kRecordMagic.data(), 4);
  r.put<std::uint32_t>(static_cast<std::uint32_t>(pl.b.size()));
  r.bytes(pl.b.data(), pl.b.size());
  const std::uint32_t c = crc32(std::span<const std::uint8_t>(r.b).subspan(4));
  r.put<std::uint32_t>(c);
  return r.b;
}

// Decodes a CRC-checked payload; false if it is inconsistent (then the record counts as corrupt).
bool decode_payload(const std::uint8_t* p, std::size_t n, Trial& t) {
  In in{p, n};
  if (!in.ok(kFixedPayload - 4)) return false;
  t.meta.index = in.get<std::uint32_t>();
  t.meta.seed = in.get<std::uint64_t>();
  t.meta.sinusoids = in.get<std::uint8_t>();
  const auto kept = in.get<std::uint8_t>();
  if (kept > 1) return false;
  t.meta.kept = kept == 1;
  for (auto& m : t.meta.modes) {
    const auto v = in.get<std::uint8_t>();
    if (v != static_cast<std::uint8_t>(plan::JointMode::velocity) &&
        v != static_cast<std::uint8_t>(plan::JointMode::torque))
      return false;
    m = static_cast<plan::JointMode>(v);
  }
  (void)in.get<std::uint8_t>();
  const auto rl = in.get<std::uint16_t>();
  if (!in.ok(rl + 4u)) return false;
  t.meta.reason.assign(reinterpret_cast<const char*>(p + in.pos), rl);
  in.pos += rl;
  const auto steps = in.get<std::uint32_t>();
  if (steps > kMaxStepsPerTrial || in.n - in.pos != static_cast<std::size_t>(steps) * kValuesPerStep * 8)
    return false;
  t.steps.resize(steps);
  for (Step& s : t.steps) {
    for (double& v : s.command) v = in.get<double>();
    for (double& v : s.joints) v = in.get<double>();
    for (double& v : s.palm) v = in.get<double>();
  }
  return true;
}

std::vector<std::uint8_t> read_file(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw DatasetError(fmt::format("cannot open dataset {}: {}", path.string(), std::strerror(errno)));
  std::vector<std::uint8_t> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (f.bad()) throw DatasetError(fmt::format("cannot read dataset {}", path.string()));
  return b;
}

void write_all(int fd, const std::vector<std::uint8_t>& b, const std::string& what) {
  std::size_t done = 0;
  while (done < b.size()) {
    const ssize_t w = ::write(fd, b.data() + done, b.size() - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      throw DatasetError(fmt::format("writing {}: {}", what, std::strerror(errno)));
    }
    done += static_cast<std::size_t>(w);
  }
  if (::fsync(fd) != 0) throw DatasetError(fmt::format("fsync {}: {}", what, std::strerror(errno)));
}

struct Parsed {
  DatasetInfo info;
  std::vector<Trial> trials;
  ReadReport report;
};

Parsed parse(const std::vector<std::uint8_t>& b, const std::string& name) {
  Parsed out;
  out.report.file_bytes = b.size();
  In in{b.data(), b.size()};
  if (!in.ok(16) || std::memcmp(b.data(), kFileMagic.data(), 4) != 0)
    throw DatasetError(fmt::format("{}: not a lancio dataset (bad magic or too short)", name));
  in.pos = 4;
  const auto version = in.get<std::uint16_t>();
  if (version != kVersion)
    throw DatasetError(fmt::format("{}: dataset version {} not supported (expected {})", name, version, kVersion));
  (void)in.get<std::uint16_t>();
  out.info.dt_us = in.get<std::uint32_t>();
  const auto dl = in.get<std::uint32_t>();
  if (dl > kMaxDescriptionBytes || !in.ok(dl + 4u))
    throw DatasetError(fmt::format("{}: truncated or corrupt header", name));
  out.info.description.assign(reinterpret_cast<const char*>(b.data() + in.pos), dl);
  in.pos += dl;
  const std::uint32_t want = crc32(std::span<const std::uint8_t>(b.data(), in.pos));
  if (in.get<std::uint32_t>() != want) throw DatasetError(fmt::format("{}: header CRC mismatch", name));
  out.report.valid_bytes = in.pos;

  while (in.pos < in.n) {
    const std::size_t start = in.pos;
    auto stop = [&](const std::string& why) {
      out.report.warning = fmt::format(
          "{}: {} at byte {} ({} trailing bytes dropped); the {} complete trial(s) before it are kept", name, why,
          start, b.size() - start, out.trials.size());
    };
    if (!in.ok(8)) {
      stop("torn record header");
      break;
    }
    if (std::memcmp(b.data() + start, kRecordMagic.data(), 4) != 0) {
      stop("bad record magic");
      break;
    }
    in.pos += 4;
    const auto len = in.get<std::uint32_t>();
    if (len < kFixedPayload || len > kFixedPayload + 65535 + std::size_t{kMaxStepsPerTrial} * kValuesPerStep * 8) {
      stop("impossible record length");
      break;
    }
    if (!in.ok(std::size_t{len} + 4)) {
      stop("torn record (file ends inside it)");
      break;
    }
    const std::uint32_t c = crc32(std::span<const std::uint8_t>(b.data() + start + 4, std::size_t{len} + 4));
    in.pos += len;
    if (in.get<std::uint32_t>() != c) {
      stop("record CRC mismatch");
      break;
    }
    Trial t;
    if (!decode_payload(b.data() + start + 8, len, t)) {
      stop("inconsistent record payload");
      break;
    }
    out.trials.push_back(std::move(t));
    out.report.valid_bytes = in.pos;
  }
  out.report.records = out.trials.size();
  return out;
}

}  // namespace

DatasetReader::DatasetReader(const std::filesystem::path& path) {
  Parsed p = parse(read_file(path), path.string());
  info_ = std::move(p.info);
  report_ = std::move(p.report);
  all_ = std::move(p.trials);
  for (const Trial& t : all_)
    if (t.meta.kept) kept_.push_back(t);
}

DatasetWriter DatasetWriter::create(const std::filesystem::path& path, const DatasetInfo& info, bool overwrite) {
  const int flags = O_WRONLY | O_CREAT | O_CLOEXEC | (overwrite ? O_TRUNC : O_EXCL);
  DatasetWriter w;
  w.fd_ = ::open(path.c_str(), flags, 0644);
  if (w.fd_ < 0) throw DatasetError(fmt::format("cannot create {}: {}", path.string(), std::strerror(errno)));
  w.info_ = info;
  write_all(w.fd_, encode_header(info), path.string());
  return w;
}

DatasetWriter DatasetWriter::resume(const std::filesystem::path& path, ReadReport* report) {
  Parsed p = parse(read_file(path), path.string());
  DatasetWriter w;
  w.fd_ = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (w.fd_ < 0) throw DatasetError(fmt::format("cannot open {}: {}", path.string(), std::strerror(errno)));
  if (p.report.valid_bytes != p.report.file_bytes) {
    if (::ftruncate(w.fd_, static_cast<off_t>(p.report.valid_bytes)) != 0 || ::fsync(w.fd_) != 0)
      throw DatasetError(fmt::format("cannot truncate {}: {}", path.string(), std::strerror(errno)));
    p.report.warning += " (truncated for resume)";
  }
  if (::lseek(w.fd_, static_cast<off_t>(p.report.valid_bytes), SEEK_SET) < 0)
    throw DatasetError(fmt::format("cannot seek {}: {}", path.string(), std::strerror(errno)));
  w.info_ = p.info;
  w.records_ = p.trials.size();
  for (const Trial& t : p.trials) w.indices_.push_back(t.meta.index);
  if (report) *report = p.report;
  return w;
}

DatasetWriter::DatasetWriter(DatasetWriter&& o) noexcept
    : fd_(o.fd_), records_(o.records_), indices_(std::move(o.indices_)), info_(std::move(o.info_)) {
  o.fd_ = -1;
}
DatasetWriter& DatasetWriter::operator=(DatasetWriter&& o) noexcept {
  if (this != &o) {
    close();
    fd_ = o.fd_;
    records_ = o.records_;
    indices_ = std::move(o.indices_);
    info_ = std::move(o.info_);
    o.fd_ = -1;
  }
  return *this;
}
DatasetWriter::~DatasetWriter() { close(); }
void DatasetWriter::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void DatasetWriter::append(const Trial& trial) {
  if (fd_ < 0) throw DatasetError("dataset writer is closed");
  write_all(fd_, encode_record(trial), "dataset record");
  ++records_;
  indices_.push_back(trial.meta.index);
}

void write_dataset(const std::filesystem::path& path, const DatasetInfo& info, const std::vector<Trial>& trials) {
  DatasetWriter w = DatasetWriter::create(path, info, true);
  for (const Trial& t : trials) w.append(t);
}

Split split(const std::vector<Trial>& trials, double ratio, std::uint64_t seed) {
  if (!(ratio > 0.0 && ratio < 1.0)) throw DatasetError("split ratio must be in (0, 1)");
  const std::size_t n = trials.size();
  std::vector<std::size_t> perm(n);
  for (std::size_t i = 0; i < n; ++i) perm[i] = i;
  std::mt19937_64 rng(seed);
  for (std::size_t i = n; i > 1; --i) {  // Fisher-Yates with our own draw (std::shuffle is not portable)
    const std::size_t j = static_cast<std::size_t>(rng() % i);
    std::swap(perm[i - 1], perm[j]);
  }
  auto ntrain = static_cast<std::size_t>(std::llround(ratio * static_cast<double>(n)));
  if (n >= 2) ntrain = std::clamp<std::size_t>(ntrain, 1, n - 1);
  std::vector<bool> in_train(n, false);
  for (std::size_t i = 0; i < ntrain && i < n; ++i) in_train[perm[i]] = true;
  Split s;
  for (std::size_t i = 0; i < n; ++i) (in_train[i] ? s.train : s.test).push_back(trials[i]);
  return s;
}

void export_csv(const std::vector<Trial>& trials, std::uint32_t dt_us, std::ostream& out) {
  out << "trial,index,step,t,kept";
  for (int j = 0; j < robot::kArmJoints; ++j) out << ",u" << j;
  for (int j = 0; j < robot::kArmJoints; ++j) out << ",q" << j;
  out << ",x,y,z\n";
  const double dt = dt_us * 1e-6;
  for (std::size_t i = 0; i < trials.size(); ++i) {
    const Trial& t = trials[i];
    for (std::size_t k = 0; k < t.steps.size(); ++k) {
      const Step& s = t.steps[k];
      std::string line = fmt::format("{},{},{},{:.3f},{}", i, t.meta.index, k, static_cast<double>(k) * dt,
                                     t.meta.kept ? 1 : 0);
      for (double v : s.command) line += fmt::format(",{:.17g}", v);
      for (double v : s.joints) line += fmt::format(",{:.17g}", v);
      for (double v : s.palm) line += fmt::format(",{:.17g}", v);
      out << line << '\n';
    }
  }
}

Summary summarise(const std::vector<Trial>& all) {
  Summary s;
  s.palm_min.fill(INFINITY);
  s.palm_max.fill(-INFINITY);
  s.command_min.fill(INFINITY);
  s.command_max.fill(-INFINITY);
  std::map<std::string, std::size_t> reasons;
  for (const Trial& t : all) {
    if (!t.meta.kept) {
      ++s.discarded;
      ++reasons[t.meta.reason.empty() ? std::string("(none)") : t.meta.reason];
      continue;
    }
    ++s.kept;
    s.steps_kept += t.steps.size();
    for (const Step& st : t.steps) {
      for (int a = 0; a < kOutputs; ++a) {
        s.palm_min[a] = std::min(s.palm_min[a], st.palm[a]);
        s.palm_max[a] = std::max(s.palm_max[a], st.palm[a]);
      }
      for (int j = 0; j < robot::kArmJoints; ++j) {
        s.command_min[j] = std::min(s.command_min[j], st.command[j]);
        s.command_max[j] = std::max(s.command_max[j], st.command[j]);
      }
    }
  }
  s.discard_reasons.assign(reasons.begin(), reasons.end());
  return s;
}

int cli_info(const std::filesystem::path& file, bool json, std::ostream& out, std::ostream& err) {
  try {
    DatasetReader r(file);
    const Summary s = summarise(r.all_trials());
    if (!r.report().warning.empty()) err << "warning: " << r.report().warning << '\n';
    if (json) {
      nlohmann::json j;
      j["file"] = file.string();
      j["version"] = kVersion;
      j["dt_us"] = r.info().dt_us;
      j["description"] = r.info().description;
      j["records"] = r.all_trials().size();
      j["kept"] = s.kept;
      j["discarded"] = s.discarded;
      j["steps_kept"] = s.steps_kept;
      j["discard_reasons"] = nlohmann::json::object();
      for (const auto& [k, v] : s.discard_reasons) j["discard_reasons"][k] = v;
      if (s.kept > 0) {
        j["palm_min"] = s.palm_min;
        j["palm_max"] = s.palm_max;
        j["command_min"] = s.command_min;
        j["command_max"] = s.command_max;
      }
      j["file_bytes"] = r.report().file_bytes;
      j["valid_bytes"] = r.report().valid_bytes;
      j["dropped_bytes"] = r.report().dropped_bytes();
      j["warning"] = r.report().warning;
      nlohmann::json trials = nlohmann::json::array();
      for (const Trial& t : r.all_trials()) {
        nlohmann::json tj;
        tj["index"] = t.meta.index;
        tj["seed"] = t.meta.seed;
        tj["sinusoids"] = t.meta.sinusoids;
        tj["kept"] = t.meta.kept;
        if (!t.meta.kept) tj["reason"] = t.meta.reason;
        tj["steps"] = t.steps.size();
        std::string modes;
        for (auto m : t.meta.modes) modes += m == plan::JointMode::torque ? 'T' : 'V';
        tj["modes"] = modes;
        trials.push_back(tj);
      }
      j["trials"] = trials;
      out << j.dump(2) << '\n';
    } else {
      out << fmt::format("{}: lancio dataset v{}, dt {} us\n", file.string(), kVersion, r.info().dt_us);
      if (!r.info().description.empty()) out << "description: " << r.info().description << '\n';
      out << fmt::format("trials: {} kept, {} discarded ({} kept steps, {:.1f} s)\n", s.kept, s.discarded,
                         s.steps_kept, static_cast<double>(s.steps_kept) * r.info().dt_us * 1e-6);
      for (const auto& [k, v] : s.discard_reasons) out << fmt::format("  discarded ({}): {}\n", k, v);
      if (s.kept > 0)
        out << fmt::format("palm range: x [{:.4f}, {:.4f}] y [{:.4f}, {:.4f}] z [{:.4f}, {:.4f}] m\n", s.palm_min[0],
                           s.palm_max[0], s.palm_min[1], s.palm_max[1], s.palm_min[2], s.palm_max[2]);
      out << fmt::format("bytes: {} ({} valid)\n", r.report().file_bytes, r.report().valid_bytes);
    }
    return 0;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return 1;
  }
}

int cli_export_csv(const std::filesystem::path& file, const std::filesystem::path& csv, std::ostream& out,
                   std::ostream& err) {
  try {
    DatasetReader r(file);
    if (!r.report().warning.empty()) err << "warning: " << r.report().warning << '\n';
    std::ofstream f(csv);
    if (!f) throw DatasetError(fmt::format("cannot write {}", csv.string()));
    export_csv(r.all_trials(), r.info().dt_us, f);
    f.close();
    if (!f) throw DatasetError(fmt::format("error writing {}", csv.string()));
    out << fmt::format("wrote {} ({} trials)\n", csv.string(), r.all_trials().size());
    return 0;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return 1;
  }
}

int cli_split(const std::filesystem::path& file, const std::filesystem::path& train,
              const std::filesystem::path& test, double ratio, std::uint64_t seed, std::ostream& out,
              std::ostream& err) {
  try {
    DatasetReader r(file);
    if (!r.report().warning.empty()) err << "warning: " << r.report().warning << '\n';
    const Split s = split(r.trials(), ratio, seed);
    DatasetInfo info = r.info();
    write_dataset(train, info, s.train);
    write_dataset(test, info, s.test);
    out << fmt::format("split {} kept trials (seed {}, ratio {}): {} -> {}, {} -> {}\n", r.trials().size(), seed,
                       ratio, s.train.size(), train.string(), s.test.size(), test.string());
    return 0;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return 1;
  }
}

}  // namespace lancio::dataset

namespace lancio::dataset {

int cli_merge(const std::vector<std::string>& inputs, const std::filesystem::path& out_path, std::ostream& out,
              std::ostream& err) {
  try {
    if (std::filesystem::exists(out_path))
      throw DatasetError(out_path.string() + ": exists (merge writes a new file; nothing was changed)");
    std::vector<Trial> all;
    DatasetInfo info;
    nlohmann::json inputs_json = nlohmann::json::array();
    std::size_t kept = 0;
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      DatasetReader r(inputs[i]);
      if (!r.report().warning.empty()) err << "warning: " << inputs[i] << ": " << r.report().warning << '\n';
      if (i == 0) info.dt_us = r.info().dt_us;
      if (r.info().dt_us != info.dt_us)
        throw DatasetError(fmt::format("{}: step {} us differs from {}'s {} us", inputs[i], r.info().dt_us,
                                       inputs[0], info.dt_us));
      inputs_json.push_back({{"file", inputs[i]}, {"trials", r.all_trials().size()}, {"description", r.info().description}});
      all.insert(all.end(), r.all_trials().begin(), r.all_trials().end());
      kept += r.trials().size();
    }
    info.description = nlohmann::json{{"source", "lancio dataset merge"}, {"inputs", inputs_json}}.dump();
    write_dataset(out_path, info, all);
    out << fmt::format("merged {} datasets: {} trials ({} kept) -> {}\n", inputs.size(), all.size(), kept,
                       out_path.string());
    return 0;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return 1;
  }
}

}  // namespace lancio::dataset
