// Training a search's runs on threads and MPI ranks (workers.hpp).
#include "workers.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <utility>

#include <fmt/format.h>

#if LANCIO_SELECT_HAVE_MPI
#include <mpi.h>
#endif

namespace lancio::select::detail {
namespace {

// This process alone: `jobs` threads take the tasks in order; records are collected one at a time. If
// collecting fails (the journal cannot be written), no task is started any more and the error is rethrown
// once the running ones end.
void run_here(const Work& w, int jobs) {
  const std::size_t n = w.tasks.size();
  std::atomic<std::size_t> next{0};
  std::mutex collect_mutex;
  std::exception_ptr failed;
  auto worker = [&] {
    for (std::size_t i = next.fetch_add(1); i < n; i = next.fetch_add(1)) {
      const int task = w.tasks[i];
      std::string record = w.compute(task);
      std::lock_guard<std::mutex> lk(collect_mutex);
      if (failed) return;
      try {
        w.collect(task, std::move(record), 0);
      } catch (...) {
        failed = std::current_exception();
        next = n;
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  const int j = static_cast<int>(
      std::min<std::size_t>(static_cast<std::size_t>(std::max(jobs, 1)), std::max<std::size_t>(n, 1)));
  for (int k = 1; k < j; ++k) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (failed) std::rethrow_exception(failed);
}

#if LANCIO_SELECT_HAVE_MPI
// Message tags. A worker rank sends kRequest (an int, unused) when one of its threads is idle; rank 0 answers
// kTask (the task, or -1: nothing left, do not ask again). A finished run goes to rank 0 as kResult: the
// task's number, a space, the run record.
constexpr int kRequest = 1, kTask = 2, kResult = 3;
constexpr auto kPoll = std::chrono::milliseconds(2);

// Rank 0: its own threads take tasks from the same queue as the other ranks' requests; every MPI call is made
// by this (the main) thread.
void run_rank0(const Work& w, int jobs, const Ranks& ranks) {
  const std::size_t n = w.tasks.size();
  std::mutex m;
  std::condition_variable cv;
  std::size_t next = 0;
  std::deque<std::pair<int, std::string>> finished;
  auto take = [&] { return next < n ? w.tasks[next++] : -1; };  // under m
  auto worker = [&] {
    for (;;) {
      int task;
      {
        std::lock_guard<std::mutex> lk(m);
        task = take();
      }
      if (task < 0) return;
      std::string record = w.compute(task);
      {
        std::lock_guard<std::mutex> lk(m);
        finished.emplace_back(task, std::move(record));
      }
      cv.notify_one();
    }
  };
  std::vector<std::thread> pool;
  for (int k = 0; k < std::max(jobs, 1); ++k) pool.emplace_back(worker);
  try {
    std::size_t remaining = n;
    int stopped = 0;  // ranks told that nothing is left
    while (remaining > 0 || stopped < ranks.size() - 1) {
      std::deque<std::pair<int, std::string>> got;
      {
        std::lock_guard<std::mutex> lk(m);
        got.swap(finished);
      }
      for (auto& [task, record] : got) {
        w.collect(task, std::move(record), 0);
        --remaining;
      }
      int flag = 0;
      MPI_Status st;
      MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &st);
      if (flag && st.MPI_TAG == kRequest) {
        int unused = 0;
        MPI_Recv(&unused, 1, MPI_INT, st.MPI_SOURCE, kRequest, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        int task;
        {
          std::lock_guard<std::mutex> lk(m);
          task = take();
        }
        MPI_Send(&task, 1, MPI_INT, st.MPI_SOURCE, kTask, MPI_COMM_WORLD);
        if (task < 0) ++stopped;
        continue;
      }
      if (flag && st.MPI_TAG == kResult) {
        int count = 0;
        MPI_Get_count(&st, MPI_CHAR, &count);
        std::string text(static_cast<std::size_t>(count), '\0');
        MPI_Recv(text.data(), count, MPI_CHAR, st.MPI_SOURCE, kResult, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        const std::size_t space = text.find(' ');
        if (space == std::string::npos)
          throw std::runtime_error(fmt::format("rank {} sent a bad result", st.MPI_SOURCE));
        w.collect(std::stoi(text.substr(0, space)), text.substr(space + 1), st.MPI_SOURCE);
        --remaining;
        continue;
      }
      if (flag)
        throw std::runtime_error(
            fmt::format("rank {} sent an unknown message (tag {})", st.MPI_SOURCE, st.MPI_TAG));
      std::unique_lock<std::mutex> lk(m);
      cv.wait_for(lk, kPoll, [&] { return !finished.empty(); });
    }
  } catch (const std::exception& e) {
    // The other ranks would wait for ever: end them all.
    std::fprintf(stderr, "lancio: select: %s; stopping every rank\n", e.what());
    ranks.abort(1);
  }
  for (auto& t : pool) t.join();
}

// Other ranks: `jobs` threads run the tasks rank 0 hands out; this (main) thread asks for them, one request
// at a time, and sends every record back.
void run_worker_rank(const Work& w, int jobs, const Ranks& ranks) {
  (void)ranks;
  std::mutex m;
  std::condition_variable cv;
  std::deque<int> assigned;
  std::deque<std::pair<int, std::string>> finished;
  bool stop = false;
  int busy = 0, alive = std::max(jobs, 1);
  auto worker = [&] {
    for (;;) {
      int task;
      {
        std::unique_lock<std::mutex> lk(m);
        cv.wait(lk, [&] { return !assigned.empty() || stop; });
        if (assigned.empty()) {
          --alive;
          cv.notify_all();
          return;
        }
        task = assigned.front();
        assigned.pop_front();
        ++busy;
      }
      std::string record = w.compute(task);
      {
        std::lock_guard<std::mutex> lk(m);
        --busy;
        finished.emplace_back(task, std::move(record));
      }
      cv.notify_all();
    }
  };
  std::vector<std::thread> pool;
  for (int k = 0; k < alive; ++k) pool.emplace_back(worker);
  bool outstanding = false, told_stop = false;
  for (;;) {
    std::deque<std::pair<int, std::string>> got;
    bool want = false, ended = false;
    {
      std::lock_guard<std::mutex> lk(m);
      got.swap(finished);
      want = !told_stop && !outstanding && static_cast<int>(assigned.size()) + busy < std::max(jobs, 1);
      ended = alive == 0;
    }
    for (auto& [task, record] : got) {
      const std::string text = fmt::format("{} {}", task, record);
      MPI_Send(text.data(), static_cast<int>(text.size()), MPI_CHAR, 0, kResult, MPI_COMM_WORLD);
    }
    if (ended) break;
    if (want) {
      int unused = 0;
      MPI_Send(&unused, 1, MPI_INT, 0, kRequest, MPI_COMM_WORLD);
      outstanding = true;
    }
    if (outstanding) {
      int flag = 0;
      MPI_Iprobe(0, kTask, MPI_COMM_WORLD, &flag, MPI_STATUS_IGNORE);
      if (flag) {
        int task = -1;
        MPI_Recv(&task, 1, MPI_INT, 0, kTask, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        outstanding = false;
        {
          std::lock_guard<std::mutex> lk(m);
          if (task < 0)
            stop = told_stop = true;
          else
            assigned.push_back(task);
        }
        cv.notify_all();
        continue;
      }
    }
    std::unique_lock<std::mutex> lk(m);
    cv.wait_for(lk, kPoll, [&] { return !finished.empty() || alive == 0; });
  }
  for (auto& t : pool) t.join();
}
#endif

}  // namespace

bool Ranks::launched() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"})
    if (std::getenv(v)) return true;
  return false;
}

bool Ranks::available() {
  return LANCIO_SELECT_HAVE_MPI != 0;
}

#if LANCIO_SELECT_HAVE_MPI
Ranks::Ranks() {
  int provided = 0;
  MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided);
  if (provided < MPI_THREAD_FUNNELED) {
    MPI_Finalize();
    throw std::runtime_error("the MPI library does not allow threads beside MPI calls (MPI_THREAD_FUNNELED)");
  }
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
}
Ranks::~Ranks() {
  MPI_Finalize();
}
bool Ranks::all(bool ok) const {
  int mine = ok ? 1 : 0, every = 0;
  MPI_Allreduce(&mine, &every, 1, MPI_INT, MPI_LAND, MPI_COMM_WORLD);
  return every != 0;
}
unsigned long long Ranks::broadcast(unsigned long long value) const {
  MPI_Bcast(&value, 1, MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD);
  return value;
}
void Ranks::abort(int status) const {
  MPI_Abort(MPI_COMM_WORLD, status);
  std::_Exit(status);
}
#else
Ranks::Ranks() {
  throw std::runtime_error("this lancio was built without MPI (install libopenmpi-dev and rebuild)");
}
Ranks::~Ranks() = default;
bool Ranks::all(bool ok) const {
  return ok;
}
unsigned long long Ranks::broadcast(unsigned long long value) const {
  return value;
}
void Ranks::abort(int status) const {
  std::_Exit(status);
}
#endif

void run_tasks(const Work& w, int jobs, const Ranks* ranks) {
#if LANCIO_SELECT_HAVE_MPI
  if (ranks && ranks->size() > 1) {
    if (ranks->rank() == 0)
      run_rank0(w, jobs, *ranks);
    else
      run_worker_rank(w, jobs, *ranks);
    return;
  }
#endif
  (void)ranks;
  run_here(w, jobs);
}

}  // namespace lancio::select::detail
