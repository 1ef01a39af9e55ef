#pragma once
// A failed invariant in a fuzz target: abort so libFuzzer (or the replay driver) reports the input.
#include <cstdio>
#include <cstdlib>

#define LANCIO_FUZZ_CHECK(cond)                                                         \
  do {                                                                                  \
    if (!(cond)) {                                                                      \
      std::fprintf(stderr, "%s:%d: invariant failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                     \
    }                                                                                   \
  } while (0)
