// The canary of a sanitizer build: deliberate errors, each in a child process (a gtest death
// test), must be reported by the sanitizer and end the child. If the instrumentation or the
// options (halt_on_error) were lost, the child would run on and this test fails, so a clean run of
// the other tests means something.

#include <gtest/gtest.h>

#include <climits>
#include <cstdlib>
#include <thread>

namespace {

// Where the results of the deliberate errors go, and where their arguments come from, so that the
// compiler can neither drop nor foresee them.
volatile int sink = 0;
volatile int four = 4;
volatile int largest = INT_MAX;

// Runs `error` in the death test's child; the child exits 0 unless the sanitizer stops it.
#define DELIBERATE(error) \
  {                       \
    sink = (error);       \
    std::exit(0);         \
  }

#ifdef DGMAP_CANARY_ADDRESS
// volatile and noinline: the compiler must not see through the errors and drop them.
// The block's size comes from a volatile too: with a size it can see, UBSan's object-size check
// reports the read before ASan does.
[[gnu::noinline]] int ReadPastTheEnd(int index) {
  int* block = new int[static_cast<std::size_t>(four)]();
  const int value = block[index];
  delete[] block;
  return value;
}

[[gnu::noinline]] int UseAfterFree() {
  int* block = new int[4]{1, 2, 3, 4};
  delete[] block;
  volatile int* dangling = block;
  return dangling[1];
}

[[gnu::noinline]] int OverflowSigned(int value) { return value + 1; }

TEST(SanitizerCanaryDeathTest, AddressSanitizerReportsAHeapOverflow) {
  EXPECT_DEATH(DELIBERATE(ReadPastTheEnd(four)), "AddressSanitizer: heap-buffer-overflow");
}

TEST(SanitizerCanaryDeathTest, AddressSanitizerReportsAUseAfterFree) {
  EXPECT_DEATH(DELIBERATE(UseAfterFree()), "AddressSanitizer: heap-use-after-free");
}

TEST(SanitizerCanaryDeathTest, UndefinedBehaviourSanitizerReportsASignedOverflow) {
  EXPECT_DEATH(DELIBERATE(OverflowSigned(largest)),
               "runtime error: signed integer overflow");
}
#endif

#ifdef DGMAP_CANARY_THREAD
[[gnu::noinline]] int RaceOnACounter() {
  static int counter = 0;  // written by two threads without a lock
  std::thread other([] {
    for (int i = 0; i < 1000; ++i) counter = counter + 1;
  });
  for (int i = 0; i < 1000; ++i) counter = counter + 1;
  other.join();
  return counter;
}

TEST(SanitizerCanaryDeathTest, ThreadSanitizerReportsADataRace) {
  EXPECT_DEATH(DELIBERATE(RaceOnACounter()), "ThreadSanitizer: data race");
}
#endif

}  // namespace
