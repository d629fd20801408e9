/* A parallel LSD radix sort of 64-bit keys (OpenMP), private to the OpenMP
 * backend. Stable by construction, so the result is the same for any thread
 * count. */
#ifndef ESS_OMP_RADIX_SORT_H
#define ESS_OMP_RADIX_SORT_H

#include <stddef.h>
#include <stdint.h>

/* Sorts keys[0..n) ascending on their low key_bits bits (1..64; higher bits
 * must be zero). tmp: scratch of n keys. threads: at most this many (>= 1).
 * Returns 0, or -1 when the per-thread histograms cannot be allocated (keys
 * untouched). */
int omp_radix_sort_u64(uint64_t *keys, uint64_t *tmp, size_t n, unsigned key_bits, int threads);

#endif
