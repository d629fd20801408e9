/* use_accel and render: one thread per pixel, one kernel per (sampler,
 * traversal, TF source). The traversals, one routine each: naive (the whole
 * ray), grid (the DDA, render.cuh), tree (k-d trees and LBVH: the hierarchy
 * traversal of tree.cuh, marching each leaf) and hybrid (the same traversal,
 * walking the grid cells inside each leaf). Trees come in two stack sizes,
 * 64 and 256 entries, picked by use_accel from the tree's height.
 *
 * A block is 16 pixels wide and 4*W tall (W = block threads / 64), each
 * warp an 8x4 tile: rays of a warp stay close, so they fetch neighbouring
 * texels and leave a grid cell at nearly the same sample. The per-frame
 * sample count is summed per warp with shuffles and added with one atomic
 * per warp.
 *
 * Tuning knobs (environment, read at create, which fails on a value not
 * listed here; unset or empty: the default; the defaults are what
 * bench/RESULTS.md measured best on an H100): ESSBENCH_CUDA_BLOCK = 128 |
 * 256 threads per block, ESSBENCH_CUDA_SMEM_TF = 0 | 1 (TF alpha pairs in
 * shared memory when the table has at most ESS_TF_SHARED_MAX_ENTRIES: a
 * 4096-entry table takes 32 KB a block, which costs occupancy and L1),
 * ESSBENCH_CUDA_TREE = lane | warp | spans (tree.cuh, render.cuh; default:
 * warp for k-d trees and LBVHs, spans for hybrids of 2 to
 * 2 * ESS_CUDA_SPANS - 1 nodes, lane for larger ones, and a hybrid of one
 * leaf walks that leaf's cells alone). The other knobs:
 * ESSBENCH_CUDA_PACKED = 0 | 1 (classify.cu), ESSBENCH_CUDA_LINEAR = 0 | 1
 * (volume.cu), ESSBENCH_CUDA_KD_NO_PDL = 0 | 1 and ESSBENCH_CUDA_KD_SMALL =
 * 0 .. 2^20 cells (kd_parallel.cu). */
#include <stdlib.h>
#include <string.h>

#include <type_traits>

#include "backend.cuh"
#include "render.cuh"
#include "tree.cuh"

#define RD_BX 16
#define RD_MAX_THREADS 256

struct render_args {
    ess_camera cam;
    ess_cuda_march m;
    ess_cuda_grid_view g;      /* GRID, HYBRID */
    const ess_node *nodes;     /* TREE, HYBRID; NULL: the empty tree */
    float4 *out;
    unsigned long long *samples;
};

/* Traversals (a kernel's TRAV). Trees also take their stack size (64 or
 * 256) and how the lanes of a warp walk them (MODE, tree.cuh): each lane on
 * its own (TREE_LANE) or the warp's rays together (TREE_WARP). */
enum { TRAV_NAIVE, TRAV_GRID, TRAV_TREE, TRAV_HYBRID };

/* Blocks of RD_MAX_THREADS an SM must hold: 4 caps a thread at 64
 * registers; the hybrid's span walk at 5 (48 registers, a few bytes of
 * spills) keeps the grid kernel's occupancy, which its loop otherwise
 * misses by 11 registers. */
template <int TRAV, int MODE> constexpr int rd_min_blocks()
{
    return TRAV == TRAV_HYBRID && (MODE == TREE_SPANS || MODE == TREE_ONE) ? 5 : 4;
}

template <class S, int TRAV, int STACK, int MODE, bool SMEM_TF>
__global__ void __launch_bounds__(RD_MAX_THREADS, rd_min_blocks<TRAV, MODE>()) render_kernel(S sample, render_args a)
{
    extern __shared__ float2 tf_pairs[];
    const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5;
    const uint32_t rows = blockDim.x / 16u;   /* 4 per pair of warps */
    const uint32_t px = blockIdx.x * RD_BX + (warp & 1) * 8 + (lane & 7);
    const uint32_t py = blockIdx.y * rows + (warp >> 1) * 4 + (lane >> 3);
    typename std::conditional<SMEM_TF, ess_tf_shared, ess_tf_global>::type tf;
    tf.lut = a.m.lut;
    tf.tab = a.m.tf;
    if constexpr (SMEM_TF) {
        ess_tf_shared_fill(tf_pairs, a.m.lut, a.m.tf, threadIdx.x, blockDim.x);
        tf.pairs = tf_pairs;
    }
    uint32_t n = 0;
    const bool in_image = px < a.cam.width && py < a.cam.height;
    ess_ray r = ess_cuda_ray(a.cam, px, py);
    ess_cuda_acc acc = {0.0f, 0.0f, 0.0f, 0.0f};
    const float lo[3] = {0.0f, 0.0f, 0.0f};
    float t0 = 0.0f, t1 = 0.0f;
    const bool live = in_image && ess_ray_box(&r, lo, a.cam.dims, &t0, &t1);
    /* a tree leaf's samples: marched (TREE) or walked through the cells
     * inside the leaf's widened interval, clipped to the volume's (HYBRID,
     * render.c's trace_tree with a grid). The hybrid's walk of a leaf waits
     * in `pend` for the next leaf, which may join it (ess_cuda_leaf_walk). */
    ess_cuda_span pend = {0.0f, 0.0f, -1, 0};
    auto leaf = [&](float ta, float tb, float eps, int32_t k0, int32_t k1) -> int {
        if constexpr (TRAV == TRAV_HYBRID)
            return ess_cuda_leaf_walk(sample, tf, a.m, a.g, r, t0, pend, ess_cuda_leaf_span(ta, tb, eps, t0, t1, k0, k1),
                                      acc, n);
        else
            return ess_cuda_march_range(sample, tf, a.m, r, t0, k0, k1, acc, n);
    };
    /* the last pending walk of a hybrid's lane or warp walk */
    auto flush = [&]() {
        if constexpr (TRAV == TRAV_HYBRID) ess_cuda_leaf_flush(sample, tf, a.m, a.g, r, t0, pend, acc, n);
    };
    if constexpr ((TRAV == TRAV_TREE || TRAV == TRAV_HYBRID) && MODE == TREE_WARP) {
        /* every lane of the warp takes part */
        ess_cuda_trace_tree_warp<STACK>(a.nodes, r, live, t0, t1, a.m.dt, leaf);
        flush();
    } else if constexpr (TRAV == TRAV_HYBRID && MODE == TREE_ONE) {
        /* a tree of one leaf (launch_mode): the lane walk's steps for it,
         * written out, without its stack, callback or span buffer */
        if (live) {
            ess_cuda_tree_ray w = ess_cuda_tree_ray_make(r, true, t0, t1, a.m.dt);
            const ess_cuda_node root = ess_cuda_node_load(a.nodes, 0);
            float ta, tb;
            int32_t k0, k1;
            if (ess_cuda_ray_box(r, w.inv, root.lo, root.hi, ta, tb)) {
                ess_cuda_leaf_samples(w, ta, tb, k0, k1);
                const ess_cuda_span s = ess_cuda_leaf_span(ta, tb, w.eps, t0, t1, k0, k1);
                if (k1 > k0) ess_cuda_walk_cells(sample, tf, a.m, a.g, r, t0, s.from, s.to, k0, k1, acc, n);
            }
        }
    } else if constexpr (TRAV == TRAV_HYBRID && MODE == TREE_SPANS) {
        /* the lane walk's leaves first, as spans (launch_mode: at most
         * ESS_CUDA_SPANS leaves in the tree), then their cells in one loop */
        if (live) {
            ess_cuda_span spans[ESS_CUDA_SPANS + 1];
            int count = 0;
            auto collect = [&](float ta, float tb, float eps, int32_t k0, int32_t k1) -> int {
                ess_cuda_span_add(spans, count, ess_cuda_leaf_span(ta, tb, eps, t0, t1, k0, k1), a.g.join_gap);
                return 0;
            };
            ess_cuda_trace_tree<STACK>(a.nodes, r, t0, t1, a.m.dt, collect);
            spans[count].k_lo = -1;
            if (count) ess_cuda_walk_spans(sample, tf, a.m, a.g, r, t0, spans, acc, n);
        }
    } else if (live) {
        if constexpr (TRAV == TRAV_GRID)
            ess_cuda_march_grid(sample, tf, a.m, a.g, r, t0, t1, acc, n);
        else if constexpr (TRAV == TRAV_TREE || TRAV == TRAV_HYBRID) {
            ess_cuda_trace_tree<STACK>(a.nodes, r, t0, t1, a.m.dt, leaf);
            flush();
        } else
            ess_cuda_march_range(sample, tf, a.m, r, t0, 0, ess_lattice_first(t1, t0, a.m.dt), acc, n);
    }
    if (in_image) a.out[(size_t)py * a.cam.width + px] = make_float4(acc.r, acc.g, acc.b, acc.a);
    unsigned long long s = n;
#pragma unroll
    for (int off = 16; off > 0; off >>= 1) s += __shfl_xor_sync(0xffffffffu, s, off);
    if (lane == 0 && s) atomicAdd(a.samples, s);
}

template <class S, int TRAV, int STACK, int MODE>
static void launch_trav(ess_cuda_ctx *c, const S &s, const render_args &a)
{
    unsigned threads = c->render_block;
    unsigned rows = threads / 16u;
    dim3 blocks((a.cam.width + RD_BX - 1) / RD_BX, (a.cam.height + rows - 1) / rows, 1);
    bool smem = c->smem_tf && a.m.lut.entries <= ESS_TF_SHARED_MAX_ENTRIES;
    size_t shm = smem ? (size_t)(a.m.lut.entries - 1u) * sizeof(float2) : 0;
    if (smem) render_kernel<S, TRAV, STACK, MODE, true><<<blocks, threads, shm, c->stream>>>(s, a);
    else render_kernel<S, TRAV, STACK, MODE, false><<<blocks, threads, 0, c->stream>>>(s, a);
}

/* The warp walk for k-d trees and LBVHs. Not for the hybrid, whose few
 * large leaves each hold a long walk through the cells, which in a warp
 * walk only the lanes inside the leaf would take while the others wait
 * (bench/RESULTS.md: 3x slower); its span walk instead (all of a ray's
 * leaves first, then their cells in one loop: 1.08x the lane walk's fps on
 * N-body 1024^3, H100), or the lane walk where the tree has more leaves
 * than the span buffer holds; a tree of one leaf (kd-shallow's of a sponge)
 * needs neither the buffer nor the stack (TREE_ONE). ESSBENCH_CUDA_TREE
 * overrides. */
template <class S, int TRAV, int STACK>
static void launch_mode(ess_cuda_ctx *c, const S &s, const render_args &a)
{
    int mode = c->tree_mode != TREE_AUTO ? c->tree_mode
               : TRAV != TRAV_HYBRID       ? TREE_WARP
               : c->use_node_count == 1u   ? TREE_ONE
                                           : TREE_SPANS;
    /* spans: hybrids whose every leaf fits the span buffer; trees keep
     * their default */
    if (mode == TREE_SPANS && (TRAV != TRAV_HYBRID || c->use_node_count > 2u * ESS_CUDA_SPANS - 1u))
        mode = TRAV == TRAV_HYBRID ? TREE_LANE : TREE_WARP;
    if (mode == TREE_LANE) launch_trav<S, TRAV, STACK, TREE_LANE>(c, s, a);
    /* (a tree of at most 63 nodes is at most 32 high: the 64-entry stack) */
    else if constexpr (TRAV == TRAV_HYBRID && STACK == 64) {
        if (mode == TREE_SPANS) launch_trav<S, TRAV, STACK, TREE_SPANS>(c, s, a);
        else if (mode == TREE_ONE) launch_trav<S, TRAV, STACK, TREE_ONE>(c, s, a);
        else launch_trav<S, TRAV, STACK, TREE_WARP>(c, s, a);
    } else launch_trav<S, TRAV, STACK, TREE_WARP>(c, s, a);
}

template <class S, int TRAV>
static void launch_tree(ess_cuda_ctx *c, const S &s, const render_args &a, bool big)
{
    if (big) launch_mode<S, TRAV, 256>(c, s, a);
    else launch_mode<S, TRAV, 64>(c, s, a);
}

template <class S>
static void launch_render(ess_cuda_ctx *c, const S &s, const render_args &a, int trav, bool big)
{
    switch (trav) {
    case TRAV_GRID: launch_trav<S, TRAV_GRID, 0, 0>(c, s, a); break;
    case TRAV_TREE: launch_tree<S, TRAV_TREE>(c, s, a, big); break;
    case TRAV_HYBRID: launch_tree<S, TRAV_HYBRID>(c, s, a, big); break;
    default: launch_trav<S, TRAV_NAIVE, 0, 0>(c, s, a); break;
    }
}

void ess_cuda_free_render(ess_cuda_ctx *c)
{
    if (c->d_image) cudaFree(c->d_image);
    c->d_image = NULL;
    c->image_cap = 0;
    if (c->d_counters) cudaFree(c->d_counters);
    c->d_counters = NULL;
    if (c->d_tree_foreign) cudaFree(c->d_tree_foreign);
    c->d_tree_foreign = NULL;
    c->tree_foreign_cap = 0;
    c->d_use_nodes = NULL;
    c->use_node_count = 0;
}

static const char *kind_name(ess_structure_kind k)
{
    switch (k) {
    case ESS_STRUCT_NAIVE: return "naive";
    case ESS_STRUCT_GRID: return "grid";
    case ESS_STRUCT_KD: return "kd";
    case ESS_STRUCT_LBVH: return "lbvh";
    case ESS_STRUCT_HYBRID: return "hybrid";
    default: return "?";
    }
}

/* The grid's flags (of a GRID or HYBRID accel) on the device: ours as they
 * are, a foreign grid's uploaded ("upload" phase). */
static ess_status use_grid(ess_cuda_ctx *c, const ess_grid *g, ess_phases *ph, ess_error *err)
{
    if (g->cell == 0 || !g->visible)
        return ess_fail(err, ESS_E_INTERNAL, "cuda use_accel: grid without cells or flags");
    for (int a = 0; a < 3; a++) {
        uint64_t want = ((uint64_t)c->dims[a] + g->cell - 1) / g->cell;
        if (g->cells[a] != want)
            return ess_fail(err, ESS_E_INTERNAL,
                            "cuda use_accel: grid has %u cells on axis %d, the volume needs %llu",
                            g->cells[a], a, (unsigned long long)want);
    }
    if (g->count != (uint64_t)g->cells[0] * g->cells[1] * g->cells[2])
        return ess_fail(err, ESS_E_INTERNAL, "cuda use_accel: grid count %llu != cells product",
                        (unsigned long long)g->count);

    const ess_cuda_grid *own = &c->grid;
    if (g->visible == own->host_visible && g->range == own->host_range && own->flags_valid &&
        own->cell == g->cell && own->count == g->count && own->visible_count == g->visible_count) {
        /* Our own, just built (the same host arrays build() returned, for
         * the volume and TF still loaded): its flags are on the device
         * already. */
        c->d_use_visible = own->d_visible;
    } else {
        double t0 = ess_cuda_now_ms();
        if (!c->d_foreign || c->foreign_cap < g->count) {
            if (c->d_foreign) cudaFree(c->d_foreign);
            c->d_foreign = NULL;
            c->foreign_cap = 0;
            char sz[32];
            ESS_CU(err, cudaMalloc((void **)&c->d_foreign, (size_t)g->count ? (size_t)g->count : 1),
                   "cudaMalloc(grid flags %s)", ess_cuda_size_str(sz, sizeof sz, (double)g->count));
            c->foreign_cap = g->count;
        }
        ESS_CU(err, ess_cuda_copy(c, c->d_foreign, g->visible, (size_t)g->count, cudaMemcpyHostToDevice),
               "cudaMemcpyAsync(grid flags of %llu cells)", (unsigned long long)g->count);
        ess_phases_add(ph, "upload", ess_cuda_now_ms() - t0);
        c->d_use_visible = c->d_foreign;
    }
    c->use_cell = g->cell;
    memcpy(c->use_cells, g->cells, sizeof c->use_cells);
    return ESS_OK;
}

/* Levels of a checked tree (parents before children), 0 for the empty one;
 * -1 when the scratch cannot be had. */
static int tree_height(const ess_hierarchy *h)
{
    if (h->count == 0) return 0;
    uint8_t *depth = (uint8_t *)calloc(h->count, 1);
    if (!depth) return -1;
    depth[0] = 1;
    int height = 1;
    for (uint32_t i = 0; i < h->count; i++) {
        const uint32_t fc = h->nodes[i].first_child;
        if (!fc) continue;
        depth[fc] = depth[fc + 1] = (uint8_t)(depth[i] + 1);
        if (depth[fc] > height) height = depth[fc];
    }
    free(depth);
    return height;
}

/* The tree (of a KD, LBVH or HYBRID accel) on the device: the LBVH this
 * context just built as it is, anything else checked and uploaded
 * ("upload" phase). */
static ess_status use_tree(ess_cuda_ctx *c, const ess_accel *accel, ess_phases *ph, ess_error *err)
{
    const ess_hierarchy *h = &accel->tree;
    const ess_cuda_lbvh *own = &c->lbvh;
    int height;
    /* the traversal's stack keeps a flag in a node id's top bit */
    if (h->count > ESS_CUDA_HIT)
        return ess_fail(err, ESS_E_NOMEM, "cuda use_accel: %u tree nodes, the renderer takes at most %u", h->count,
                        ESS_CUDA_HIT);
    if (accel->kind == ESS_STRUCT_LBVH && own->valid && h->nodes == own->host_nodes && h->count == own->count &&
        (h->count == 0 || (memcmp(&h->nodes[0], &own->first, sizeof own->first) == 0 &&
                           memcmp(&h->nodes[h->count - 1], &own->last, sizeof own->last) == 0))) {
        /* the host array build() returned, for the volume still loaded */
        c->d_use_nodes = h->count ? own->d_nodes : NULL;
        height = own->height_bound;
    } else {
        ess_status st = ess_hierarchy_check(h, c->dims, err);
        if (st) return st;
        height = tree_height(h);
        if (height < 0) return ess_fail(err, ESS_E_NOMEM, "cuda use_accel: out of host memory for %u nodes", h->count);
        if (h->count == 0) {
            c->d_use_nodes = NULL;
        } else {
            double t0 = ess_cuda_now_ms();
            size_t bytes = (size_t)h->count * sizeof(ess_node);
            ess_status rs = ess_cuda_reserve((void **)&c->d_tree_foreign, &c->tree_foreign_cap, bytes, "tree nodes", err);
            if (rs) return rs;
            ESS_CU(err, ess_cuda_copy(c, c->d_tree_foreign, h->nodes, bytes, cudaMemcpyHostToDevice),
                   "cudaMemcpyAsync(%u tree nodes)", h->count);
            ess_phases_add(ph, "upload", ess_cuda_now_ms() - t0);
            c->d_use_nodes = c->d_tree_foreign;
        }
    }
    c->use_node_count = h->count;
    /* the stack holds at most height - 1 far siblings */
    c->use_stack = height <= 65 ? 64 : 256;
    return ESS_OK;
}

ess_status ess_cuda_use_accel(void *ctx, const ess_accel *accel, ess_phases *ph, ess_error *err)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    ess_status st = ess_cuda_enter(c, err);
    if (st) return st;
    /* Whatever happens below, the previous structure is no longer in use. */
    c->use_kind = ESS_STRUCT_NAIVE;
    c->d_use_visible = NULL;
    c->d_use_nodes = NULL;
    c->use_stale = 0;
    if (!accel || accel->kind == ESS_STRUCT_NAIVE) return ESS_OK;
    if (accel->kind != ESS_STRUCT_GRID && accel->kind != ESS_STRUCT_KD && accel->kind != ESS_STRUCT_LBVH &&
        accel->kind != ESS_STRUCT_HYBRID)
        return ess_fail(err, ESS_E_USAGE, "cuda: cannot render a %s structure", kind_name(accel->kind));
    if (!c->vol) return ess_fail(err, ESS_E_INTERNAL, "cuda use_accel: called before load_volume");
    if (accel->kind == ESS_STRUCT_GRID || accel->kind == ESS_STRUCT_HYBRID) {
        st = use_grid(c, &accel->grid, ph, err);
        if (st) return st;
    }
    if (accel->kind != ESS_STRUCT_GRID) {
        st = use_tree(c, accel, ph, err);
        if (st) {
            c->d_use_visible = NULL;
            return st;
        }
    }
    c->use_kind = accel->kind;
    return ESS_OK;
}

ess_status ess_cuda_render(void *ctx, const ess_camera *cam, const ess_render_params *rp, float *rgba,
                           ess_frame_result *res, ess_error *err)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    ess_status st = ess_cuda_enter(c, err);
    if (st) return st;
    if (!c->vol || !c->have_tf)
        return ess_fail(err, ESS_E_INTERNAL, "cuda render: called before load_volume/set_tf");
    if (!c->array)
        return ess_fail(err, ESS_E_INTERNAL, "cuda render: context was created with will_render = 0");
    if (!(rp->step > 0.0f))
        return ess_fail(err, ESS_E_USAGE, "cuda render: step %g must be > 0", (double)rp->step);
    size_t pixels = (size_t)cam->width * cam->height;
    if (pixels == 0) return ess_fail(err, ESS_E_USAGE, "cuda render: empty image");
    if (c->image_cap < pixels) {
        size_t cap = 0;
        st = ess_cuda_reserve((void **)&c->d_image, &cap, pixels * sizeof(float4), "image", err);
        if (st) {
            c->image_cap = 0;
            return st;
        }
        c->image_cap = pixels;
    }

    render_args a;
    a.cam = *cam;
    a.m.lut = c->lut;
    a.m.tf = c->d_tf;
    a.m.dt = rp->step;
    a.m.ert = rp->ert;
    a.out = c->d_image;
    a.samples = c->d_counters + 3;
    if (c->use_stale)
        return ess_fail(err, ESS_E_INTERNAL,
                        "cuda render: the tree or grid in use was replaced by a later build; call use_accel again");
    const ess_structure_kind kind = c->use_kind;
    const bool big = c->use_stack > 64;
    int trav = TRAV_NAIVE;
    if (kind == ESS_STRUCT_GRID) trav = TRAV_GRID;
    else if (kind == ESS_STRUCT_KD || kind == ESS_STRUCT_LBVH) trav = TRAV_TREE;
    else if (kind == ESS_STRUCT_HYBRID) trav = TRAV_HYBRID;
    memset(&a.g, 0, sizeof a.g);
    a.nodes = NULL;
    if (kind == ESS_STRUCT_GRID || kind == ESS_STRUCT_HYBRID) {
        a.g.visible = c->d_use_visible;
        for (int i = 0; i < 3; i++) a.g.cells[i] = (int)c->use_cells[i];
        a.g.cell = (float)c->use_cell;
        a.g.join_gap = ess_hybrid_join_gap(c->use_cell, rp->step);
    }
    if (trav == TRAV_TREE || trav == TRAV_HYBRID) a.nodes = c->d_use_nodes;
    char what[64];
    snprintf(what, sizeof what, "%s render kernel", kind_name(kind));

    ESS_CU(err, cudaMemsetAsync(a.samples, 0, sizeof(unsigned long long), c->stream),
           "cudaMemsetAsync(sample counter)");
    ESS_CU(err, cudaEventRecord(c->ev0, c->stream), "cudaEventRecord(render start)");
    if (c->filter == ESS_FILTER_HW) {
        ess_sampler_hw s = {c->tex_filter, c->hw_scale};
        launch_render(c, s, a, trav, big);
    } else {
        switch (c->dtype) {
        case ESS_VOXEL_U8: {
            ess_sampler_sw<unsigned char> s = {c->tex_point, {c->dims[0], c->dims[1], c->dims[2]}};
            launch_render(c, s, a, trav, big);
        } break;
        case ESS_VOXEL_U16: {
            ess_sampler_sw<unsigned short> s = {c->tex_point, {c->dims[0], c->dims[1], c->dims[2]}};
            launch_render(c, s, a, trav, big);
        } break;
        case ESS_VOXEL_I16: {
            ess_sampler_sw<short> s = {c->tex_point, {c->dims[0], c->dims[1], c->dims[2]}};
            launch_render(c, s, a, trav, big);
        } break;
        default: {
            ess_sampler_sw<float> s = {c->tex_point, {c->dims[0], c->dims[1], c->dims[2]}};
            launch_render(c, s, a, trav, big);
        } break;
        }
    }
    ESS_CU_LAUNCH(err, what);
    ESS_CU(err, cudaEventRecord(c->ev1, c->stream), "cudaEventRecord(render end)");
    double ms = 0.0;
    st = ess_cuda_elapsed(c, what, &ms, err);
    if (st) return st;
    unsigned long long n = 0;
    ESS_CU(err, ess_cuda_copy(c, &n, a.samples, sizeof n, cudaMemcpyDeviceToHost), "cudaMemcpyAsync(sample counter)");
    if (rgba)
        ESS_CU(err, ess_cuda_copy(c, rgba, c->d_image, pixels * sizeof(float4), cudaMemcpyDeviceToHost),
               "cudaMemcpyAsync(image %ux%u to the host)", cam->width, cam->height);
    if (res) {
        res->ms = ms;
        res->samples = n;
    }
    return ESS_OK;
}
