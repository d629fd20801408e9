/* The CUDA backend's context and its error plumbing, shared by the plugin's
 * translation units (backend.cu, volume.cu, classify.cu, grid.cu, lbvh.cu,
 * kd_cells.cu, kd_binned.cu, kd_parallel.cu, hybrid.cu, render.cu).
 *
 * The files are compiled separately without relocatable device code, so
 * everything device-side that two files need lives in headers (render.cuh)
 * and every kernel takes its inputs as parameters, never as __constant__ or
 * __device__ globals. */
#ifndef ESSBENCH_CUDA_BACKEND_CUH
#define ESSBENCH_CUDA_BACKEND_CUH

#include <cuda_runtime.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <time.h>

#include "essbench/backend.h"
#include "essbench/classify.h"
#include "essbench/kd_rule.h"

/* Pinned staging for the upload: two buffers of this size, so that the host
 * copy of one slab overlaps the device copy of the previous. */
#define ESS_CUDA_STAGING_BYTES ((size_t)32 << 20)
/* The linear copy's row layout: ESS_CUDA_LIN_LEAD elements of the first
 * voxel, the row, then copies of the last voxel up to a pitch that is a
 * multiple of 16 elements with at least 4 of them after the row. Reading x
 * in [-4, pitch-4) is then clamp-to-edge for free, and word loads of
 * uint8 rows are aligned. */
#define ESS_CUDA_LIN_LEAD 4u
static inline uint32_t ess_cuda_lin_pitch(uint64_t dx) { return (uint32_t)((dx + 8u + 15u) & ~(uint64_t)15u); }

/* Device memory left free after the volume for the grid, masks and images. */
#define ESS_CUDA_RESERVE_BYTES ((size_t)512 << 20)

/* How the lanes of a warp walk a tree (render.cu, tree.cuh;
 * ESSBENCH_CUDA_TREE = lane | warp | spans (hybrids only); TREE_AUTO: per
 * structure). TREE_ONE, never asked for: the default for a hybrid whose
 * tree is one leaf. */
enum { TREE_AUTO, TREE_LANE, TREE_WARP, TREE_SPANS, TREE_ONE };

typedef struct ess_cuda_grid {
    uint32_t cell;            /* 0: no grid */
    uint32_t cells[3];
    uint64_t count;
    float *d_range;           /* 2*count, min/max per cell */
    uint8_t *d_visible;       /* count */
    int ranges_valid;         /* d_range belongs to the loaded volume and cell */
    int flags_valid;          /* d_visible belongs to d_range and the current TF */
    uint64_t visible_count;
    /* What build() last gave the caller: use_accel recognises it by these. */
    const uint8_t *host_visible;
    const float *host_range;
} ess_cuda_grid;

/* The LBVH built here (lbvh.cu): the node array stays on the device for the
 * renderer, the scratch of the build is kept for the next build. */
#define ESS_CUDA_LBVH_EVENTS 16
typedef struct ess_cuda_lbvh {
    uint8_t *d_flags;          /* one byte per brick */
    size_t flags_cap;
    void *d_scratch;           /* keys, inner nodes, parents, chains, CUB temp */
    size_t scratch_cap;
    ess_node *d_nodes;         /* the tree in the common format */
    size_t nodes_cap;          /* bytes allocated */
    uint32_t count;            /* nodes of the last build */
    int height_bound;          /* the tree's height is at most this */
    int valid;                 /* d_nodes holds the last build for the loaded volume */
    /* What build() last gave the caller: use_accel recognises it by these. */
    const ess_node *host_nodes;
    ess_node first, last;
    cudaEvent_t ev[ESS_CUDA_LBVH_EVENTS]; /* phase boundaries */
} ess_cuda_lbvh;

/* The k-d tree builders' device memory (kd_cells.cu, kd_binned.cu,
 * kd_parallel.cu, hybrid.cu): grown on demand, kept for the next build,
 * freed by destroy (ess_cuda_free_kd). Every build recomputes the cells, so
 * nothing here outlives a build in meaning, only in allocation. */
#define ESS_CUDA_KD_EVENTS 4
typedef struct ess_cuda_kd {
    /* kd_cells.cu: the non-empty 8^3 macro cells, sorted by Morton code:
     * keys[cur] (codes) and boxes[cur] (packed cell-local tight boxes); the
     * other pair is the sort's second buffer, which the parallel builder
     * reuses for its partition (after which the sorted order is gone). */
    void *d_cells;
    size_t cells_cap;
    uint64_t *keys[2];
    uint32_t *boxes[2];
    int cur;
    uint64_t n;                /* non-empty cells of the last cells pass */
    ess_kd_box root;           /* the union of their boxes (the cells kernel's; ess_cuda_kd_root) */
    int32_t ncell[3];          /* cells per axis */
    void *d_small;             /* counters, a union box, a readback block */
    void *h_small;             /* pinned host side of the readbacks */
    /* kd_parallel.cu: per-build arrays (sized by n) and per-level arrays
     * (grown to the widest level) */
    void *d_work;
    size_t work_cap;
    void *d_lvl[2];
    size_t lvl_cap[2];
    void *d_dec;
    size_t dec_cap;
    void *d_child;
    size_t child_cap;
    void *d_slots;
    size_t slots_cap;
    int slots_dirty;           /* a build stopped with slots in use: clear them first */
    void *d_out;
    size_t out_cap;
    void *d_tasks;             /* the tasks' records (kd_level.cuh's kp_task) */
    size_t tasks_cap;
    void *d_built;             /* the tasks' nodes (ess_build_node) */
    size_t built_cap;
    uint32_t task_epoch;       /* the last build's mark of a ready record */
    unsigned task_blocks;      /* the task kernel's grid: what the device holds at once */
    uint32_t task_cache;       /* cells: the task kernel's block caches (kd_tasks.cuh) */
    /* kd_binned.cu: one node's slots */
    void *d_node_slots;
    /* hybrid.cu: the grid's flags */
    uint8_t *d_flags;
    size_t flags_cap;
    cudaEvent_t ev[ESS_CUDA_KD_EVENTS];
} ess_cuda_kd;

typedef struct ess_cuda_ctx {
    int device;
    ess_filter filter;
    int will_render;           /* 0: build only, so no texture array (linear copy only) */
    unsigned render_block;     /* threads per render block: 128 or 256 */
    int smem_tf;               /* TF alpha pairs in shared memory where they fit */
    int tree_mode;             /* TREE_AUTO, TREE_LANE, TREE_WARP or TREE_SPANS */
    int classify_packed;       /* uint8: the four-voxels-per-thread kernel */
    unsigned kd_small;         /* cells: the parallel k-d builder's small nodes (kd_level.cuh's kp_small) */
    unsigned kd_tasks;         /* cells: the parallel k-d builder's narrow nodes, 0 no tasks (kp_wide) */
    int kd_host_numbering;     /* 1: the tasks' nodes numbered on the host */
    int kd_pdl;                /* the parallel k-d builder's level kernels by programmatic
                                  dependent launch: 1 yes, 0 no (also ESSBENCH_CUDA_KD_NO_PDL=1),
                                  -1 not decided yet (kd_parallel.cu, at the first build) */
    char device_name[256];
    size_t total_mem;
    int max_tex3d[3];

    cudaStream_t stream;
    cudaEvent_t ev0, ev1;

    /* The volume. */
    const ess_volume *vol;
    int dims[3];
    uint64_t voxels;
    ess_voxel_type dtype;      /* element type on the device (F64 becomes F32) */
    size_t esize;              /* bytes of one device element */
    cudaArray_t array;
    cudaTextureObject_t tex_filter;  /* linear filtering, normalised float for integers */
    cudaTextureObject_t tex_point;   /* point sampling, element type */
    float hw_scale;            /* normalised texture value -> data units */
    void *d_linear;            /* x-fastest copy for classify/ranges (NULL if it didn't fit):
                                  rows of lin_pitch elements, voxel x at element
                                  ESS_CUDA_LIN_LEAD + x, the padding on both sides
                                  holding copies of the row's edge voxels */
    uint32_t lin_pitch;        /* elements per row of d_linear */

    /* The transfer function. */
    int have_tf;
    float4 *d_tf;
    uint32_t *d_prefix;        /* entries+1 running counts of alpha > 0 */
    uint32_t tf_cap;           /* entries allocated */
    ess_tf_lut lut;            /* rgba points to d_tf */
    uint64_t tf_serial;        /* bumped by every set_tf */

    /* Our grid (built here) and the structure render uses. */
    ess_cuda_grid grid;
    ess_structure_kind use_kind;
    const uint8_t *d_use_visible; /* d_visible of ours, or d_foreign */
    uint32_t use_cell, use_cells[3];
    uint8_t *d_foreign;
    uint64_t foreign_cap;

    /* Trees: ours (built here) and the one render traverses (KD, LBVH,
     * HYBRID): d_use_nodes is lbvh.d_nodes or d_tree_foreign, NULL for an
     * empty tree; use_stack is the traversal stack the tree's height needs. */
    ess_cuda_lbvh lbvh;
    ess_cuda_kd kd;
    ess_node *d_tree_foreign;
    size_t tree_foreign_cap;   /* nodes */
    const ess_node *d_use_nodes;
    uint32_t use_node_count;
    int use_stack;
    int use_stale;             /* the tree (or our grid's flags) in use was rebuilt: use_accel again */

    /* Scratch. */
    float4 *d_image;
    size_t image_cap;          /* pixels */
    unsigned long long *d_counters; /* 4 counters */
    uint32_t *d_maskbits;
    size_t maskbits_cap;       /* bytes (ess_cuda_reserve and kd_reserve both count bytes) */
} ess_cuda_ctx;

/* A failed CUDA call: the message names the call and what it was for, and an
 * allocation failure is "out of memory" (ESS_E_NOMEM), anything else
 * ESS_E_INTERNAL. The error is read off (and non-sticky errors cleared) so the
 * context stays usable after e.g. a failed allocation. */
#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static inline ess_status ess_cuda_fail(ess_error *err, cudaError_t e, const char *fmt, ...)
{
    char what[640];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    (void)cudaGetLastError();
    ess_status st = (e == cudaErrorMemoryAllocation) ? ESS_E_NOMEM : ESS_E_INTERNAL;
    return ess_fail(err, st, "%s: %s", what, cudaGetErrorString(e));
}

/* ESS_CU(err, call, "what %d", ...): return the failure from the enclosing
 * function. The call text itself is part of the message. */
#define ESS_CU(err, call, ...)                                                              \
    do {                                                                                    \
        cudaError_t ess_e_ = (call);                                                        \
        if (ess_e_ != cudaSuccess) return ess_cuda_fail((err), ess_e_, __VA_ARGS__);        \
    } while (0)

/* After a launch: the launch error (bad configuration) now, the execution
 * error at the next synchronisation (named by the caller there). */
#define ESS_CU_LAUNCH(err, name) ESS_CU(err, cudaGetLastError(), "launch of %s", name)

static inline double ess_cuda_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static inline double ess_cuda_gib(double bytes) { return bytes / (1024.0 * 1024.0 * 1024.0); }

/* Formats a byte count as "1.0 GiB" / "12.0 MiB" / "512 B" into buf. */
static inline const char *ess_cuda_size_str(char *buf, size_t len, double bytes)
{
    if (bytes >= 1024.0 * 1024.0 * 1024.0) snprintf(buf, len, "%.1f GiB", ess_cuda_gib(bytes));
    else if (bytes >= 1024.0 * 1024.0) snprintf(buf, len, "%.1f MiB", bytes / (1024.0 * 1024.0));
    else if (bytes >= 1024.0) snprintf(buf, len, "%.1f KiB", bytes / 1024.0);
    else snprintf(buf, len, "%.0f B", bytes);
    return buf;
}

/* Elapsed milliseconds between the context's two events (already recorded
 * around the work); synchronises on ev1 and names `what` on failure. */
static inline ess_status ess_cuda_elapsed(ess_cuda_ctx *c, const char *what, double *ms, ess_error *err)
{
    float f = 0.0f;
    ESS_CU(err, cudaEventSynchronize(c->ev1), "%s", what);
    ESS_CU(err, cudaEventElapsedTime(&f, c->ev0, c->ev1), "cudaEventElapsedTime(%s)", what);
    *ms = (double)f;
    return ESS_OK;
}

/* Every transfer goes through the context's stream and is waited for: the
 * stream is non-blocking, so a plain cudaMemcpy (legacy default stream)
 * would not be ordered with the kernels, and a pageable host-to-device copy
 * returns before its DMA has landed. */
static inline cudaError_t ess_cuda_copy(ess_cuda_ctx *c, void *dst, const void *src, size_t bytes,
                                        cudaMemcpyKind kind)
{
    cudaError_t e = cudaMemcpyAsync(dst, src, bytes, kind, c->stream);
    return e == cudaSuccess ? cudaStreamSynchronize(c->stream) : e;
}

/* Grows a device buffer to at least bytes (contents not kept). */
static inline ess_status ess_cuda_reserve(void **p, size_t *cap, size_t bytes, const char *what,
                                          ess_error *err)
{
    if (*p && *cap >= bytes) return ESS_OK;
    if (*p) cudaFree(*p);
    *p = NULL;
    *cap = 0;
    char sz[32];
    ESS_CU(err, cudaMalloc(p, bytes ? bytes : 1), "cudaMalloc(%s %s)", what,
           ess_cuda_size_str(sz, sizeof sz, (double)bytes));
    *cap = bytes;
    return ESS_OK;
}

/* Per-file entry points behind the ops table (backend.cu). */
ess_status ess_cuda_load_volume(void *ctx, const ess_volume *vol, ess_phases *ph, ess_error *err);
ess_status ess_cuda_set_tf(void *ctx, const ess_tf *tf, ess_error *err);
void ess_cuda_free_volume(ess_cuda_ctx *c);
void ess_cuda_free_tf(ess_cuda_ctx *c);
ess_status ess_cuda_classify(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                             ess_error *err);
void ess_cuda_free_classify(ess_cuda_ctx *c);
/* The 27-neighbourhood classification with one flag byte per brick of edge
 * B (x fastest, clipped at the far faces) set where the brick holds an
 * occupied region; d_flags must be zero. Asynchronous on the stream. */
ess_status ess_cuda_classify_bricks(ess_cuda_ctx *c, uint32_t B, uint8_t *d_flags, ess_error *err);
ess_status ess_cuda_grid_build(ess_cuda_ctx *c, const ess_build_params *params, ess_accel *out,
                               ess_phases *ph, ess_error *err);
void ess_cuda_free_grid(ess_cuda_ctx *c);
ess_status ess_cuda_lbvh_build(ess_cuda_ctx *c, const ess_build_params *params, ess_hierarchy *tree,
                               ess_phases *ph, ess_error *err);
void ess_cuda_free_lbvh(ess_cuda_ctx *c);
/* The per-voxel occupancy as bits into d_bits: words of 32 voxels along x,
 * ceil(dims[0]/32) words per row, rows (y, z) with y fastest, bits past the
 * row's end zero. Asynchronous on the stream. */
ess_status ess_cuda_classify_maskbits(ess_cuda_ctx *c, uint32_t *d_bits, ess_error *err);
/* k-d trees on the macro-cell raster (kd_rule.h): builder is
 * ESS_KD_BUILDER_BINNED or ESS_KD_BUILDER_PARALLEL (backend.cu resolves the
 * default and refuses the sweep). ess_cuda_kd_build validates the
 * parameters, runs the cells pass (phases classify, cells) and the builder
 * (split, download); it leaves the occupancy bits in c->d_maskbits. */
ess_status ess_cuda_kd_build(ess_cuda_ctx *c, const ess_build_params *p, int builder, ess_hierarchy *tree,
                             ess_phases *ph, ess_error *err);
ess_status ess_cuda_kd_cells(ess_cuda_ctx *c, ess_phases *ph, ess_error *err);
/* The union of all cell boxes (the root's tight box), as the last cells
 * pass read it back with its count: no launch; needs n > 0. */
ess_status ess_cuda_kd_root(ess_cuda_ctx *c, int32_t lo[3], int32_t hi[3], ess_error *err);
ess_status ess_cuda_kd_binned(ess_cuda_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                              ess_error *err);
ess_status ess_cuda_kd_parallel(ess_cuda_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                                ess_error *err);
/* Hybrid: the tree of p by builder plus the grid of p->cell cells (flags
 * only) from the same occupancy. */
ess_status ess_cuda_hybrid_build(ess_cuda_ctx *c, const ess_build_params *p, int builder, ess_accel *out,
                                 ess_phases *ph, ess_error *err);
void ess_cuda_free_kd(ess_cuda_ctx *c);
ess_status ess_cuda_use_accel(void *ctx, const ess_accel *accel, ess_phases *ph, ess_error *err);
ess_status ess_cuda_render(void *ctx, const ess_camera *cam, const ess_render_params *rp,
                           float *rgba, ess_frame_result *res, ess_error *err);
void ess_cuda_free_render(ess_cuda_ctx *c);

/* Each op starts by making the context's device current: the runtime's
 * current device is per host thread, and the caller may use several. */
static inline ess_status ess_cuda_enter(ess_cuda_ctx *c, ess_error *err)
{
    ESS_CU(err, cudaSetDevice(c->device), "cudaSetDevice(%d)", c->device);
    return ESS_OK;
}

#endif
