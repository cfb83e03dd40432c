// The project's one contract check. A violated precondition is a programming error, not bad input:
// it aborts with the condition, the message and the source location. Bad input at an I/O boundary
// throws sulvio::IoError instead (io_error.hpp).
#pragma once

#include <cstdio>
#include <cstdlib>

namespace sulvio::detail {
[[noreturn]] inline void assert_fail(const char* cond, const char* msg, const char* file, int line) {
  std::fprintf(stderr, "sulvio: contract violated at %s:%d: (%s) %s\n", file, line, cond, msg);
  std::abort();
}
}  // namespace sulvio::detail

/// Always on, also in Release: the checks guard API contracts, not inner loops.
#define SULVIO_ASSERT(cond, msg)                                          \
  do {                                                                    \
    if (!(cond)) ::sulvio::detail::assert_fail(#cond, msg, __FILE__, __LINE__); \
  } while (0)
