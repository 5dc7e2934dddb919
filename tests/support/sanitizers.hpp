// Which sanitizer the test program is built with, for the tests that must behave differently under one:
//   DIAL_TEST_ASAN       AddressSanitizer (with its LeakSanitizer);
//   DIAL_TEST_SANITIZED  AddressSanitizer, ThreadSanitizer or MemorySanitizer (each brings its own malloc).
// g++ says so through __SANITIZE_ADDRESS__ / __SANITIZE_THREAD__; clang (14 at least) only through __has_feature.
#pragma once

#if defined(__SANITIZE_ADDRESS__)
#define DIAL_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define DIAL_TEST_ASAN 1
#endif
#endif

#if defined(DIAL_TEST_ASAN) || defined(__SANITIZE_THREAD__)
#define DIAL_TEST_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define DIAL_TEST_SANITIZED 1
#endif
#endif
