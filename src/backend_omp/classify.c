/* Occupancy of every voxel region under the TF (the rule of classify.h):
 * the voxel mask of omp_classify and the per-brick flags the LBVH needs at
 * any brick edge B, from the walk of occupancy.h (the code behind the k-d
 * builders' SVT bricks too), so no voxel-sized buffer is needed beyond the
 * optional mask itself (a 2048x2048x1920 volume gets its brick flags in a
 * few MiB of scratch per thread).
 *
 * The walk's units are whole bricks about 32 voxels wide (one brick when
 * B >= 17, cut into boxes when B > 32), so each brick's flag has one writer.
 * With flags only (no mask, no count) a brick is done at its first occupied
 * voxel: the walk stops evaluating its rows, and a brick above 32 skips its
 * remaining boxes. */
#include <stdlib.h>
#include <string.h>

#include "occupancy.h"

#define BRICK 8  /* the bricks omp_classify counts (ess_classify_result) */

typedef struct brick_sink {
    int64_t B;
    int32_t nb[3];
    uint64_t sy, sz;
    uint8_t *flags;
    uint8_t *mask;
} brick_sink;

static inline uint8_t *flag_of(const brick_sink *m, int64_t bx, int64_t by, int64_t bz)
{
    return m->flags + ((uint64_t)bz * (uint64_t)m->nb[1] + (uint64_t)by) * (uint64_t)m->nb[0] + (uint64_t)bx;
}

/* Flags only: a box inside one brick is not wanted once that brick is flagged. */
static int brick_unwanted(void *arg, const int32_t o[3], const int32_t n[3])
{
    const brick_sink *m = arg;
    for (int a = 0; a < 3; a++)
        if (o[a] / m->B != (o[a] + n[a] - 1) / m->B) return 0;
    return *flag_of(m, o[0] / m->B, o[1] / m->B, o[2] / m->B);
}

/* Eight bits to eight bytes of 0/1 (occ_store8 order): bit i to byte i. */
static inline uint64_t spread8(uint32_t b)
{
    uint64_t x = b & 0xffu;
    x = (x | x << 28) & 0x0000000f0000000full;
    x = (x | x << 14) & 0x0003000300030003ull;
    x = (x | x << 7) & 0x0101010101010101ull;
    return x;
}

/* A box's mask bytes, and the flags of the bricks it holds occupied voxels of. */
static int brick_done(void *arg, const omp_occ_box *b)
{
    const brick_sink *m = arg;
    const int32_t nx = b->n[0], ny = b->n[1], nz = b->n[2];
    if (m->mask)
        for (int32_t k = 0; k < nz; k++)
            for (int32_t j = 0; j < ny; j++) {
                uint8_t *row = m->mask + (uint64_t)(b->o[2] + k) * m->sz + (uint64_t)(b->o[1] + j) * m->sy +
                               (uint64_t)b->o[0];
                const uint32_t w = b->words ? b->words[k * OCC_BOX + j] : 0;
                int32_t x = 0;
                for (; x + 8 <= nx; x += 8) occ_store8(row + x, spread8(w >> x));
                for (; x < nx; x++) row[x] = (uint8_t)((w >> x) & 1u);
            }
    if (!b->count) return 0;
    /* a brick is flagged iff one of its rows has a bit in its x range */
    omp_occ_groups g;
    omp_occ_groups_of(&g, m->B, b->o, b->n);
    const int64_t b0[3] = {b->o[0] / m->B, b->o[1] / m->B, b->o[2] / m->B};
    for (int32_t gz = 0; gz < g.nz; gz++)
        for (int32_t gy = 0; gy < g.ny; gy++) {
            uint32_t any = 0;
            for (int32_t k = g.z[gz]; k < g.z[gz + 1]; k++)
                for (int32_t j = g.y[gy]; j < g.y[gy + 1]; j++) any |= b->words[k * OCC_BOX + j];
            if (!any) continue;
            for (int32_t i = 0; i < g.nx; i++)
                if (any & g.x[i]) *flag_of(m, b0[0] + i, b0[1] + gy, b0[2] + gz) = 1;
        }
    return 0;
}

ess_status omp_classify_bricks(omp_ctx *c, uint32_t brick, uint8_t *mask, uint8_t *flags, uint64_t *occupied_out,
                               ess_error *err)
{
    if (!c->vol || !c->table) return ess_fail(err, ESS_E_INTERNAL, "omp: classify before load_volume/set_tf");
    if (brick < 1 || brick > (1u << 30)) return ess_fail(err, ESS_E_INTERNAL, "omp: classify with brick size %u", brick);
    brick_sink m;
    m.B = brick;
    for (int a = 0; a < 3; a++) m.nb[a] = (int32_t)(((int64_t)c->dims[a] + m.B - 1) / m.B);
    m.sy = c->stride_y;
    m.sz = c->stride_z;
    m.flags = flags;
    m.mask = mask;
    const int flags_only = !mask && !occupied_out;
    memset(flags, 0, (size_t)m.nb[0] * m.nb[1] * m.nb[2]);
    omp_occ_rule rule;
    ess_status st = omp_occ_rule_init(&rule, c->vol->type, &c->lut, c->alpha_prefix, err);
    if (st) return st;
    /* A unit: g^3 whole bricks, about 32 voxels wide, or one brick above 32. */
    const omp_occ_walk walk = {.vol = c->vol,
                               .rule = &rule,
                               .unit = m.B < OCC_BOX ? (OCC_BOX / m.B) * m.B : m.B,
                               .brick = flags_only ? m.B : 0,
                               .unwanted = flags_only ? brick_unwanted : NULL,
                               .done = brick_done,
                               .arg = &m};
    st = omp_occ_walk_run(&walk, occupied_out, err);
    omp_occ_rule_free(&rule);
    return st;
}

ess_status omp_classify(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                        ess_error *err)
{
    omp_ctx *c = ctx;
    if (!c->vol || !c->table) return ess_fail(err, ESS_E_INTERNAL, "omp: classify before load_volume/set_tf");
    double t0 = omp_now_ms();
    const size_t nb = (size_t)((c->dims[0] + BRICK - 1) / BRICK) * (size_t)((c->dims[1] + BRICK - 1) / BRICK) *
                      (size_t)((c->dims[2] + BRICK - 1) / BRICK);
    uint8_t *bricks = malloc(nb);
    if (!bricks) return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for brick flags");
    uint64_t occupied = 0;
    ess_status st = omp_classify_bricks(c, BRICK, mask, bricks, &occupied, err);
    if (st) {
        free(bricks);
        return st;
    }
    uint64_t nonempty = 0;
    for (size_t i = 0; i < nb; i++) nonempty += bricks[i];
    free(bricks);
    res->occupied_voxels = occupied;
    res->nonempty_bricks = nonempty;
    res->bricks = nb;
    ess_phases_add(ph, "classify", omp_now_ms() - t0);
    return ESS_OK;
}
