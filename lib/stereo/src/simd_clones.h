// Internal: HEADLOC_AVX2_CLONES compiles a plain-loop function twice, for AVX2 and for the baseline
// x86-64 the project targets (-march=x86-64: SSE2), and the loader picks the clone this processor
// runs (GCC/Clang target_clones, an ifunc). The source stays the one plain loop, so the reference
// comparisons of tests/stereo check the clone the machine runs. Elsewhere it expands to nothing,
// and under ThreadSanitizer too: the ifunc resolver runs while the dynamic loader relocates the
// program, before the TSan runtime is initialised, and an instrumented resolver crashes there
// (every program of the TSan build died with SIGSEGV in InterestOperator::min_row's resolver).
#pragma once

#if defined(__SANITIZE_THREAD__)
#define HEADLOC_NO_IFUNC 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define HEADLOC_NO_IFUNC 1
#endif
#endif

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(HEADLOC_NO_IFUNC)
#define HEADLOC_AVX2_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define HEADLOC_AVX2_CLONES
#endif
