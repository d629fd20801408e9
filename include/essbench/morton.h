/* 3-D Morton (z-order) codes of 21-bit coordinates: bit 3i of a code is x's
 * bit i, 3i+1 y's and 3i+2 z's (63 bits). One definition for every builder
 * that orders bricks or cells along the curve (the LBVH and the raster k-d
 * builders, on both backends), so their orders agree bit for bit. */
#ifndef ESSBENCH_MORTON_H
#define ESSBENCH_MORTON_H

#include <stdint.h>

#include "hd.h"

#define ESS_MORTON_AXIS_BITS 21

/* x's low 21 bits spread to every third bit. */
ESS_HD uint64_t ess_morton_spread(uint64_t x)
{
    x &= 0x1fffffull;
    x = (x | x << 32) & 0x1f00000000ffffull;
    x = (x | x << 16) & 0x1f0000ff0000ffull;
    x = (x | x << 8) & 0x100f00f00f00f00full;
    x = (x | x << 4) & 0x10c30c30c30c30c3ull;
    x = (x | x << 2) & 0x1249249249249249ull;
    return x;
}

/* The inverse: every third bit of x (from bit 0) gathered. Pass code >> a
 * for axis a. */
ESS_HD uint32_t ess_morton_compact(uint64_t x)
{
    x &= 0x1249249249249249ull;
    x = (x ^ (x >> 2)) & 0x10c30c30c30c30c3ull;
    x = (x ^ (x >> 4)) & 0x100f00f00f00f00full;
    x = (x ^ (x >> 8)) & 0x1f0000ff0000ffull;
    x = (x ^ (x >> 16)) & 0x1f00000000ffffull;
    x = (x ^ (x >> 32)) & 0x1fffffull;
    return (uint32_t)x;
}

/* ess_morton_compact of a code below 2^30 (coordinates below 1024) in
 * 32-bit operations: a GPU does a 64-bit shift, and, or or xor as two
 * 32-bit ones, and decoding a cell's three axes is a good part of every fold
 * of the CUDA k-d builders (kd_cell.cuh). Pass (uint32_t)code >> a. */
ESS_HD uint32_t ess_morton_compact30(uint32_t x)
{
    x &= 0x09249249u;
    x = (x ^ (x >> 2)) & 0x030c30c3u;
    x = (x ^ (x >> 4)) & 0x0300f00fu;
    x = (x ^ (x >> 8)) & 0xff0000ffu;
    x = (x ^ (x >> 16)) & 0x000003ffu;
    return x;
}

ESS_HD uint64_t ess_morton3(uint32_t x, uint32_t y, uint32_t z)
{
    return ess_morton_spread(x) | ess_morton_spread(y) << 1 | ess_morton_spread(z) << 2;
}

#endif
