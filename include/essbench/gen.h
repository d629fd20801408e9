/* Synthetic sparse volumes: the paper's Menger sponge and N-body density
 * fields, plus nested hollow shells (empty space enclosed by visible data).
 *
 * Every generator produces the volume plane by plane, so that a 2048^3 volume
 * can be written in z-slabs without ever holding it (or a float density grid
 * of it) in memory. Each plane is a pure function of the parameters: the same
 * parameters give the same bytes for any slab size and any thread count. */
#ifndef ESSBENCH_GEN_H
#define ESSBENCH_GEN_H

#include <stddef.h>
#include <stdint.h>
#include "status.h"
#include "volume.h"

typedef enum ess_gen_kind {
    ESS_GEN_MENGER,
    ESS_GEN_NBODY,
    ESS_GEN_SHELLS,
    ESS_GEN_KIND_COUNT
} ess_gen_kind;

typedef struct ess_gen_params {
    ess_gen_kind kind;
    uint32_t size;        /* N: the volume is N x N x N, 1..ESS_MAX_AXIS */
    uint32_t level;       /* menger: recursion depth 0..ESS_GEN_MENGER_MAX_LEVEL */
    uint64_t particles;   /* nbody: number of particles, >= 1 */
    uint64_t seed;        /* nbody: PRNG seed */
    ess_voxel_type type;  /* ESS_VOXEL_U8 or ESS_VOXEL_F32 */
} ess_gen_params;

#define ESS_GEN_MENGER_MAX_LEVEL 20u
#define ESS_GEN_MAX_PARTICLES (1ull << 32)
#define ESS_GEN_SHELLS_COUNT 3u

/* Defaults: size 243 for menger (3^5, so every cube is voxel-aligned), 256
 * otherwise; level = ess_gen_menger_default_level(size); particles =
 * ess_gen_nbody_default_particles(size); seed 1; type uint8. */
void ess_gen_params_default(ess_gen_kind kind, ess_gen_params *p);
/* The largest L with 3^L <= n (0 for n < 3). */
uint32_t ess_gen_menger_default_level(uint32_t n);
/* 200000 * (n/256)^3 rounded, at least 1: the same particles per voxel at
 * every size, so the clumps look alike at every resolution. */
uint64_t ess_gen_nbody_default_particles(uint32_t n);

const char *ess_gen_kind_name(ess_gen_kind kind);        /* "menger" ... */
int ess_gen_kind_parse(const char *name, ess_gen_kind *kind); /* 0 on success */

/* ESS_E_USAGE naming the bad field when p is out of range. */
ess_status ess_gen_params_check(const ess_gen_params *p, ess_error *err);

/* "<name>_<N>x<N>x<N>_<type>" (no extension); 0 on success, -1 if cap is short. */
int ess_gen_stem(const ess_gen_params *p, char *buf, size_t cap);

/* A generator instance (the N-body one holds the binned particles). */
typedef struct ess_gen ess_gen;

ess_status ess_gen_open(const ess_gen_params *p, ess_gen **out, ess_error *err);
/* Fills planes z0 .. z0+nz-1 (x fastest, then y, then z) into out, which holds
 * nz * N * N voxels of p->type. Errors: ESS_E_USAGE for a range outside the
 * volume, ESS_E_NOMEM. */
ess_status ess_gen_slab(ess_gen *g, uint32_t z0, uint32_t nz, void *out, ess_error *err);
void ess_gen_close(ess_gen *g);

/* The whole volume into out (N^3 voxels of p->type): open + one slab + close. */
ess_status ess_gen_fill(const ess_gen_params *p, void *out, ess_error *err);

/* Writes dir/<stem>.raw and dir/<stem>.nhdr (detached NRRD header), creating
 * dir (and its parents) if needed; both go to temporary names first and are
 * renamed into place only when complete. raw_path (may be NULL) receives the
 * .raw path. Errors: ESS_E_USAGE (parameters), ESS_E_INPUT (cannot create or
 * write dir or a file: the message names it), ESS_E_NOMEM. */
ess_status ess_gen_write(const ess_gen_params *p, const char *dir, char *raw_path,
                         size_t raw_path_cap, ess_error *err);

/* The text of the .nhdr that ess_gen_write writes for p beside raw_name;
 * 0 on success, -1 if cap is short. */
int ess_gen_nhdr_text(const ess_gen_params *p, const char *raw_name, char *buf, size_t cap);

/* ---- the individual generators (used by ess_gen_slab; exposed for tests) */

/* Menger sponge: voxel (x,y,z) is solid iff its centre ((i+0.5)/n per axis, in
 * [0,1)) is not removed at any level 1..level, where level l removes the
 * points whose base-3 digit l is 1 on at least two axes. Solid = 255 / 1.0f,
 * empty = 0. */
ess_status ess_gen_menger_slab(uint32_t n, uint32_t level, ess_voxel_type type, uint32_t z0,
                               uint32_t nz, void *out, ess_error *err);

/* Shells: ESS_GEN_SHELLS_COUNT hollow spheres about the volume centre n/2
 * (voxel space, voxel i's centre at i+0.5). Shell k has radius
 * ess_gen_shells_radius(n, k), a solid core of half-thickness
 * ess_gen_shells_half_thickness(n) where the value is the shell's peak
 * (ess_gen_shells_peak(k) in [0,1], times 255 for uint8), and a smoothstep
 * ramp to 0 over ESS_GEN_SHELLS_RAMP voxels on each side; 0 elsewhere. */
#define ESS_GEN_SHELLS_RAMP 1.5
double ess_gen_shells_radius(uint32_t n, uint32_t k);
double ess_gen_shells_half_thickness(uint32_t n);
double ess_gen_shells_peak(uint32_t k);
ess_status ess_gen_shells_slab(uint32_t n, ess_voxel_type type, uint32_t z0, uint32_t nz,
                               void *out, ess_error *err);

/* N-body: particles from a seeded set of Plummer spheres, deposited with
 * cloud-in-cell (voxel centres at i+0.5) into a density grid in particles per
 * voxel, mapped to v = log(1+d)/log(1+dmax): float32 stores v (0 where d is
 * 0), uint8 stores 0 where d is 0 and 1 + round(254 v) elsewhere. */
typedef struct ess_gen_nbody ess_gen_nbody;
ess_status ess_gen_nbody_create(uint32_t n, uint64_t particles, uint64_t seed,
                                ess_gen_nbody **out, ess_error *err);
ess_status ess_gen_nbody_slab(ess_gen_nbody *nb, ess_voxel_type type, uint32_t z0, uint32_t nz,
                              void *out, ess_error *err);
double ess_gen_nbody_max_density(const ess_gen_nbody *nb);  /* dmax, particles per voxel */
uint64_t ess_gen_nbody_inside(const ess_gen_nbody *nb);     /* particles inside the box */
/* The kept particles, 3 floats (x, y, z in voxel space) each, in splat order. */
const float *ess_gen_nbody_positions(const ess_gen_nbody *nb);
void ess_gen_nbody_destroy(ess_gen_nbody *nb);

#endif
