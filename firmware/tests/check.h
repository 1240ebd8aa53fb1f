// A tiny assert harness for the host unit tests: CHECK records a failure and goes on,
// TEST registers a function; main() runs all and returns non-zero on any failure.
#pragma once
#include <stdio.h>

namespace check {
struct Test {
  const char* name;
  void (*fn)();
  Test* next;
};
inline Test*& head() { static Test* h = nullptr; return h; }
inline int& failures() { static int f = 0; return f; }
inline int& checks() { static int c = 0; return c; }
struct Register {
  Register(Test* t) { t->next = head(); head() = t; }
};
}  // namespace check

#define TEST(name)                                                        \
  static void name();                                                     \
  static check::Test name##_t{#name, name, nullptr};                      \
  static check::Register name##_r(&name##_t);                             \
  static void name()

#define CHECK(cond)                                                                   \
  do {                                                                                \
    ++check::checks();                                                                \
    if (!(cond)) {                                                                    \
      ++check::failures();                                                            \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);        \
    }                                                                                 \
  } while (0)

#define CHECK_EQ(a, b)                                                                \
  do {                                                                                \
    ++check::checks();                                                                \
    long long va_ = static_cast<long long>(a), vb_ = static_cast<long long>(b);       \
    if (va_ != vb_) {                                                                 \
      ++check::failures();                                                            \
      fprintf(stderr, "%s:%d: CHECK_EQ failed: %s = %lld, %s = %lld\n", __FILE__,    \
              __LINE__, #a, va_, #b, vb_);                                            \
    }                                                                                 \
  } while (0)
