#pragma once
// Babbling datasets (docs/design.md "Dataset file (LNCD)"): trials of (command, joint positions,
// palm) at the model step (10 ms), appended trial by trial, crash-safe and resumable, exportable to CSV.
//
// Time alignment of a trial with N steps (the same convention as the plan and the NARX kernel):
//   steps[k].command  u(k): applied during tick k, i.e. over [t_k, t_k + dt) (deg/s or Nm, per meta.modes);
//   steps[k].joints   q(k): the arm's 7 joint positions (deg) measured at t_k, when u(k) starts;
//   steps[k].palm     y(k): the palm centre (m, world frame) measured at t_k.
// So y(k+1) is the first palm u(k) influenced; a forward model predicts steps[k+1].palm from steps[<=k].
// steps[0] is the setup posture (the trial start) and steps[0].command the first command.
//
// Both kept and discarded trials can be stored: a discarded trial (interrupted for leaving the safety zone
// or nearing a joint limit) has meta.kept = false, a reason, and the steps recorded up to the interruption.
// DatasetReader::trials() returns the kept trials only (what training and evaluation use); all_trials()
// returns every record.
//
// File format (little-endian), version 2 (version 1 files are read and resumed too):
//   header: magic "LNCD" | version u16 (2) | reserved u16 (0) | dt_us u32 | description_len u32 |
//           description bytes (UTF-8, free text, typically JSON: profile, babbling parameters) |
//           CRC-32 u32 of every header byte before it.
//   then records, one per trial, each written with one write() and fsync()ed:
//           magic "TRL2" | payload_len u32 | CRC-32 u32 of (magic, payload_len) | payload | CRC-32 u32 of
//           payload
//   payload: index u32 | seed u64 | sinusoids u8 | kept u8 | modes u8[7] (plan::JointMode bytes) |
//            reserved u8 | reason_len u16 | reason bytes | steps u32 | steps x 17 f64
//            (command[7], joints[7], palm[3] per step).
//   Version 1 records: magic "TRL1" | payload_len u32 | payload | CRC-32 u32 of (payload_len, payload);
//   without a check of the length alone, a torn last record cannot be told from a complete one with a damaged
//   length.
//
// Every record is checked on its own. A reader skips a bad one and resynchronises on the next good record
// (the next record magic with a valid header check), so one damaged record costs that record only:
//   - skipped: a stretch that is not a readable record (bad magic, header check, payload CRC, inconsistent
//     payload). It stays in the file as it is; ReadReport::skipped says where, how long and why.
//   - torn: the last record is incomplete (its checked header says it is longer than what the file holds):
//     a write cut short by a crash. DatasetWriter::resume() cuts it (and only it) before appending.
// A bad file header is an error (DatasetError): without it the step and the description are unknown.
#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <stdexcept>
#include <string>
#include <vector>

#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/exit_code.hpp"

namespace lancio::dataset {

inline constexpr int kOutputs = 3;                  // palm xyz
inline constexpr std::uint16_t kVersion = 2;        // what the writer creates
inline constexpr std::uint16_t kOldestVersion = 1;  // the oldest it reads and resumes
inline constexpr std::uint32_t kDefaultDtUs = 10000;
inline constexpr std::uint32_t kMaxStepsPerTrial = 1u << 20;     // sanity bound on a record
inline constexpr std::uint32_t kMaxDescriptionBytes = 1u << 20;  // sanity bound on the header

using Vec7 = robot::PerArmJoint<double>;
using Vec3 = std::array<double, kOutputs>;

// Thrown for a file that cannot be opened/created, a bad header, or an I/O failure while writing.
struct DatasetError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct Step {
  Vec7 command{};  // u(k): deg/s (velocity joints) or Nm (torque joints), applied during tick k
  Vec7 joints{};   // q(k): deg, measured at the start of tick k
  Vec3 palm{};     // y(k): m, world frame, measured at the start of tick k
};

struct TrialMeta {
  std::uint32_t index = 0;     // trial number in the babbling session (0-based)
  std::uint64_t seed = 0;      // seed of the trial's random references
  std::uint8_t sinusoids = 0;  // sinusoids per joint reference (1..5 in the thesis)
  robot::PerArmJoint<plan::JointMode> modes{};
  bool kept = true;
  std::string reason;  // why a discarded trial was interrupted (empty when kept)
  TrialMeta() { modes.fill(plan::JointMode::velocity); }
};

struct Trial {
  TrialMeta meta;
  std::vector<Step> steps;
};

struct DatasetInfo {
  std::uint32_t dt_us = kDefaultDtUs;
  std::string description;  // free text (JSON by convention): sim profile, babbling parameters, ...
};

// A stretch of the file that is not a readable record (left in the file as it is).
struct SkippedRecord {
  std::uint64_t offset = 0;  // byte offset in the file
  std::uint64_t bytes = 0;   // up to the next readable record (or the end of the file)
  std::string why;           // e.g. "payload CRC mismatch"
};

// What reading found besides the readable records.
struct ReadReport {
  std::uint16_t version = kVersion;  // the file's format version
  std::size_t records = 0;           // readable, CRC-valid records (kept + discarded)
  std::uint64_t valid_bytes = 0;     // offset just past the last readable record (header included)
  std::uint64_t file_bytes = 0;
  std::vector<SkippedRecord> skipped;  // unreadable records, in file order
  std::uint64_t torn_bytes = 0;  // incomplete last record (a crash mid-write), at file_bytes - torn_bytes
  std::uint64_t skipped_bytes() const;
  std::uint64_t dropped_bytes() const {
    return skipped_bytes() + torn_bytes;
  }                     // bytes no trial was read from
  std::string warning;  // empty if every byte after the header belongs to a readable record
};

// The lines to print for a report: "" when the file is clean, else one "warning:" line for a torn tail and a
// WARNING block naming every skipped record and what it means (the trials a user has are fewer than
// recorded).
std::string describe_problems(const ReadReport& report, const std::string& file);

// Reads a whole dataset file. Throws DatasetError if the file cannot be read or its header is bad; torn and
// skipped records are not errors (see ReadReport): the caller decides what to tell the user.
class DatasetReader {
 public:
  explicit DatasetReader(const std::filesystem::path& path);

  const DatasetInfo& info() const { return info_; }
  const std::vector<Trial>& trials() const { return kept_; }     // kept trials, file order
  const std::vector<Trial>& all_trials() const { return all_; }  // every record, file order
  const ReadReport& report() const { return report_; }

 private:
  DatasetInfo info_;
  std::vector<Trial> all_, kept_;
  ReadReport report_;
};

// Appends trials to a dataset file, one write() + fsync() per trial (the header is fsynced on creation).
class DatasetWriter {
 public:
  // Creates a new file (fails if it exists unless overwrite) with its header; the header is written to
  // PATH.creating-PID first and linked into place, so PATH never exists without a whole header.
  static DatasetWriter create(const std::filesystem::path& path, const DatasetInfo& info,
                              bool overwrite = false);
  // Opens an existing file for appending: reads it, cuts a torn last record (report->warning says so; in a
  // version 1 file, where a torn record cannot be told from a damaged one, the cut bytes are first saved to
  // PATH.torn-at-OFFSET), and appends at the end: skipped records stay where they are, and every readable
  // record is kept. New records are written in the file's version. trials_in_file() counts readable records.
  static DatasetWriter resume(const std::filesystem::path& path, ReadReport* report = nullptr);

  DatasetWriter(DatasetWriter&& other) noexcept;
  DatasetWriter& operator=(DatasetWriter&& other) noexcept;
  DatasetWriter(const DatasetWriter&) = delete;
  DatasetWriter& operator=(const DatasetWriter&) = delete;
  ~DatasetWriter();

  // Writes one record and fsyncs it. Throws DatasetError on I/O failure or an invalid trial (too many steps,
  // non-finite values are allowed and stored as they are).
  void append(const Trial& trial);
  // Complete records in the file (those found on resume plus those appended).
  std::size_t trials_in_file() const { return records_; }
  // Indices already present (resume: which trials to skip).
  const std::vector<std::uint32_t>& indices() const { return indices_; }
  const DatasetInfo& info() const { return info_; }
  void close();

 private:
  DatasetWriter() = default;
  int fd_ = -1;
  std::size_t records_ = 0;
  std::vector<std::uint32_t> indices_;
  DatasetInfo info_;
  std::uint16_t version_ = kVersion;
};

// Follows a dataset file another process is appending to (`lancio babble --stacks` reads its stacks' part
// files as they grow): each poll() returns the records completed since the last one, in file order. It
// stops at the first stretch that is not a readable record yet (a record still being written, or one whose
// pages have not all reached the file) and starts there next time; it never skips: once the writer is gone,
// read the file whole (DatasetReader) for what a damaged record hides. Reads only what is new.
class DatasetFollower {
 public:
  explicit DatasetFollower(std::filesystem::path path);
  // The records completed since the last call (none while the file or its header is incomplete). Throws
  // DatasetError when the file cannot be read or its (complete) header is bad.
  std::vector<Trial> poll();
  bool has_header() const { return header_read_; }
  const DatasetInfo& info() const { return info_; }  // once has_header()
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::uint64_t offset_ = 0;  // where the next record starts
  bool header_read_ = false;
  DatasetInfo info_;
  std::uint16_t version_ = kVersion;
};

// Writes a whole dataset (header + every trial) to path (overwriting).
void write_dataset(const std::filesystem::path& path, const DatasetInfo& info,
                   const std::vector<Trial>& trials);

// Seeded split by trial: a random permutation of the trials (std::mt19937_64(seed), Fisher-Yates), the first
// round(ratio * n) go to train (at least 1 and at most n-1 when n >= 2), the rest to test; each part keeps
// file order. Deterministic for a given seed and input.
struct Split {
  std::vector<Trial> train, test;
};
Split split(const std::vector<Trial>& trials, double ratio, std::uint64_t seed);

// CSV, one row per step: trial,index,step,t,kept,u0..u6,q0..q6,x,y,z (header row first). `trial` is the
// position in the given vector, `index` the meta index.
void export_csv(const std::vector<Trial>& trials, std::uint32_t dt_us, std::ostream& out);

// Summary statistics (for `lancio dataset info`).
struct Summary {
  std::size_t kept = 0, discarded = 0, steps_kept = 0;
  std::vector<std::pair<std::string, std::size_t>> discard_reasons;  // reason -> count
  Vec3 palm_min{}, palm_max{};                                       // over kept steps
  Vec7 command_min{}, command_max{};                                 // over kept steps
};
Summary summarise(const std::vector<Trial>& all_trials);

// Command-line entry points (`lancio dataset ...`). Return the process exit status; messages go to out/err.
// Every one prints describe_problems() of its input(s) on err.
// `info`: exit 1 when records were skipped (the counts and places are printed) unless allow_skipped.
host::ExitCode cli_info(const std::filesystem::path& file, bool json, std::ostream& out, std::ostream& err,
                        bool allow_skipped = false);
host::ExitCode cli_export_csv(const std::filesystem::path& file, const std::filesystem::path& csv,
                              std::ostream& out, std::ostream& err);
// `lancio dataset merge A B ... --out C`: every record (kept and discarded) of the inputs in order into a new
// file; the inputs must share dt_us; the description records each input's name and description. Trial indices
// are kept as they were (they may repeat across inputs: a merged file is for training, not for --resume).
host::ExitCode cli_merge(const std::vector<std::string>& inputs, const std::filesystem::path& out_path,
                         std::ostream& out, std::ostream& err);
// `repair FILE`: moves every skipped record and a torn tail aside, each to FILE.unreadable-at-OFFSET (raw
// bytes), then replaces FILE (atomically: a new file, fsync, rename) by its header and readable records,
// unchanged. Nothing to repair: exit 0, FILE untouched.
host::ExitCode cli_repair(const std::filesystem::path& file, std::ostream& out, std::ostream& err);
// `split`: an error (exit 1) when fewer than 2 kept trials can be read.
host::ExitCode cli_split(const std::filesystem::path& file, const std::filesystem::path& train,
                         const std::filesystem::path& test, double ratio, std::uint64_t seed,
                         std::ostream& out, std::ostream& err);

}  // namespace lancio::dataset
