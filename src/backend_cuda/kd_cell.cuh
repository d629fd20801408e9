/* The CUDA k-d builders' macro cells (kd.cuh), in code that needs no CUDA
 * runtime: host-and-device functions, which tests compile for the host
 * (tests/test_kd_level.cc).
 *
 * A non-empty 8^3 cell is a pair (key, box): key its Morton code (x in bit
 * 0 of each bit triple, 21 bits per axis), box its tight voxel box inside
 * the cell packed in 18 bits (3 bits per face: the low corner and the last
 * occupied voxel, cell-local), so that a cell moves as 12 bytes. */
#ifndef ESSBENCH_CUDA_KD_CELL_CUH
#define ESSBENCH_CUDA_KD_CELL_CUH

#include <stdint.h>

#include "essbench/kd_rule.h"
#include "essbench/morton.h"

#define KD_HD __host__ __device__ __forceinline__
#ifdef __CUDA_ARCH__
#define KD_LDG(p) __ldg(p)
#else
#define KD_LDG(p) (*(p))
#endif

KD_HD uint64_t kd_morton(int32_t x, int32_t y, int32_t z) { return ess_morton3((uint32_t)x, (uint32_t)y, (uint32_t)z); }

/* The cell index along axis a of a key. Codes below 2^30 (at most 1024
 * cells an axis: any volume up to 8192 voxels wide) decode in 32-bit
 * operations (ess_morton_compact30). */
KD_HD int32_t kd_cell_axis(uint64_t key, int a)
{
    return (key >> 30) == 0 ? (int32_t)ess_morton_compact30((uint32_t)key >> a) : (int32_t)ess_morton_compact(key >> a);
}

KD_HD void kd_cell_of(uint64_t key, int32_t c[3])
{
    if ((key >> 30) == 0) {
        for (int a = 0; a < 3; a++) c[a] = (int32_t)ess_morton_compact30((uint32_t)key >> a);
    } else {
        for (int a = 0; a < 3; a++) c[a] = (int32_t)ess_morton_compact(key >> a);
    }
}

/* Packs the cell-local box [l, h] (inclusive, 0..7 per axis). */
KD_HD uint32_t kd_pack_box(const int32_t l[3], const int32_t h[3])
{
    uint32_t p = 0;
    for (int a = 0; a < 3; a++) p |= (uint32_t)l[a] << (3 * a) | (uint32_t)h[a] << (9 + 3 * a);
    return p;
}

/* The voxel box [lo, hi) of the cell c with packed local box p. */
KD_HD void kd_cell_box(const int32_t c[3], uint32_t p, ess_kd_box *b)
{
    for (int a = 0; a < 3; a++) {
        b->lo[a] = (c[a] << ESS_KD_CELL_LOG) + (int32_t)((p >> (3 * a)) & 7u);
        b->hi[a] = (c[a] << ESS_KD_CELL_LOG) + (int32_t)((p >> (9 + 3 * a)) & 7u) + 1;
    }
}

#endif
