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
constexpr std::array<char, 4> kRecordMagicV1 = {'T', 'R', 'L', '1'};
constexpr std::array<char, 4> kRecordMagicV2 = {'T', 'R', 'L', '2'};
constexpr std::size_t kHeaderV1 = 8;   // magic, payload_len
constexpr std::size_t kHeaderV2 = 12;  // magic, payload_len, header CRC
constexpr std::size_t kValuesPerStep = 2 * robot::kArmJoints + kOutputs;
constexpr std::size_t kFixedPayload =
    4 + 8 + 1 + 1 + robot::kArmJoints + 1 + 2 + 4;  // before reason/steps: see header
constexpr std::size_t kMaxPayload =
    kFixedPayload + 65535 + std::size_t{kMaxStepsPerTrial} * kValuesPerStep * 8;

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
  o.put<std::uint16_t>(kVersion);  // new files are always written in the current version
  o.put<std::uint16_t>(0);
  o.put<std::uint32_t>(info.dt_us);
  o.put<std::uint32_t>(static_cast<std::uint32_t>(info.description.size()));
  o.bytes(info.description.data(), info.description.size());
  o.put<std::uint32_t>(crc32(o.b));
  return o.b;
}

std::vector<std::uint8_t> encode_record(const Trial& t, std::uint16_t version) {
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
  r.b.reserve(pl.b.size() + 16);
  if (version == 1) {
    r.bytes(kRecordMagicV1.data(), 4);
    r.put<std::uint32_t>(static_cast<std::uint32_t>(pl.b.size()));
    r.bytes(pl.b.data(), pl.b.size());
    r.put<std::uint32_t>(crc32(std::span<const std::uint8_t>(r.b).subspan(4)));
    return r.b;
  }
  r.bytes(kRecordMagicV2.data(), 4);
  r.put<std::uint32_t>(static_cast<std::uint32_t>(pl.b.size()));
  r.put<std::uint32_t>(crc32(r.b));
  r.bytes(pl.b.data(), pl.b.size());
  r.put<std::uint32_t>(crc32(pl.b));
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

// Writes bytes to a new file (refuses to replace one) and fsyncs it.
void save_bytes(const std::filesystem::path& path, std::span<const std::uint8_t> bytes) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw DatasetError(fmt::format("cannot create {}: {}", path.string(), std::strerror(errno)));
  try {
    write_all(fd, std::vector<std::uint8_t>(bytes.begin(), bytes.end()), path.string());
  } catch (...) {
    ::close(fd);
    throw;
  }
  ::close(fd);
}

// Makes a new, renamed or removed directory entry durable. Best effort: a directory that cannot be opened is
// left.
void sync_directory_of(const std::filesystem::path& file) {
  const std::filesystem::path dir = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  if (const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dfd >= 0) {
    (void)::fsync(dfd);
    ::close(dfd);
  }
}

struct Parsed {
  DatasetInfo info;
  std::vector<Trial> trials;
  std::vector<std::pair<std::uint64_t, std::uint64_t>> extents;  // [offset, end) of each readable record
  std::uint64_t header_bytes = 0;
  ReadReport report;
};

// The records of one format version: how to recognise, check and bound one at an offset.
class RecordScanner {
 public:
  RecordScanner(const std::vector<std::uint8_t>& b, std::uint16_t version) : b_(b), v2_(version >= 2) {}

  enum class Kind { good, bad, torn, none };
  struct Result {
    Kind kind = Kind::none;
    std::uint64_t end = 0;  // good / bad: the end of the record (bad: only when its extent is known, else 0)
    const char* why = "";
  };

  // What is at offset p (p < file size).
  Result at(std::size_t p, Trial& t) const {
    const std::size_t left = b_.size() - p;
    const std::size_t header = v2_ ? kHeaderV2 : kHeaderV1;
    if (left < header) {
      // Too short for a header: the start of a record cut short, or not a record at all.
      const std::size_t k = std::min<std::size_t>(left, 4);
      return {std::memcmp(b_.data() + p, magic(), k) == 0 ? Kind::torn : Kind::none, 0, "torn record header"};
    }
    if (std::memcmp(b_.data() + p, magic(), 4) != 0) return {Kind::none, 0, "bad record magic"};
    std::uint32_t len = 0;
    std::memcpy(&len, b_.data() + p + 4, 4);
    if (v2_) {
      std::uint32_t hcrc = 0;
      std::memcpy(&hcrc, b_.data() + p + 8, 4);
      if (hcrc != crc32(std::span<const std::uint8_t>(b_.data() + p, 8)))
        return {Kind::none, 0, "record header CRC mismatch"};
      if (len < kFixedPayload || len > kMaxPayload) return {Kind::none, 0, "impossible record length"};
      const std::uint64_t end = p + kHeaderV2 + std::uint64_t{len} + 4;
      if (end > b_.size()) return {Kind::torn, 0, "torn record (the file ends inside it)"};
      std::uint32_t pcrc = 0;
      std::memcpy(&pcrc, b_.data() + end - 4, 4);
      if (pcrc != crc32(std::span<const std::uint8_t>(b_.data() + p + kHeaderV2, len)))
        return {Kind::bad, end, "record payload CRC mismatch"};
      if (!decode_payload(b_.data() + p + kHeaderV2, len, t))
        return {Kind::bad, end, "inconsistent record payload"};
      return {Kind::good, end, ""};
    }
    // Version 1: the length is only covered by the CRC at the record's end.
    if (len < kFixedPayload || len > kMaxPayload) return {Kind::none, 0, "impossible record length"};
    const std::uint64_t end = p + kHeaderV1 + std::uint64_t{len} + 4;
    if (end > b_.size()) return {Kind::torn, 0, "torn record (the file ends inside it)"};
    std::uint32_t c = 0;
    std::memcpy(&c, b_.data() + end - 4, 4);
    if (c != crc32(std::span<const std::uint8_t>(b_.data() + p + 4, std::size_t{len} + 4)))
      return {Kind::none, 0, "record CRC mismatch"};
    if (!decode_payload(b_.data() + p + kHeaderV1, len, t))
      return {Kind::none, 0, "inconsistent record payload"};
    return {Kind::good, end, ""};
  }

  // The place to resynchronise after a bad stretch at p: the first later offset where a record starts whose
  // start is proven (version 2: a valid header check; version 1: a whole valid record); the file size if
  // none.
  std::size_t next_record(std::size_t p) const {
    const auto* m = reinterpret_cast<const std::uint8_t*>(magic());
    for (auto it = b_.begin() + static_cast<std::ptrdiff_t>(p) + 1;;) {
      it = std::search(it, b_.end(), m, m + 4);
      if (it == b_.end()) break;
      const auto q = static_cast<std::size_t>(it - b_.begin());
      Trial scratch;
      const Result r = at(q, scratch);
      const bool proven = v2_ ? r.kind == Kind::good || r.kind == Kind::bad ||
                                    (r.kind == Kind::torn && b_.size() - q >= kHeaderV2)
                              : r.kind == Kind::good;
      if (proven) return q;
      ++it;
    }
    return b_.size();
  }

 private:
  const char* magic() const { return v2_ ? kRecordMagicV2.data() : kRecordMagicV1.data(); }
  const std::vector<std::uint8_t>& b_;
  bool v2_;
};

Parsed parse(const std::vector<std::uint8_t>& b, const std::string& name) {
  Parsed out;
  out.report.file_bytes = b.size();
  In in{b.data(), b.size()};
  if (!in.ok(16) || std::memcmp(b.data(), kFileMagic.data(), 4) != 0)
    throw DatasetError(fmt::format("{}: not a lancio dataset (bad magic or too short)", name));
  in.pos = 4;
  const auto version = in.get<std::uint16_t>();
  if (version < kOldestVersion || version > kVersion)
    throw DatasetError(fmt::format(
        "{}: dataset version {} not supported (this lancio reads versions {} to {}{})", name, version,
        kOldestVersion, kVersion, version > kVersion ? "; a newer lancio wrote it" : ""));
  out.report.version = version;
  (void)in.get<std::uint16_t>();
  out.info.dt_us = in.get<std::uint32_t>();
  const auto dl = in.get<std::uint32_t>();
  if (dl > kMaxDescriptionBytes || !in.ok(dl + 4u))
    throw DatasetError(fmt::format("{}: truncated or corrupt header", name));
  out.info.description.assign(reinterpret_cast<const char*>(b.data() + in.pos), dl);
  in.pos += dl;
  const std::uint32_t want = crc32(std::span<const std::uint8_t>(b.data(), in.pos));
  if (in.get<std::uint32_t>() != want)
    throw DatasetError(
        fmt::format("{}: header CRC mismatch (the file header is damaged: its step and description "
                    "cannot be trusted; nothing was changed)",
                    name));
  out.header_bytes = in.pos;
  out.report.valid_bytes = in.pos;

  const RecordScanner scan(b, version);
  std::size_t p = in.pos;
  while (p < b.size()) {
    Trial t;
    const RecordScanner::Result r = scan.at(p, t);
    if (r.kind == RecordScanner::Kind::good) {
      out.trials.push_back(std::move(t));
      out.extents.emplace_back(p, r.end);
      out.report.valid_bytes = r.end;
      p = r.end;
      continue;
    }
    // Unreadable: skip to the end of the record if its checked header says where, else to the next record.
    const std::size_t next = r.kind == RecordScanner::Kind::bad ? r.end : scan.next_record(p);
    if (r.kind == RecordScanner::Kind::torn && next == b.size()) {  // nothing readable after it: a torn tail
      out.report.torn_bytes = b.size() - p;
      break;
    }
    out.report.skipped.push_back(
        {p, next - p, r.kind == RecordScanner::Kind::torn ? "record length beyond a later record" : r.why});
    p = next;
  }
  out.report.records = out.trials.size();
  out.report.warning = describe_problems(out.report, name);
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

std::uint64_t ReadReport::skipped_bytes() const {
  std::uint64_t n = 0;
  for (const SkippedRecord& r : skipped) n += r.bytes;
  return n;
}

std::string describe_problems(const ReadReport& r, const std::string& file) {
  std::string s;
  if (!r.skipped.empty()) {
    s += fmt::format(
        "WARNING: {}: {} unreadable record(s) skipped ({} bytes): the trials in them are missing; {} "
        "readable record(s) kept\n",
        file, r.skipped.size(), r.skipped_bytes(), r.records);
    constexpr std::size_t kListed = 20;
    for (std::size_t i = 0; i < r.skipped.size() && i < kListed; ++i)
      s += fmt::format("WARNING:   at byte {}, {} bytes: {}\n", r.skipped[i].offset, r.skipped[i].bytes,
                       r.skipped[i].why);
    if (r.skipped.size() > kListed)
      s += fmt::format("WARNING:   ... and {} more\n", r.skipped.size() - kListed);
    s += fmt::format("WARNING:   the file is left as it is; `lancio dataset repair {}` moves them aside\n",
                     file);
  }
  if (r.torn_bytes > 0)
    s += fmt::format(
        "warning: {}: the last record is torn ({} bytes at byte {}: a write cut short, e.g. by a crash); "
        "it is ignored, and `lancio babble --resume` cuts it\n",
        file, r.torn_bytes, r.file_bytes - r.torn_bytes);
  return s;
}

DatasetWriter DatasetWriter::create(const std::filesystem::path& path, const DatasetInfo& info,
                                    bool overwrite) {
  // The header goes to a temporary file that is then linked (or renamed) into place: a crash never leaves
  // PATH without a whole header (which neither a new session nor --resume could use).
  const std::filesystem::path tmp = path.string() + fmt::format(".creating-{}", ::getpid());
  DatasetWriter w;
  w.fd_ = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (w.fd_ < 0) throw DatasetError(fmt::format("cannot create {}: {}", tmp.string(), std::strerror(errno)));
  w.info_ = info;
  try {
    write_all(w.fd_, encode_header(info), path.string());
    if (overwrite ? ::rename(tmp.c_str(), path.c_str()) != 0 : ::link(tmp.c_str(), path.c_str()) != 0)
      throw DatasetError(fmt::format("cannot create {}: {}", path.string(), std::strerror(errno)));
  } catch (...) {
    ::unlink(tmp.c_str());
    throw;
  }
  if (!overwrite) ::unlink(tmp.c_str());
  sync_directory_of(path);
  return w;
}

DatasetWriter DatasetWriter::resume(const std::filesystem::path& path, ReadReport* report) {
  const std::vector<std::uint8_t> bytes = read_file(path);
  Parsed p = parse(bytes, path.string());
  DatasetWriter w;
  w.fd_ = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (w.fd_ < 0) throw DatasetError(fmt::format("cannot open {}: {}", path.string(), std::strerror(errno)));
  const std::uint64_t append_at = p.report.file_bytes - p.report.torn_bytes;
  if (p.report.torn_bytes > 0) {
    if (p.report.version == 1) {
      // Version 1 cannot prove the record torn (its length is unchecked): keep the bytes before cutting them.
      const std::filesystem::path aside = path.string() + fmt::format(".torn-at-{}", append_at);
      save_bytes(aside, std::span<const std::uint8_t>(bytes).subspan(append_at));
      p.report.warning +=
          fmt::format("warning: {}: the cut bytes were saved to {}\n", path.string(), aside.string());
    }
    if (::ftruncate(w.fd_, static_cast<off_t>(append_at)) != 0 || ::fsync(w.fd_) != 0)
      throw DatasetError(fmt::format("cannot truncate {}: {}", path.string(), std::strerror(errno)));
    p.report.warning += fmt::format("warning: {}: the torn last record was cut for resume ({} bytes)\n",
                                    path.string(), p.report.torn_bytes);
  }
  if (::lseek(w.fd_, static_cast<off_t>(append_at), SEEK_SET) < 0)
    throw DatasetError(fmt::format("cannot seek {}: {}", path.string(), std::strerror(errno)));
  w.info_ = p.info;
  w.version_ = p.report.version;
  w.records_ = p.trials.size();
  for (const Trial& t : p.trials) w.indices_.push_back(t.meta.index);
  if (report) *report = p.report;
  return w;
}

DatasetWriter::DatasetWriter(DatasetWriter&& o) noexcept
    : fd_(o.fd_),
      records_(o.records_),
      indices_(std::move(o.indices_)),
      info_(std::move(o.info_)),
      version_(o.version_) {
  o.fd_ = -1;
}
DatasetWriter& DatasetWriter::operator=(DatasetWriter&& o) noexcept {
  if (this != &o) {
    close();
    fd_ = o.fd_;
    records_ = o.records_;
    indices_ = std::move(o.indices_);
    info_ = std::move(o.info_);
    version_ = o.version_;
    o.fd_ = -1;
  }
  return *this;
}
DatasetWriter::~DatasetWriter() {
  close();
}
void DatasetWriter::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void DatasetWriter::append(const Trial& trial) {
  if (fd_ < 0) throw DatasetError("dataset writer is closed");
  write_all(fd_, encode_record(trial, version_), "dataset record");
  ++records_;
  indices_.push_back(trial.meta.index);
}

DatasetFollower::DatasetFollower(std::filesystem::path path) : path_(std::move(path)) {}

std::vector<Trial> DatasetFollower::poll() {
  std::vector<Trial> out;
  const int fd = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return out;  // not created yet
    throw DatasetError(fmt::format("cannot open dataset {}: {}", path_.string(), std::strerror(errno)));
  }
  std::vector<std::uint8_t> b;
  std::uint8_t chunk[1 << 16];
  for (off_t at = static_cast<off_t>(offset_);;) {
    const ssize_t n = ::pread(fd, chunk, sizeof chunk, at);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int e = errno;
      ::close(fd);
      throw DatasetError(fmt::format("reading dataset {}: {}", path_.string(), std::strerror(e)));
    }
    if (n == 0) break;
    b.insert(b.end(), chunk, chunk + n);
    at += n;
  }
  ::close(fd);
  std::size_t p = 0;
  if (!header_read_) {
    if (b.size() < 16) return out;
    std::uint32_t dl = 0;
    std::memcpy(&dl, b.data() + 12, 4);
    if (std::memcmp(b.data(), kFileMagic.data(), 4) != 0 || dl > kMaxDescriptionBytes)
      throw DatasetError(fmt::format("{}: not a lancio dataset (bad magic or header)", path_.string()));
    const std::size_t header = 16 + std::size_t{dl} + 4;
    if (b.size() < header) return out;
    const Parsed h =
        parse(std::vector<std::uint8_t>(b.begin(), b.begin() + static_cast<std::ptrdiff_t>(header)),
              path_.string());
    info_ = h.info;
    version_ = h.report.version;
    header_read_ = true;
    p = header;
  }
  const RecordScanner scan(b, version_);
  while (p < b.size()) {
    Trial t;
    const RecordScanner::Result r = scan.at(p, t);
    if (r.kind != RecordScanner::Kind::good) break;
    out.push_back(std::move(t));
    p = r.end;
  }
  offset_ += p;
  return out;
}

void write_dataset(const std::filesystem::path& path, const DatasetInfo& info,
                   const std::vector<Trial>& trials) {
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

host::ExitCode cli_info(const std::filesystem::path& file, bool json, std::ostream& out, std::ostream& err,
                        bool allow_skipped) {
  try {
    DatasetReader r(file);
    const Summary s = summarise(r.all_trials());
    const ReadReport& rep = r.report();
    err << rep.warning;
    if (json) {
      nlohmann::json j;
      j["file"] = file.string();
      j["version"] = rep.version;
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
      j["file_bytes"] = rep.file_bytes;
      j["valid_bytes"] = rep.valid_bytes;
      j["dropped_bytes"] = rep.dropped_bytes();
      j["skipped_records"] = rep.skipped.size();
      j["skipped_bytes"] = rep.skipped_bytes();
      nlohmann::json skipped = nlohmann::json::array();
      for (const SkippedRecord& k : rep.skipped)
        skipped.push_back({{"offset", k.offset}, {"bytes", k.bytes}, {"why", k.why}});
      j["skipped"] = skipped;
      j["torn_bytes"] = rep.torn_bytes;
      j["warning"] = rep.warning;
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
      out << fmt::format("{}: lancio dataset v{}, dt {} us\n", file.string(), rep.version, r.info().dt_us);
      if (!r.info().description.empty()) out << "description: " << r.info().description << '\n';
      out << fmt::format("trials: {} kept, {} discarded ({} kept steps, {:.1f} s)\n", s.kept, s.discarded,
                         s.steps_kept, static_cast<double>(s.steps_kept) * r.info().dt_us * 1e-6);
      for (const auto& [k, v] : s.discard_reasons) out << fmt::format("  discarded ({}): {}\n", k, v);
      if (s.kept > 0)
        out << fmt::format("palm range: x [{:.4f}, {:.4f}] y [{:.4f}, {:.4f}] z [{:.4f}, {:.4f}] m\n",
                           s.palm_min[0], s.palm_max[0], s.palm_min[1], s.palm_max[1], s.palm_min[2],
                           s.palm_max[2]);
      out << fmt::format("records: {} readable, {} unreadable ({} bytes skipped), torn tail {} bytes\n",
                         r.all_trials().size(), rep.skipped.size(), rep.skipped_bytes(), rep.torn_bytes);
      out << fmt::format("bytes: {} ({} valid)\n", rep.file_bytes, rep.valid_bytes);
    }
    if (!rep.skipped.empty() && !allow_skipped) {
      err << fmt::format(
          "error: {}: {} unreadable record(s): the dataset holds fewer trials than were recorded "
          "(--allow-skipped accepts that)\n",
          file.string(), rep.skipped.size());
      return host::ExitCode::refused;
    }
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

host::ExitCode cli_repair(const std::filesystem::path& file, std::ostream& out, std::ostream& err) {
  try {
    const std::vector<std::uint8_t> bytes = read_file(file);
    const Parsed p = parse(bytes, file.string());
    const ReadReport& rep = p.report;
    if (rep.skipped.empty() && rep.torn_bytes == 0) {
      out << fmt::format("{}: nothing to repair ({} readable records)\n", file.string(), rep.records);
      return host::ExitCode::ok;
    }
    err << rep.warning;
    // The bad stretches first, each to its own new file: if anything fails from here on, FILE is unchanged.
    std::vector<std::pair<std::uint64_t, std::uint64_t>> bad;
    for (const SkippedRecord& k : rep.skipped) bad.emplace_back(k.offset, k.bytes);
    if (rep.torn_bytes > 0) bad.emplace_back(rep.file_bytes - rep.torn_bytes, rep.torn_bytes);
    for (const auto& [offset, n] : bad) {
      const std::filesystem::path aside = file.string() + fmt::format(".unreadable-at-{}", offset);
      save_bytes(aside, std::span<const std::uint8_t>(bytes).subspan(offset, n));
      out << fmt::format("moved {} bytes at byte {} to {}\n", n, offset, aside.string());
    }
    // The header and every readable record, byte for byte, into a new file that then replaces FILE.
    std::vector<std::uint8_t> clean(bytes.begin(),
                                    bytes.begin() + static_cast<std::ptrdiff_t>(p.header_bytes));
    for (const auto& [from, to] : p.extents)
      clean.insert(clean.end(), bytes.begin() + static_cast<std::ptrdiff_t>(from),
                   bytes.begin() + static_cast<std::ptrdiff_t>(to));
    const std::filesystem::path tmp = file.string() + ".repair-tmp";
    std::filesystem::remove(tmp);
    save_bytes(tmp, clean);
    std::filesystem::rename(tmp, file);
    sync_directory_of(file);
    out << fmt::format("{}: {} readable records kept, {} bytes moved aside\n", file.string(), rep.records,
                       rep.dropped_bytes());
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

host::ExitCode cli_export_csv(const std::filesystem::path& file, const std::filesystem::path& csv,
                              std::ostream& out, std::ostream& err) {
  try {
    DatasetReader r(file);
    err << r.report().warning;
    std::ofstream f(csv);
    if (!f) throw DatasetError(fmt::format("cannot write {}", csv.string()));
    export_csv(r.all_trials(), r.info().dt_us, f);
    f.close();
    if (!f) throw DatasetError(fmt::format("error writing {}", csv.string()));
    out << fmt::format("wrote {} ({} trials)\n", csv.string(), r.all_trials().size());
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

host::ExitCode cli_split(const std::filesystem::path& file, const std::filesystem::path& train,
                         const std::filesystem::path& test, double ratio, std::uint64_t seed,
                         std::ostream& out, std::ostream& err) {
  try {
    DatasetReader r(file);
    err << r.report().warning;
    if (r.trials().size() < 2)
      throw DatasetError(fmt::format("{}: {} readable kept trial(s): a split needs at least 2 (one per part)",
                                     file.string(), r.trials().size()));
    const Split s = split(r.trials(), ratio, seed);
    DatasetInfo info = r.info();
    write_dataset(train, info, s.train);
    write_dataset(test, info, s.test);
    out << fmt::format("split {} kept trials (seed {}, ratio {}): {} -> {}, {} -> {}\n", r.trials().size(),
                       seed, ratio, s.train.size(), train.string(), s.test.size(), test.string());
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

}  // namespace lancio::dataset

namespace lancio::dataset {

host::ExitCode cli_merge(const std::vector<std::string>& inputs, const std::filesystem::path& out_path,
                         std::ostream& out, std::ostream& err) {
  try {
    if (std::filesystem::exists(out_path))
      throw DatasetError(out_path.string() + ": exists (merge writes a new file; nothing was changed)");
    std::vector<Trial> all;
    DatasetInfo info;
    nlohmann::json inputs_json = nlohmann::json::array();
    std::size_t kept = 0;
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      DatasetReader r(inputs[i]);
      err << r.report().warning;
      if (i == 0) info.dt_us = r.info().dt_us;
      if (r.info().dt_us != info.dt_us)
        throw DatasetError(fmt::format("{}: step {} us differs from {}'s {} us", inputs[i], r.info().dt_us,
                                       inputs[0], info.dt_us));
      inputs_json.push_back(
          {{"file", inputs[i]}, {"trials", r.all_trials().size()}, {"description", r.info().description}});
      all.insert(all.end(), r.all_trials().begin(), r.all_trials().end());
      kept += r.trials().size();
    }
    info.description = nlohmann::json{{"source", "lancio dataset merge"}, {"inputs", inputs_json}}.dump();
    write_dataset(out_path, info, all);
    out << fmt::format("merged {} datasets: {} trials ({} kept) -> {}\n", inputs.size(), all.size(), kept,
                       out_path.string());
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

}  // namespace lancio::dataset
