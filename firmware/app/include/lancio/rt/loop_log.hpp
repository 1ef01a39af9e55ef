#pragma once
// Log lines of the real-time loop (state changes, faults, the --plan run): formatted on the loop thread into
// a fixed ring of fixed-size lines, printed by another thread (no stdio, no allocation on the loop thread). A
// full ring drops the line and counts it.
//
//   loop thread:    log.print("FAULT %.*s: %s", ...);     // Real-time safe
//   logger thread:  log.write_pending(stderr);             // every 20 ms, and once at exit
#include <cstdarg>
#include <cstdio>

#include "lancio/rt/spsc_ring.hpp"

namespace lancio::rt {

class LoopLog {
 public:
  struct Line {
    char text[200];
  };

  // Real-time safe (vsnprintf into a stack line; %s, %d, %u, %llu, %.*s: no allocation). A line longer than
  // Line::text is cut.
  void print(const char* fmt, ...) __attribute__((format(printf, 2, 3))) {
    Line line;
    va_list args;
    va_start(args, fmt);
    std::vsnprintf(line.text, sizeof line.text, fmt, args);
    va_end(args);
    (void)lines_.push(line);
  }

  // The printing thread: the next line, oldest first; false when none is pending.
  bool pop(Line& out) { return lines_.pop(out); }
  // The printing thread: every pending line, as "lancio-rt: LINE".
  void write_pending(std::FILE* to) {
    Line line;
    while (lines_.pop(line)) std::fprintf(to, "lancio-rt: %s\n", line.text);
  }
  std::uint64_t dropped() const { return lines_.dropped(); }

 private:
  SpscRing<Line, 256> lines_;
};

}  // namespace lancio::rt
