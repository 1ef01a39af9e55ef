#pragma once
// The search's journal (`lancio select --journal FILE`): one JSON line per finished run, appended and fsynced
// as each run ends, so a crash (or a rank that dies under mpirun) loses no finished run, and `--resume`
// trains only the runs it does not hold. The first line names the search (kind, seed, split, training limits,
// a digest of the data); resuming refuses a journal of another search. A run's line holds its figures and its
// model (LNCM, base64): the line is also what a rank sends to rank 0, so a run gathered over MPI, trained
// here or read back from the journal enters the leaderboard through the same decoding and gives the same
// bytes.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lancio/common/model.hpp"
#include "lancio/host/select.hpp"

namespace lancio::select::detail {

// One finished run: its task (config index, repeat index), its figures, its model (null if it has none) and
// the error it stopped with (empty if none).
struct RunRecord {
  int config = 0, repeat = 0;
  Run run;
  std::unique_ptr<model::Model> model;
  std::string error;
};

// One line (no newline) and back. decode_record throws std::runtime_error naming what is wrong.
std::string encode_record(const RunRecord& r, const Config& config);
RunRecord decode_record(const std::string& line);

// The identity of a search: what makes two runs of the same task give the same result. `data_digest` covers
// the training and held-out trials.
nlohmann::json search_identity(const Options& o, std::uint64_t data_digest);
std::uint64_t data_digest(const std::vector<dataset::Trial>& train, const std::vector<dataset::Trial>& val);

class Journal {
 public:
  // Creates the journal (refuses an existing file unless resume) or, with resume, reads it: every run line is
  // returned by take_records(); a torn last line (a crash mid-write) is cut, with a note in `warning`. Throws
  // std::runtime_error if the file cannot be created or read, holds another search, or has a bad line before
  // the last.
  Journal(std::string path, const nlohmann::json& identity, bool resume);
  const std::string& path() const { return path_; }
  const std::string& warning() const { return warning_; }
  std::vector<std::string> take_records() { return std::move(lines_); }
  // Appends one line and fsyncs. Throws std::runtime_error on failure.
  void append(const std::string& line);
  std::size_t runs() const { return runs_; }

 private:
  std::string path_, warning_;
  std::vector<std::string> lines_;
  std::size_t runs_ = 0;
};

}  // namespace lancio::select::detail
