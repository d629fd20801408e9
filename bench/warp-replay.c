/* bench/warp-replay.c: replays on the CPU how the warps of the CUDA renderer
 * walk a tree (src/backend_cuda/tree.cuh), from a tree dump, and counts the
 * steps a warp executes: a model of SIMT cost, for deciding between
 * traversals before a GPU is at hand (it predicted the warp walk's gain
 * that bench/RESULTS.md measured on 2026-12-15). Not a benchmark: it counts,
 * it does not time.
 *
 *   essbench run ... --structure kd-mls32 --dump-tree T.csv
 *   make build/warp-replay        (part of `make all`)
 *   build/warp-replay T.csv DX DY DZ [FRAME FRAMES [SIZE [STEP]]]
 *
 * The volume is DX x DY x DZ with unit spacing; the view is frame FRAME of
 * an orbit of FRAMES (default 3 of 36) at SIZE x SIZE pixels (1024) and the
 * lattice step STEP (0.5); warps are 8x4-pixel tiles as in render.cu.
 *
 * Lane walk (TREE_LANE): each lane's loop, one node per iteration; the warp
 * executes iteration i for all its lanes together and marches the leaves
 * its lanes reach at iteration i one after another, so it pays, per
 * iteration, the longest of those leaves. Warp walk (TREE_WARP): one node
 * per step for the warp (the union of its lanes' traversals), each leaf
 * marched by the lanes inside it, the warp paying the longest. Printed per
 * warp: node steps and sample steps of both, and per ray the mean samples.
 * Exit status 1 if a ray takes different samples in the two walks or two
 * siblings hit by one ray are separated by no plane the view's direction
 * crosses (the warp walk would then hand over to the lanes).
 *
 * For hybrids (a kd-shallow dump) it also prints what the span walk of
 * render.cu sees: the leaves with samples a ray meets (each a restart of
 * the walk through the cells), how many of them begin at the sample where
 * the one before ended (a span that could go on without a restart), and
 * how many within a cell's worth of steps (ess_hybrid_join_gap: the
 * hybrid joins those to the walk before), and the lattice steps a ray
 * skips between leaves: the empty space the tree saves the walk through
 * the cells (about steps * STEP / CELL cells). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/camera.h"

typedef struct node {
    float lo[3], hi[3];
    uint32_t first_child; /* 0: a leaf */
} node;

static node *nodes;

#define MAX_STEPS 200000
#define STACK 512

/* Leaves with samples (spans), those beginning where the one before ended
 * (joins), those beginning at most ess_hybrid_join_gap after it at the run's
 * default cell of 16 (the hybrid walks them on without a restart: near),
 * and the lattice steps between a ray's leaves (gap_steps). */
#define REPLAY_CELL 16u
typedef struct span_stats {
    long spans, joins, near, gap_steps;
} span_stats;

/* One ray's lane walk: log[i] = samples of the leaf reached at iteration i
 * (0: an inner node or a leaf without new samples). Returns the iterations;
 * *samples: the ray's total; its spans added to *sp_st. The traversal of
 * tree.cuh's ess_cuda_tree_lane. */
static int lane_walk(const ess_ray *r, float t0, float t1, float dt, int *log, long *samples, span_stats *sp_st)
{
    const float eps = 1e-4f * dt;
    int32_t cursor = 0, k_end = ess_lattice_first(t1, t0, dt), last_end = -1;
    uint32_t stack[STACK];
    int sp = 0, n = 0;
    float ta, tb;
    *samples = 0;
    if (!ess_ray_box(r, nodes[0].lo, nodes[0].hi, &ta, &tb)) return 0;
    uint32_t cur = 0;
    for (;;) {
        const node *c = &nodes[cur];
        int popping = 1;
        if (n >= MAX_STEPS) return n;
        if (c->first_child == 0) {
            int32_t k0 = ess_lattice_first(ta - eps, t0, dt), k1 = ess_lattice_first(tb + eps, t0, dt);
            if (k0 < cursor) k0 = cursor;
            if (k1 > k_end) k1 = k_end;
            log[n++] = k1 > k0 ? k1 - k0 : 0;
            if (k1 > k0) {
                sp_st->spans++;
                if (last_end >= 0) {
                    sp_st->joins += k0 == last_end;
                    sp_st->near += k0 - last_end <= ess_hybrid_join_gap(REPLAY_CELL, dt);
                    sp_st->gap_steps += k0 - last_end;
                }
                last_end = k1;
                cursor = k1;
                *samples += k1 - k0;
            }
        } else {
            log[n++] = 0;
            const node *c0 = &nodes[c->first_child], *c1 = c0 + 1;
            float e0, x0, e1, x1;
            int h0 = ess_ray_box(r, c0->lo, c0->hi, &e0, &x0) && x0 >= t0;
            int h1 = ess_ray_box(r, c1->lo, c1->hi, &e1, &x1) && x1 >= t0;
            if (h0 || h1) {
                int one = h0 && h1 ? e1 < e0 : h1;
                if (h0 && h1 && sp < STACK) stack[sp++] = c->first_child + (one ? 0u : 1u);
                ta = one ? e1 : e0;
                tb = one ? x1 : x0;
                cur = c->first_child + (one ? 1u : 0u);
                popping = 0;
            }
        }
        while (popping) {
            if (sp == 0) return n;
            cur = stack[--sp];
            if (nodes[cur].first_child || ess_ray_box(r, nodes[cur].lo, nodes[cur].hi, &ta, &tb)) popping = 0;
        }
    }
}

/* tree.cuh's ess_cuda_plane_order. */
static int plane_order(const node *c0, const node *c1, const float d[3])
{
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0.0f) continue;
        if (c0->hi[a] <= c1->lo[a]) return d[a] > 0.0f ? 0 : 1;
        if (c1->hi[a] <= c0->lo[a]) return d[a] > 0.0f ? 1 : 0;
    }
    return -1;
}

/* The warp walk of 32 rays (live[l]: lane l has a ray in the volume);
 * adds its node and sample steps and each lane's samples. Returns 0, or -1
 * where the order of two siblings hit by one ray was left to the lanes. */
static int warp_walk(const ess_ray *r, const int *live, const float *t0, const float *t1, float dt, long *steps,
                     long *sample_steps, long *samples)
{
    const float eps = 1e-4f * dt;
    int32_t cursor[32], k_end[32];
    int hit[32];
    float ta[32], tb[32];
    uint32_t stack[STACK];
    uint32_t bits[STACK]; /* the lanes hitting each pushed node */
    int sp = 0, any = 0;
    for (int l = 0; l < 32; l++) {
        cursor[l] = 0;
        samples[l] = 0;
        k_end[l] = live[l] ? ess_lattice_first(t1[l], t0[l], dt) : 0;
        hit[l] = live[l] && ess_ray_box(&r[l], nodes[0].lo, nodes[0].hi, &ta[l], &tb[l]);
        any |= hit[l];
    }
    if (!any) return 0;
    uint32_t cur = 0;
    for (;;) {
        const node *c = &nodes[cur];
        (*steps)++;
        if (c->first_child == 0) {
            int longest = 0;
            for (int l = 0; l < 32; l++) {
                if (!hit[l]) continue;
                int32_t k0 = ess_lattice_first(ta[l] - eps, t0[l], dt), k1 = ess_lattice_first(tb[l] + eps, t0[l], dt);
                if (k0 < cursor[l]) k0 = cursor[l];
                if (k1 > k_end[l]) k1 = k_end[l];
                if (k1 <= k0) continue;
                cursor[l] = k1;
                samples[l] += k1 - k0;
                if (k1 - k0 > longest) longest = k1 - k0;
            }
            *sample_steps += longest;
        } else {
            const node *c0 = &nodes[c->first_child], *c1 = c0 + 1;
            int h0[32], h1[32], any0 = 0, any1 = 0, both = 0;
            float e0[32], x0[32], e1[32], x1[32];
            for (int l = 0; l < 32; l++) {
                h0[l] = hit[l] && ess_ray_box(&r[l], c0->lo, c0->hi, &e0[l], &x0[l]) && x0[l] >= t0[l];
                h1[l] = hit[l] && ess_ray_box(&r[l], c1->lo, c1->hi, &e1[l], &x1[l]) && x1[l] >= t0[l];
                any0 |= h0[l];
                any1 |= h1[l];
                both |= h0[l] && h1[l];
            }
            if (any0 || any1) {
                int first = any0 ? 0 : 1;
                if (both) {
                    first = plane_order(c0, c1, r[0].d);
                    if (first < 0) return -1;
                }
                if (any0 && any1 && sp < STACK) {
                    uint32_t b = 0;
                    for (int l = 0; l < 32; l++)
                        if (first ? h0[l] : h1[l]) b |= 1u << l;
                    bits[sp] = b;
                    stack[sp++] = c->first_child + (first ? 0u : 1u);
                }
                for (int l = 0; l < 32; l++) {
                    hit[l] = first ? h1[l] : h0[l];
                    ta[l] = first ? e1[l] : e0[l];
                    tb[l] = first ? x1[l] : x0[l];
                }
                cur = c->first_child + (uint32_t)first;
                continue;
            }
        }
        for (;;) {
            if (sp == 0) return 0;
            sp--;
            cur = stack[sp];
            any = 0;
            for (int l = 0; l < 32; l++) {
                hit[l] = (bits[sp] >> l) & 1u;
                if (hit[l] && nodes[cur].first_child == 0)
                    hit[l] = ess_ray_box(&r[l], nodes[cur].lo, nodes[cur].hi, &ta[l], &tb[l]);
                any |= hit[l];
            }
            if (any) break;
        }
    }
}

/* The tree dump (--dump-tree .csv): parents before children, children
 * adjacent. Returns the node count, 0 on error. */
static uint32_t load_dump(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        perror(path);
        return 0;
    }
    char line[256];
    uint32_t cap = 1024, count = 0;
    nodes = calloc(cap, sizeof *nodes);
    if (!nodes || !fgets(line, sizeof line, f)) {
        fclose(f);
        return 0;
    }
    while (fgets(line, sizeof line, f)) {
        long id, parent;
        int depth, leaf, b[6];
        if (sscanf(line, "%ld,%ld,%d,%d,%d,%d,%d,%d,%d,%d", &id, &parent, &depth, &leaf, &b[0], &b[1], &b[2], &b[3],
                   &b[4], &b[5]) != 10 || id != (long)count || parent >= id) {
            fprintf(stderr, "%s: bad row %u\n", path, count + 2);
            fclose(f);
            return 0;
        }
        if (count == cap) {
            node *more = realloc(nodes, sizeof *nodes * (size_t)cap * 2);
            if (!more) {
                fclose(f);
                return 0;
            }
            nodes = more;
            cap *= 2;
        }
        for (int a = 0; a < 3; a++) {
            nodes[count].lo[a] = (float)b[a];
            nodes[count].hi[a] = (float)b[3 + a];
        }
        nodes[count].first_child = 0;
        if (parent >= 0 && nodes[parent].first_child == 0) nodes[parent].first_child = count;
        count++;
    }
    fclose(f);
    return count;
}

int main(int argc, char **argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: %s TREE.csv DX DY DZ [FRAME FRAMES [SIZE [STEP]]]\n", argv[0]);
        return 2;
    }
    const uint64_t dims[3] = {strtoull(argv[2], NULL, 10), strtoull(argv[3], NULL, 10), strtoull(argv[4], NULL, 10)};
    const uint32_t frame = argc > 5 ? (uint32_t)atoi(argv[5]) : 3, frames = argc > 6 ? (uint32_t)atoi(argv[6]) : 36;
    const uint32_t size = argc > 7 ? (uint32_t)atoi(argv[7]) : 1024;
    const float dt = argc > 8 ? (float)atof(argv[8]) : 0.5f;
    const uint32_t count = load_dump(argv[1]);
    if (!count || !dims[0] || !dims[1] || !dims[2] || !frames || frame >= frames || size < 8 || !(dt > 0.0f))
        return 2;
    ess_camera cam;
    const double spacing[3] = {1.0, 1.0, 1.0};
    ess_camera_orbit(&cam, dims, spacing, size, size, frame, frames, 0.0);
    static int logs[32][MAX_STEPS];
    long lane_steps = 0, lane_sample_steps = 0, warp_steps = 0, warp_sample_steps = 0, rays = 0, ray_samples = 0;
    long mismatches = 0, handed_over = 0, warps = 0;
    span_stats sp_st = {0, 0, 0, 0};
    for (uint32_t ty = 0; ty + 4 <= size; ty += 4)
        for (uint32_t tx = 0; tx + 8 <= size; tx += 8) {
            ess_ray r[32];
            int live[32], n[32], longest = 0;
            float t0[32], t1[32];
            long lane_samples[32], warp_samples[32];
            const float lo[3] = {0.0f, 0.0f, 0.0f};
            for (int l = 0; l < 32; l++) {
                r[l] = ess_camera_ray(&cam, tx + (uint32_t)(l & 7), ty + (uint32_t)(l >> 3));
                live[l] = ess_ray_box(&r[l], lo, cam.dims, &t0[l], &t1[l]);
                n[l] = live[l] ? lane_walk(&r[l], t0[l], t1[l], dt, logs[l], &lane_samples[l], &sp_st) : 0;
                rays += live[l];
                ray_samples += live[l] ? lane_samples[l] : 0;
                if (n[l] > longest) longest = n[l];
            }
            lane_steps += longest;
            for (int i = 0; i < longest; i++) {
                int most = 0;
                for (int l = 0; l < 32; l++)
                    if (i < n[l] && logs[l][i] > most) most = logs[l][i];
                lane_sample_steps += most;
            }
            if (warp_walk(r, live, t0, t1, dt, &warp_steps, &warp_sample_steps, warp_samples) < 0) {
                handed_over++;
                continue;
            }
            warps++;
            for (int l = 0; l < 32; l++)
                if (live[l] && warp_samples[l] != lane_samples[l]) mismatches++;
        }
    const double w = (double)(size / 8) * (size / 4);
    printf("%u nodes, frame %u of %u, %ux%u, step %g: %ld rays, %.1f samples a ray\n", count, frame, frames, size, size,
           (double)dt, rays, rays ? (double)ray_samples / (double)rays : 0.0);
    printf("lane walk: %.1f node steps, %.1f sample steps a warp\n", (double)lane_steps / w,
           (double)lane_sample_steps / w);
    printf("warp walk: %.1f node steps, %.1f sample steps a warp (%ld warps; %ld handed over to the lanes)\n",
           warps ? (double)warp_steps / (double)warps : 0.0, warps ? (double)warp_sample_steps / (double)warps : 0.0,
           warps, handed_over);
    printf("rays whose samples differ between the walks: %ld\n", mismatches);
    if (rays)
        printf("hybrid span walk: %.2f leaves with samples a ray, %.2f of them beginning where the one before ended, "
               "%.2f within a cell of %u (walks a ray after joining: %.2f); %.2f lattice steps a ray between leaves\n",
               (double)sp_st.spans / (double)rays, (double)sp_st.joins / (double)rays,
               (double)sp_st.near / (double)rays, REPLAY_CELL, (double)(sp_st.spans - sp_st.near) / (double)rays,
               (double)sp_st.gap_steps / (double)rays);
    return mismatches || handed_over ? 1 : 0;
}
