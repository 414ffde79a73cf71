#pragma once

#include <cstdio>
#include <cstdlib>

// FORESIGHT_DEMAND(cond): an internal invariant that is always checked, in every build type.
// A failure is a bug in Foresight, not bad input: it prints where and aborts.
#define FORESIGHT_DEMAND(cond)                                                        \
  do {                                                                                \
    if (!(cond)) {                                                                    \
      std::fprintf(stderr, "%s:%d: internal invariant failed: %s\n", __FILE__, __LINE__, \
                   #cond);                                                            \
      std::abort();                                                                   \
    }                                                                                 \
  } while (false)
