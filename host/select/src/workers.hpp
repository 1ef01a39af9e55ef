#pragma once
// Where a search's runs are trained: on this process's --jobs threads, and under mpirun on every rank's
// threads. Tasks are handed out one at a time on request, in index order, so a slow run never holds back the
// others; a task's result is the line its run record encodes to (journal.hpp), gathered on rank 0.
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace lancio::select::detail {

struct Work {
  std::vector<int> tasks;                        // to train, in this order
  std::function<std::string(int task)> compute;  // thread-safe; never throws (a failed run is a record too)
  std::function<void(int task, std::string&& record, int rank)> collect;  // rank 0 only, one call at a time
};

// The MPI ranks of this process (a session from MPI_Init to MPI_Finalize), or none.
class Ranks {
 public:
  // Whether this process was started by an MPI launcher (mpirun, srun with PMI/PMIx): its environment says
  // so.
  static bool launched();
  // Whether this build can talk MPI (host/select was built with Open MPI).
  static bool available();
  // MPI_Init; throws std::runtime_error if MPI is not available.
  Ranks();
  ~Ranks();
  Ranks(const Ranks&) = delete;
  Ranks& operator=(const Ranks&) = delete;
  int rank() const { return rank_; }
  int size() const { return size_; }
  // True on every rank if `ok` is true on every rank (a collective).
  bool all(bool ok) const;
  // Rank 0's 64-bit value, on every rank (a collective).
  unsigned long long broadcast(unsigned long long value) const;
  // Ends every rank with `status` (MPI_Abort).
  [[noreturn]] void abort(int status) const;

 private:
  int rank_ = 0, size_ = 1;
};

// Thrown on the ranks other than 0 when rank 0 could not start the search (it says why).
struct StoppedByRank0 : std::runtime_error {
  StoppedByRank0() : std::runtime_error("rank 0 could not start the search") {}
};

// Runs every task of `w` on `jobs` threads here and, with ranks, on every rank's `jobs` threads (rank 0 hands
// out the tasks and collects every record). Returns when every task is collected (rank 0) or when no task is
// left (other ranks).
void run_tasks(const Work& w, int jobs, const Ranks* ranks);

}  // namespace lancio::select::detail
