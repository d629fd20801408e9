/* classify: the 27-neighbourhood occupancy of include/essbench/classify.h on
 * the GPU, with the occupied-voxel and non-empty-brick counts.
 *
 * A block of 32x8 threads owns a 32x8 column of voxels and walks it through
 * a z-run of CL_ZR planes. Each plane of the tile plus its one-voxel halo
 * (34x10, clamped at the border) goes through shared memory (double
 * buffered: one barrier per plane); each thread folds its 3x3 in-plane
 * neighbourhood into a min/max and keeps the last three planes' in
 * registers, so a voxel costs one global load (plus halo) instead of 27.
 * A warp is one row of 32 voxels: its ballot is directly the 32-bit word of
 * the (optional) bit mask, its popcount the occupied count, and its four
 * byte lanes the four 8^3 bricks the row crosses.
 *
 * The same pass can also vote per brick of any edge B (the LBVH's leaves,
 * lbvh.cu; the OpenMP backend's omp_classify_bricks): each thread ORs the
 * occupancy of its voxels over the planes of one brick layer and, at the
 * layer's last plane (or the z-run's), sets the byte of each brick it found
 * occupied. Plain stores of 1 (many writers, one value), so no atomics; a
 * brick gets at most one store per row of voxels per layer. */
#include <stdlib.h>
#include <string.h>

#include "backend.cuh"
#include "sample.cuh"

#define CL_TX 32
#define CL_TY 8
#define CL_ZR 32   /* multiple of 8: z-runs start on brick boundaries */
#define CL_TILE ((CL_TX + 2) * (CL_TY + 2))
#define CL_THREADS (CL_TX * CL_TY)
#define CL_PER_THREAD ((CL_TILE + CL_THREADS - 1) / CL_THREADS)

struct classify_args {
    int dx, dy, dz;
    ess_tf_lut lut;
    const uint32_t *prefix;
    uint32_t *maskbits;          /* NULL: no mask */
    uint32_t words_per_row;
    unsigned long long *counters; /* [0] occupied voxels, [1] non-empty bricks */
    uint8_t *bflags;             /* FLAGS kernels: a byte per brick of edge bB */
    int bB, nbx, nby;            /* brick edge, bricks along x and y */
};

/* The last plane of the brick layer holding plane z, within the z-run
 * ending before z1. */
__device__ __forceinline__ int brick_layer_end(int z, int B, int z1)
{
    long long e = ((long long)(z / B) + 1) * B - 1;
    return e < z1 - 1 ? (int)e : z1 - 1;
}

/* The range test. For uint8 the 256 possible ends are looked up in shared
 * tables made with the same float arithmetic as ess_tf_range_visible, so the
 * result is identical; the other types call it directly. */
template <typename T> struct range_test {
    __device__ __forceinline__ void init(const classify_args &) {}
    __device__ __forceinline__ int operator()(const classify_args &a, T mn, T mx) const
    {
        return ess_tf_range_visible(&a.lut, a.prefix, (float)mn, (float)mx);
    }
};
template <> struct range_test<float> {
    __device__ __forceinline__ void init(const classify_args &) {}
    __device__ __forceinline__ int operator()(const classify_args &a, float mn, float mx) const
    {
        /* NaN min: the neighbourhood held only NaN, which is never occupied. */
        return mn == mn && ess_tf_range_visible(&a.lut, a.prefix, mn, mx);
    }
};
template <> struct range_test<unsigned char> {
    uint32_t *lo_count, *hi_count;
    __device__ __forceinline__ void init(const classify_args &a)
    {
        for (int v = threadIdx.y * CL_TX + threadIdx.x; v < 256; v += CL_THREADS) {
            float p = ess_tf_pos(&a.lut, (float)v);
            uint32_t i0 = (uint32_t)p, i1 = (uint32_t)p;
            if ((float)i1 < p) i1++;
            lo_count[v] = a.prefix[i0];
            hi_count[v] = a.prefix[i1 + 1];
        }
    }
    __device__ __forceinline__ int operator()(const classify_args &, unsigned char mn,
                                              unsigned char mx) const
    {
        return hi_count[mx] - lo_count[mn] > 0;
    }
};

template <typename T, class R, bool FLAGS>
__global__ void __launch_bounds__(CL_THREADS) classify_kernel(R rd, classify_args a)
{
    __shared__ T tile[2][CL_TY + 2][CL_TX + 2];
    __shared__ unsigned bricks_sh;
    __shared__ uint32_t lut_sh[2][256];

    const int tx = threadIdx.x, ty = threadIdx.y, tid = ty * CL_TX + tx, lane = tid & 31;
    const int x0 = blockIdx.x * CL_TX, y0 = blockIdx.y * CL_TY;
    const int x = x0 + tx, y = y0 + ty;
    const int z0 = blockIdx.z * CL_ZR;
    const int z1 = min(z0 + CL_ZR, a.dz);   /* exclusive */
    const bool inside = x < a.dx && y < a.dy;

    range_test<T> test;
    if constexpr (sizeof(T) == 1) {
        test.lo_count = lut_sh[0];
        test.hi_count = lut_sh[1];
    }
    test.init(a);
    if (tid == 0) bricks_sh = 0u;

    /* This thread's share of the halo tile: clamped coordinates, their
     * offset inside a plane and the shared-memory slot, fixed for every
     * plane. */
    int gx[CL_PER_THREAD], gy[CL_PER_THREAD], slot[CL_PER_THREAD];
    size_t off[CL_PER_THREAD];
#pragma unroll
    for (int j = 0; j < CL_PER_THREAD; j++) {
        int i = tid + j * CL_THREADS;
        int lx = i % (CL_TX + 2), ly = i / (CL_TX + 2);
        slot[j] = ly * (CL_TX + 2) + lx;
        gx[j] = min(max(x0 - 1 + lx, 0), a.dx - 1);
        gy[j] = min(max(y0 - 1 + ly, 0), a.dy - 1);
        off[j] = rd.in_plane(gx[j], gy[j]);
    }

    T pn = T(0), px = T(0), qn = T(0), qx = T(0);   /* in-plane min/max of planes z-1, z */
    unsigned long long occupied = 0;
    unsigned warp_bricks = 0u, block_bricks = 0u;
    /* FLAGS: this voxel's brick column and the pending vote of its layer */
    const int fbx = FLAGS ? x / max(a.bB, 1) : 0, fby = FLAGS ? y / max(a.bB, 1) : 0;
    int fend = FLAGS ? brick_layer_end(z0, a.bB, z1) : 0, pend = 0;
    for (int zi = z0 - 1, plane = 0; zi <= z1; zi++, plane++) {
        const int b = plane & 1;
        const typename R::plane_t pl = rd.plane(min(max(zi, 0), a.dz - 1));
        T *tb = &tile[b][0][0];
#pragma unroll
        for (int j = 0; j < CL_PER_THREAD; j++)
            if (tid + j * CL_THREADS < CL_TILE) tb[slot[j]] = rd.get(pl, off[j], gx[j], gy[j]);
        __syncthreads();

        T cn = tile[b][ty][tx], cx = cn;
#pragma unroll
        for (int yy = 0; yy < 3; yy++)
#pragma unroll
            for (int xx = 0; xx < 3; xx++) {
                T v = tile[b][ty + yy][tx + xx];
                cn = ess_vmin<T>(cn, v);
                cx = ess_vmax<T>(cx, v);
            }

        if (plane >= 2) {
            const int z = zi - 1;
            T mn = ess_vmin<T>(ess_vmin<T>(pn, qn), cn);
            T mx = ess_vmax<T>(ess_vmax<T>(px, qx), cx);
            int occ = inside && test(a, mn, mx);
            if constexpr (FLAGS) {
                pend |= occ;
                if (z == fend) {
                    if (pend)
                        a.bflags[((size_t)(z / a.bB) * (size_t)a.nby + (size_t)fby) * (size_t)a.nbx + (size_t)fbx] = 1;
                    pend = 0;
                    fend = brick_layer_end(z + 1, a.bB, z1);
                }
            }
            unsigned bal = __ballot_sync(0xffffffffu, occ);
            if (lane == 0) {
                occupied += (unsigned long long)__popc(bal);
                if (a.maskbits && y < a.dy)
                    a.maskbits[((size_t)z * (size_t)a.dy + (size_t)y) * a.words_per_row + blockIdx.x] = bal;
            }
            warp_bricks |= ((bal & 0x000000ffu) ? 1u : 0u) | ((bal & 0x0000ff00u) ? 2u : 0u) |
                           ((bal & 0x00ff0000u) ? 4u : 0u) | ((bal & 0xff000000u) ? 8u : 0u);
            /* End of a brick layer (uniform across the block). */
            if (((z + 1) & 7) == 0 || z == z1 - 1) {
                if (lane == 0 && warp_bricks) atomicOr(&bricks_sh, warp_bricks);
                warp_bricks = 0u;
                __syncthreads();
                if (tid == 0) {
                    block_bricks += (unsigned)__popc(bricks_sh);
                    bricks_sh = 0u;
                }
            }
        }
        pn = qn;
        px = qx;
        qn = cn;
        qx = cx;
    }
    if (lane == 0 && occupied) atomicAdd(&a.counters[0], occupied);
    if (tid == 0 && block_bricks) atomicAdd(&a.counters[1], (unsigned long long)block_bricks);
}

/* ---- uint8, four voxels per thread ---------------------------------------
 * The same rule on packed data: a thread owns four consecutive voxels, held
 * as two u16x2 words, and Hopper's DPX min/max (VIMNMX3.U16x2: three inputs,
 * two lanes) folds them, so one instruction does the work of six scalar
 * ones. The plane tile (128x8 plus halo) is loaded as aligned 32-bit words
 * from the pitched linear copy, whose padding already holds the clamped
 * edge voxels, and widened to u16x2 in shared memory. Most voxels of a
 * sparse volume are rejected by one comparison: if every maximum is below
 * V0, the smallest value whose range [0, V0] can reach alpha > 0, none of
 * the four is occupied. Bit-identical to the generic kernel (the tests run
 * both). */
#define C8_TX 32
#define C8_W (4 * C8_TX)            /* voxels per tile row */
#define C8_WORDS ((C8_W + 8) / 2)    /* u16x2 words per tile row: x0-4 .. x0+131 */
#define C8_SRC ((C8_W + 8) / 4)      /* source words (4 voxels) per tile row */
#define C8_LOADS ((CL_TY + 2) * C8_SRC)
#define C8_PER_THREAD ((C8_LOADS + CL_THREADS - 1) / CL_THREADS)

template <bool FLAGS>
__global__ void __launch_bounds__(CL_THREADS) classify_u8_kernel(const uint8_t *lin, uint32_t pitch, classify_args a)
{
    __shared__ __align__(16) uint32_t tile[2][CL_TY + 2][C8_WORDS];
    __shared__ uint32_t lo_count[256], hi_count[256];
    __shared__ unsigned bricks_sh;
    __shared__ int v0_sh;

    const int tx = threadIdx.x, ty = threadIdx.y, tid = ty * C8_TX + tx, lane = tid & 31;
    const int x0 = blockIdx.x * C8_W, y0 = blockIdx.y * CL_TY;
    const int xv = x0 + 4 * tx, y = y0 + ty;
    const int z0 = blockIdx.z * CL_ZR, z1 = min(z0 + CL_ZR, a.dz);

    if (tid == 0) {
        bricks_sh = 0u;
        v0_sh = 256;
    }
    for (int v = tid; v < 256; v += CL_THREADS) {
        float p = ess_tf_pos(&a.lut, (float)v);
        uint32_t i0 = (uint32_t)p, i1 = (uint32_t)p;
        if ((float)i1 < p) i1++;
        lo_count[v] = a.prefix[i0];
        hi_count[v] = a.prefix[i1 + 1];
    }
    __syncthreads();
    /* V0: hi_count[mx] > lo_count[mn] >= lo_count[0] needs mx >= V0. */
    for (int v = tid; v < 256; v += CL_THREADS)
        if (hi_count[v] > lo_count[0]) atomicMin(&v0_sh, v);
    /* (v0_sh is read after the first plane barrier.) */

    /* The voxels of this thread that exist, as a 4-bit mask. */
    unsigned valid = 0u;
    if (y < a.dy)
        for (int i = 0; i < 4; i++) valid |= (xv + i < a.dx ? 1u : 0u) << i;

    /* This thread's source words of each plane: byte offset in the plane
     * (word index clamped to the row's last word, all padding) and slot. */
    const uint32_t kmax = pitch / 4u - 1u;
    size_t off[C8_PER_THREAD];
    int slot[C8_PER_THREAD];
#pragma unroll
    for (int j = 0; j < C8_PER_THREAD; j++) {
        int i = tid + j * CL_THREADS;
        int r = i / C8_SRC, w = i % C8_SRC;
        int gy = min(max(y0 - 1 + r, 0), a.dy - 1);
        uint32_t k = min((uint32_t)(x0 / 4 + w), kmax);
        off[j] = (size_t)gy * pitch + 4u * k;
        slot[j] = r * C8_WORDS + 2 * w;
    }

    uint32_t pA = 0, pB = 0, PA = 0, PB = 0, qA = 0, qB = 0, QA = 0, QB = 0; /* min (lower) / max (upper) */
    unsigned long long occupied = 0;
    unsigned warp_bricks = 0u, block_bricks = 0u;
    /* FLAGS: the pending votes of this thread's four voxels in their layer */
    int fend = FLAGS ? brick_layer_end(z0, a.bB, z1) : 0;
    unsigned pend = 0u;
    const size_t plane_bytes = (size_t)a.dy * pitch;
    for (int zi = z0 - 1, plane = 0; zi <= z1; zi++, plane++) {
        const int b = plane & 1;
        const uint8_t *pl = lin + (size_t)min(max(zi, 0), a.dz - 1) * plane_bytes;
        uint32_t *tb = &tile[b][0][0];
#pragma unroll
        for (int j = 0; j < C8_PER_THREAD; j++)
            if (tid + j * CL_THREADS < C8_LOADS) {
                uint32_t w = __ldg((const unsigned int *)(pl + off[j]));
                *(uint2 *)(tb + slot[j]) = make_uint2(__byte_perm(w, 0u, 0x4140), __byte_perm(w, 0u, 0x4342));
            }
        __syncthreads();

        /* 3x3 in-plane: vertical first on the four words L A B R, then
         * horizontal with byte permutes. */
        uint32_t Ln, An, Bn, Rn, Lx, Ax, Bx, Rx;
        {
            const uint32_t *r0 = &tile[b][ty][0], *r1 = r0 + C8_WORDS, *r2 = r1 + C8_WORDS;
            uint2 ab0 = *(const uint2 *)(r0 + 2 + 2 * tx), ab1 = *(const uint2 *)(r1 + 2 + 2 * tx),
                  ab2 = *(const uint2 *)(r2 + 2 + 2 * tx);
            uint32_t l0 = r0[1 + 2 * tx], l1 = r1[1 + 2 * tx], l2 = r2[1 + 2 * tx];
            uint32_t q0 = r0[4 + 2 * tx], q1 = r1[4 + 2 * tx], q2 = r2[4 + 2 * tx];
            Ln = __vimin3_u16x2(l0, l1, l2);
            Lx = __vimax3_u16x2(l0, l1, l2);
            An = __vimin3_u16x2(ab0.x, ab1.x, ab2.x);
            Ax = __vimax3_u16x2(ab0.x, ab1.x, ab2.x);
            Bn = __vimin3_u16x2(ab0.y, ab1.y, ab2.y);
            Bx = __vimax3_u16x2(ab0.y, ab1.y, ab2.y);
            Rn = __vimin3_u16x2(q0, q1, q2);
            Rx = __vimax3_u16x2(q0, q1, q2);
        }
        uint32_t xm = __byte_perm(An, Ln, 0x1076), xp = __byte_perm(An, Bn, 0x5432), xq = __byte_perm(Bn, Rn, 0x5432);
        const uint32_t cA = __vimin3_u16x2(xm, An, xp), cB = __vimin3_u16x2(xp, Bn, xq);
        xm = __byte_perm(Ax, Lx, 0x1076);
        xp = __byte_perm(Ax, Bx, 0x5432);
        xq = __byte_perm(Bx, Rx, 0x5432);
        const uint32_t CA = __vimax3_u16x2(xm, Ax, xp), CB = __vimax3_u16x2(xp, Bx, xq);

        if (plane >= 2) {
            const int z = zi - 1;
            const uint32_t nA = __vimin3_u16x2(pA, qA, cA), nB = __vimin3_u16x2(pB, qB, cB);
            const uint32_t mA = __vimax3_u16x2(PA, QA, CA), mB = __vimax3_u16x2(PB, QB, CB);
            unsigned nib = 0u;
            const uint32_t m = __vmaxu2(mA, mB);
            if (valid && (int)max(m & 0xffffu, m >> 16) >= v0_sh) {
                nib = (hi_count[mA & 0xffffu] > lo_count[nA & 0xffffu] ? 1u : 0u) |
                      (hi_count[mA >> 16] > lo_count[nA >> 16] ? 2u : 0u) |
                      (hi_count[mB & 0xffffu] > lo_count[nB & 0xffffu] ? 4u : 0u) |
                      (hi_count[mB >> 16] > lo_count[nB >> 16] ? 8u : 0u);
                nib &= valid;
                occupied += (unsigned long long)__popc(nib);
            }
            if constexpr (FLAGS) {
                pend |= nib;
                if (z == fend) {
                    if (pend) {
                        uint8_t *row = a.bflags + ((size_t)(z / a.bB) * (size_t)a.nby + (size_t)(y / a.bB)) * (size_t)a.nbx;
                        int last = -1;
                        for (int i = 0; i < 4; i++)
                            if ((pend >> i) & 1u) {
                                const int bx = (xv + i) / a.bB;
                                if (bx != last) row[bx] = 1;
                                last = bx;
                            }
                    }
                    pend = 0u;
                    fend = brick_layer_end(z + 1, a.bB, z1);
                }
            }
            unsigned bal = __ballot_sync(0xffffffffu, nib != 0u);
            warp_bricks |= (bal | (bal >> 1)) & 0x55555555u;   /* brick k = lanes 2k, 2k+1 */
            if (a.maskbits) {
                uint32_t t = nib << (4 * (lane & 7));
                t |= __shfl_xor_sync(0xffffffffu, t, 1);
                t |= __shfl_xor_sync(0xffffffffu, t, 2);
                t |= __shfl_xor_sync(0xffffffffu, t, 4);
                const int wx = x0 + 32 * (lane >> 3);
                if ((lane & 7) == 0 && y < a.dy && wx < a.dx)
                    a.maskbits[((size_t)z * (size_t)a.dy + (size_t)y) * a.words_per_row + (size_t)(wx >> 5)] = t;
            }
            if (((z + 1) & 7) == 0 || z == z1 - 1) {
                if (lane == 0 && warp_bricks) atomicOr(&bricks_sh, warp_bricks);
                warp_bricks = 0u;
                __syncthreads();
                if (tid == 0) {
                    block_bricks += (unsigned)__popc(bricks_sh);
                    bricks_sh = 0u;
                }
            }
        }
        pA = qA; pB = qB; PA = QA; PB = QB;
        qA = cA; qB = cB; QA = CA; QB = CB;
    }
    /* Per-thread counts to one atomic per warp. */
#pragma unroll
    for (int o = 16; o > 0; o >>= 1) occupied += __shfl_xor_sync(0xffffffffu, occupied, o);
    if (lane == 0 && occupied) atomicAdd(&a.counters[0], occupied);
    if (tid == 0 && block_bricks) atomicAdd(&a.counters[1], (unsigned long long)block_bricks);
}

template <typename T, bool FLAGS>
static ess_status launch_classify(ess_cuda_ctx *c, const classify_args &a, ess_error *err)
{
    dim3 block(CL_TX, CL_TY, 1);
    dim3 grid((unsigned)((a.dx + CL_TX - 1) / CL_TX), (unsigned)((a.dy + CL_TY - 1) / CL_TY),
              (unsigned)((a.dz + CL_ZR - 1) / CL_ZR));
    if (c->d_linear && sizeof(T) == 1 && c->classify_packed) {
        dim3 g8((unsigned)((a.dx + C8_W - 1) / C8_W), grid.y, grid.z);
        classify_u8_kernel<FLAGS><<<g8, block, 0, c->stream>>>((const uint8_t *)c->d_linear, c->lin_pitch, a);
    } else if (c->d_linear) {
        ess_linear_reader<T> rd = {(const T *)c->d_linear, (int)c->lin_pitch, a.dy};
        classify_kernel<T, ess_linear_reader<T>, FLAGS><<<grid, block, 0, c->stream>>>(rd, a);
    } else {
        ess_texture_reader<T> rd = {c->tex_point};
        classify_kernel<T, ess_texture_reader<T>, FLAGS><<<grid, block, 0, c->stream>>>(rd, a);
    }
    ESS_CU_LAUNCH(err, "classify kernel");
    return ESS_OK;
}

void ess_cuda_free_classify(ess_cuda_ctx *c)
{
    if (c->d_maskbits) cudaFree(c->d_maskbits);
    c->d_maskbits = NULL;
    c->maskbits_cap = 0;
}

/* The arguments of a pass over the whole volume with neither a mask nor
 * brick flags (the callers add theirs), the launch-grid limits checked and
 * the counters zeroed. */
static ess_status classify_prepare(ess_cuda_ctx *c, classify_args *a, ess_error *err)
{
    if (!c->vol || !c->have_tf)
        return ess_fail(err, ESS_E_INTERNAL, "cuda classify: called before load_volume/set_tf");
    a->dx = c->dims[0];
    a->dy = c->dims[1];
    a->dz = c->dims[2];
    a->lut = c->lut;
    a->prefix = c->d_prefix;
    a->counters = c->d_counters;
    a->words_per_row = (uint32_t)((a->dx + 31) / 32);
    a->maskbits = NULL;
    a->bflags = NULL;
    a->bB = 1;
    a->nbx = a->nby = 0;
    if ((a->dy + CL_TY - 1) / CL_TY > 65535 || (a->dz + CL_ZR - 1) / CL_ZR > 65535)
        return ess_fail(err, ESS_E_BACKEND, "cuda classify: volume too tall for the launch grid");
    ESS_CU(err, cudaMemsetAsync(c->d_counters, 0, 2 * sizeof(unsigned long long), c->stream),
           "cudaMemsetAsync(classify counters)");
    return ESS_OK;
}

/* The pass for the volume's voxel type; FLAGS: the brick-vote variant. */
template <bool FLAGS> static ess_status classify_launch(ess_cuda_ctx *c, const classify_args &a, ess_error *err)
{
    switch (c->dtype) {
    case ESS_VOXEL_U8: return launch_classify<unsigned char, FLAGS>(c, a, err);
    case ESS_VOXEL_U16: return launch_classify<unsigned short, FLAGS>(c, a, err);
    case ESS_VOXEL_I16: return launch_classify<short, FLAGS>(c, a, err);
    default: return launch_classify<float, FLAGS>(c, a, err);
    }
}

ess_status ess_cuda_classify_bricks(ess_cuda_ctx *c, uint32_t B, uint8_t *d_flags, ess_error *err)
{
    if (B < 1 || B > (1u << 30)) return ess_fail(err, ESS_E_INTERNAL, "cuda classify: brick size %u", B);
    classify_args a;
    ess_status st = classify_prepare(c, &a, err);
    if (st) return st;
    a.bflags = d_flags;
    a.bB = (int)B;
    a.nbx = (int)(((int64_t)a.dx + B - 1) / B);
    a.nby = (int)(((int64_t)a.dy + B - 1) / B);
    return classify_launch<true>(c, a, err);
}

/* The pass with the bit mask only (the k-d builders' occupancy, kd_cells.cu):
 * the layout classify's mask download reads, left on the device. */
ess_status ess_cuda_classify_maskbits(ess_cuda_ctx *c, uint32_t *d_bits, ess_error *err)
{
    if (!d_bits) return ess_fail(err, ESS_E_INTERNAL, "cuda classify: no bit mask given");
    classify_args a;
    ess_status st = classify_prepare(c, &a, err);
    if (st) return st;
    a.maskbits = d_bits;
    return classify_launch<false>(c, a, err);
}

ess_status ess_cuda_classify(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                             ess_error *err)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    ess_status st = ess_cuda_enter(c, err);
    if (st) return st;
    classify_args a;
    st = classify_prepare(c, &a, err);
    if (st) return st;
    size_t words = (size_t)a.words_per_row * (size_t)a.dy * (size_t)a.dz;
    if (mask) {
        st = ess_cuda_reserve((void **)&c->d_maskbits, &c->maskbits_cap, words * sizeof(uint32_t),
                              "occupancy bit mask", err);
        if (st) return st;
        a.maskbits = c->d_maskbits;
    }
    ESS_CU(err, cudaEventRecord(c->ev0, c->stream), "cudaEventRecord(classify start)");
    st = classify_launch<false>(c, a, err);
    if (st) return st;
    ESS_CU(err, cudaEventRecord(c->ev1, c->stream), "cudaEventRecord(classify end)");
    double ms = 0.0;
    st = ess_cuda_elapsed(c, "classify kernel", &ms, err);
    if (st) return st;
    ess_phases_add(ph, "classify", ms);

    unsigned long long cnt[2];
    ESS_CU(err, ess_cuda_copy(c, cnt, c->d_counters, sizeof cnt, cudaMemcpyDeviceToHost),
           "cudaMemcpyAsync(classify counters)");
    if (res) {
        res->occupied_voxels = cnt[0];
        res->nonempty_bricks = cnt[1];
        res->bricks = (uint64_t)((a.dx + 7) / 8) * (uint64_t)((a.dy + 7) / 8) * (uint64_t)((a.dz + 7) / 8);
    }

    if (mask) {
        /* Bits to bytes on the host, one z-slab at a time through a bounded
         * buffer. */
        double t0 = ess_cuda_now_ms();
        size_t row_words = a.words_per_row, slab_rows = ((size_t)16 << 20) / (row_words * 4);
        if (slab_rows == 0) slab_rows = 1;
        size_t rows = (size_t)a.dy * (size_t)a.dz;
        if (slab_rows > rows) slab_rows = rows;
        uint32_t *hb = (uint32_t *)malloc(slab_rows * row_words * sizeof(uint32_t));
        if (!hb) return ess_fail(err, ESS_E_NOMEM, "cuda classify: out of host memory for the mask");
        for (size_t r0 = 0; r0 < rows; r0 += slab_rows) {
            size_t nr = rows - r0 < slab_rows ? rows - r0 : slab_rows;
            cudaError_t e = ess_cuda_copy(c, hb, c->d_maskbits + r0 * row_words, nr * row_words * 4,
                                       cudaMemcpyDeviceToHost);
            if (e != cudaSuccess) {
                free(hb);
                return ess_cuda_fail(err, e, "cudaMemcpyAsync(occupancy mask rows %zu..%zu)", r0, r0 + nr);
            }
            for (size_t r = 0; r < nr; r++) {
                uint8_t *dst = mask + (r0 + r) * (size_t)a.dx;
                const uint32_t *src = hb + r * row_words;
                for (int xx = 0; xx < a.dx; xx++) dst[xx] = (uint8_t)((src[xx >> 5] >> (xx & 31)) & 1u);
            }
        }
        free(hb);
        ess_phases_add(ph, "mask download", ess_cuda_now_ms() - t0);
    }
    return ESS_OK;
}
