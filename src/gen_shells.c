/* Nested hollow spheres: thin visible shells with empty space between and
 * inside them. A k-d tree or BVH over the occupied voxels cannot cut the
 * enclosed empty space out without many splits, which makes this the
 * synthetic counterpart of the paper's hardest case (empty space inside the
 * data, as in the Menger sponge).
 *
 * The profile across a shell is a flat core plus a smoothstep ramp over
 * ESS_GEN_SHELLS_RAMP voxels, so a threshold TF shows a smooth surface rather
 * than voxel stair steps. Each voxel's value is a pure function of its centre;
 * the per-row x intervals below only skip voxels that are certainly 0. */
#include "essbench/gen.h"

#include <math.h>
#include <string.h>

static const double shell_fraction[ESS_GEN_SHELLS_COUNT] = {0.30, 0.55, 0.80};
/* Distinct peaks let a TF colour the shells apart (and keep the outer one
 * faint so the inner ones show through). */
static const double shell_peak[ESS_GEN_SHELLS_COUNT] = {1.00, 0.75, 0.50};

double ess_gen_shells_radius(uint32_t n, uint32_t k)
{
    return k < ESS_GEN_SHELLS_COUNT ? shell_fraction[k] * 0.5 * (double)n : 0.0;
}

double ess_gen_shells_half_thickness(uint32_t n)
{
    /* Thin at every size: 1.5 voxels of core up to 384^3, then n/256 voxels,
     * so the shells stay about as thin relative to the volume as they grow. */
    double h = (double)n / 512.0;
    return h < 0.75 ? 0.75 : h;
}

double ess_gen_shells_peak(uint32_t k)
{
    return k < ESS_GEN_SHELLS_COUNT ? shell_peak[k] : 0.0;
}

/* Shell profile at distance r from the centre, in [0,1] times the peak. */
static double profile(double r, double radius, double half, double peak)
{
    double s = fabs(r - radius) - half;
    if (s <= 0.0) return peak;
    if (s >= ESS_GEN_SHELLS_RAMP) return 0.0;
    double t = s / ESS_GEN_SHELLS_RAMP;
    return peak * (1.0 - t * t * (3.0 - 2.0 * t));
}

static int64_t clamp_i(int64_t v, int64_t lo, int64_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

ess_status ess_gen_shells_slab(uint32_t n, ess_voxel_type type, uint32_t z0, uint32_t nz,
                               void *out, ess_error *err)
{
    if (type != ESS_VOXEL_U8 && type != ESS_VOXEL_F32)
        return ess_fail(err, ESS_E_USAGE, "shells: only uint8 and float32 are generated");
    const double c = 0.5 * (double)n;
    const double half = ess_gen_shells_half_thickness(n);
    const size_t plane = (size_t)n * n;
    const size_t vsize = type == ESS_VOXEL_F32 ? 4 : 1;

    #pragma omp parallel for schedule(dynamic, 1)
    for (int64_t zz = 0; zz < (int64_t)nz; zz++) {
        const double dz = (double)(z0 + (uint32_t)zz) + 0.5 - c;
        for (uint32_t y = 0; y < n; y++) {
            const double dy = (double)y + 0.5 - c;
            const double rho2 = dy * dy + dz * dz;
            const size_t row = (size_t)zz * plane + (size_t)y * n;
            memset((char *)out + row * vsize, 0, (size_t)n * vsize);
            for (uint32_t k = 0; k < ESS_GEN_SHELLS_COUNT; k++) {
                const double radius = ess_gen_shells_radius(n, k);
                const double ro = radius + half + ESS_GEN_SHELLS_RAMP;
                if (rho2 >= ro * ro) continue;
                const double a = sqrt(ro * ro - rho2);
                /* voxels with |x + 0.5 - c| < a, widened by one on each side */
                int64_t lo = clamp_i((int64_t)floor(c - a - 0.5) - 1, 0, (int64_t)n - 1);
                int64_t hi = clamp_i((int64_t)ceil(c + a - 0.5) + 1, 0, (int64_t)n - 1);
                /* the hole inside the shell, narrowed by one on each side */
                int64_t hole_lo = hi + 1, hole_hi = hi;
                const double ri = radius - half - ESS_GEN_SHELLS_RAMP;
                if (ri > 0.0 && rho2 < ri * ri) {
                    const double b = sqrt(ri * ri - rho2);
                    hole_lo = (int64_t)ceil(c - b - 0.5) + 1;
                    hole_hi = (int64_t)floor(c + b - 0.5) - 1;
                }
                for (int64_t x = lo; x <= hi; x++) {
                    if (x >= hole_lo && x <= hole_hi) {
                        x = hole_hi;
                        continue;
                    }
                    const double dx = (double)x + 0.5 - c;
                    const double v = profile(sqrt(dx * dx + rho2), radius, half,
                                             ess_gen_shells_peak(k));
                    if (v <= 0.0) continue;
                    if (type == ESS_VOXEL_F32) {
                        float *o = (float *)out + row + (size_t)x;
                        if ((float)v > *o) *o = (float)v;
                    } else {
                        uint8_t *o = (uint8_t *)out + row + (size_t)x;
                        uint8_t q = (uint8_t)(v * 255.0 + 0.5);
                        if (q > *o) *o = q;
                    }
                }
            }
        }
    }
    return ESS_OK;
}
