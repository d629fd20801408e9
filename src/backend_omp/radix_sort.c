/* LSD radix sort, 8-bit digits. Each pass: every thread histograms its own
 * contiguous block, the histograms are turned into per-thread, per-digit
 * output offsets (digit-major, then thread order), and every thread scatters
 * its block in order. A key's destination depends only on the keys before
 * it, never on timing: the pass is stable and the same for any thread
 * count. A pass whose digit is the same for every key would be the
 * identity and is skipped (Morton codes of a compact region share their
 * high digits). */
#include "radix_sort.h"

#include <omp.h>
#include <stdlib.h>
#include <string.h>

#define DIGIT_BITS 8
#define RADIX (1u << DIGIT_BITS)
#define MIN_BLOCK 16384 /* keys per thread below which more threads only cost */

int omp_radix_sort_u64(uint64_t *keys, uint64_t *tmp, size_t n, unsigned key_bits, int threads)
{
    if (n < 2 || key_bits == 0) return 0;
    if (key_bits > 64) key_bits = 64;
    size_t want = (n + MIN_BLOCK - 1) / MIN_BLOCK;
    int T = threads < 1 ? 1 : threads;
    if ((size_t)T > want) T = (int)want;
    size_t *hist = malloc(sizeof(size_t) * RADIX * (size_t)T);
    if (!hist) return -1;
    const unsigned passes = (key_bits + DIGIT_BITS - 1) / DIGIT_BITS;
    uint64_t *src = keys, *dst = tmp;
    int skip = 0;

#pragma omp parallel num_threads(T)
    {
        /* The team may be smaller than asked for: blocks follow the team. */
        const int nt = omp_get_num_threads(), t = omp_get_thread_num();
        const size_t b0 = n * (size_t)t / (size_t)nt, b1 = n * (size_t)(t + 1) / (size_t)nt;
        size_t *h = hist + (size_t)t * RADIX;
        for (unsigned pass = 0; pass < passes; pass++) {
            const unsigned shift = pass * DIGIT_BITS;
            memset(h, 0, sizeof(size_t) * RADIX);
            for (size_t i = b0; i < b1; i++) h[(src[i] >> shift) & (RADIX - 1)]++;
#pragma omp barrier
#pragma omp single
            {
                /* exclusive offsets, digit-major then thread order */
                size_t sum = 0;
                skip = 0;
                for (unsigned d = 0; d < RADIX; d++) {
                    size_t digit_total = 0;
                    for (int k = 0; k < nt; k++) {
                        size_t c = hist[(size_t)k * RADIX + d];
                        hist[(size_t)k * RADIX + d] = sum;
                        sum += c;
                        digit_total += c;
                    }
                    if (digit_total == n) skip = 1;
                }
            } /* implicit barrier: offsets and skip visible to all */
            if (!skip) {
                for (size_t i = b0; i < b1; i++) {
                    uint64_t k = src[i];
                    dst[h[(k >> shift) & (RADIX - 1)]++] = k;
                }
#pragma omp barrier
#pragma omp single
                {
                    uint64_t *s = src;
                    src = dst;
                    dst = s;
                }
            }
        }
        if (src != keys) {
            /* an odd number of passes ran: the result is in tmp */
            memcpy(keys + b0, src + b0, sizeof(uint64_t) * (b1 - b0));
        }
    }
    free(hist);
    return 0;
}
