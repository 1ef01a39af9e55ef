#pragma once
// What `lancio babble`'s one-stack session (babble.cpp) and its --stacks coordinator (stacks.cpp) share: the
// progress on stderr and the synced append of a throws line. Host only.
#include <chrono>
#include <cstddef>
#include <map>
#include <memory>
#include <ostream>
#include <string>

#include "lancio/host/babble.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::babble::detail {

// The session's dataset: created with the generator's description, or (resume) opened with a torn tail cut,
// and what it holds counted. Throws as run_session.
struct SessionDataset {
  std::unique_ptr<dataset::DatasetWriter> writer;
  std::size_t kept = 0, discarded = 0;
  std::map<std::string, std::size_t> reasons;
};
SessionDataset open_session_dataset(const SessionOptions& o);

// Appends text to the file (created if missing) with one write() and fsyncs it, as the dataset's records:
// nothing recorded is lost to a crash. Throws std::runtime_error naming the file.
void append_synced(const std::string& path, const std::string& text);

// The progress on stderr: a bar redrawn in place on a terminal, one line per trial otherwise, and lines for
// events (a fault reset, a trial run again).
class Progress {
 public:
  // out nullptr: silent. tty: redraw one line (\r) instead of a line per trial.
  Progress(std::ostream* out, bool tty) : out_(out), tty_(tty) {}

  // The session's start: total trials, done already in the file (kept, discarded among them); the rate
  // counts from here. what: the line's tail after "N of T trials to run (D in the file)".
  void start(std::size_t total, std::size_t done, std::size_t kept, std::size_t discarded,
             const std::string& what = "");
  // A trial written (kept or discarded).
  void trial(const dataset::Trial& t);
  // An event line ("babble: " + text), the bar redrawn after it on a terminal.
  void line(const std::string& text);
  // Ends the bar's line on a terminal.
  void end();

  std::size_t done() const { return done_; }
  std::size_t kept() const { return kept_; }
  std::size_t discarded() const { return discarded_; }

 private:
  std::string rate_text() const;
  void draw_bar();

  std::ostream* out_;
  bool tty_;
  std::size_t total_ = 0, done_ = 0, kept_ = 0, discarded_ = 0, run_ = 0;
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();
  bool bar_shown_ = false;
};

}  // namespace lancio::babble::detail
