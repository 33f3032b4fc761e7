// Internal: HEADLOC_AVX2_CLONES compiles a plain-loop function twice, for AVX2 and for the baseline
// x86-64 the project targets (-march=x86-64: SSE2), and the loader picks the clone this processor
// runs (GCC/Clang target_clones, an ifunc). The source stays the one plain loop, so the reference
// comparisons of tests/stereo check the clone the machine runs. Elsewhere it expands to nothing.
#pragma once

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define HEADLOC_AVX2_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define HEADLOC_AVX2_CLONES
#endif
