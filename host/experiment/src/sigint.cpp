// SIGINT while an experiment or a throw job runs: the first one asks it to stop after aborting the running
// plan; a second one quits now.
#include <signal.h>
#include <unistd.h>

#include <atomic>

#include "internal.hpp"

namespace lancio::experiment::detail {

namespace {
std::atomic<int> g_sigint{0};
extern "C" void experiment_on_sigint(int) {
  if (g_sigint.fetch_add(1) >= 1) {
    ::signal(SIGINT, SIG_DFL);
    ::raise(SIGINT);
    return;
  }
  static const char msg[] = "\nlancio: interrupted: aborting the running plan (Ctrl-C again to quit now)\n";
  ssize_t n = ::write(STDERR_FILENO, msg, sizeof msg - 1);
  (void)n;
}
}  // namespace

bool interrupted() {
  return g_sigint.load() > 0;
}

SigintScope::SigintScope() : old_(std::make_unique<struct sigaction>()) {
  g_sigint.store(0);
  struct sigaction sa {};
  sa.sa_handler = experiment_on_sigint;
  sigemptyset(&sa.sa_mask);
  ::sigaction(SIGINT, &sa, old_.get());
}

SigintScope::~SigintScope() {
  ::sigaction(SIGINT, old_.get(), nullptr);
}

}  // namespace lancio::experiment::detail
