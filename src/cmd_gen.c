/* essbench gen: writes one synthetic volume (.raw + .nhdr) and prints the
 * path of the .raw, so scripts can capture it. */
#include "commands.h"
#include "cli.h"
#include "essbench/gen.h"

#include <stdio.h>
#include <string.h>

static const char *const usage_text =
    "usage: essbench gen menger|nbody|shells [-o DIR] [--size N] [--type uint8|float32]\n"
    "                    [--level L] (menger) [--particles P] [--seed S] (nbody)\n"
    "\n"
    "Writes DIR/<kind>_<N>x<N>x<N>_<type>.raw (little-endian, x fastest) and a\n"
    "detached NRRD header DIR/<same>.nhdr, creating DIR if needed, and prints the\n"
    ".raw path. Both files are written to temporary names and renamed when done.\n"
    "The same options always give the same bytes (any thread count).\n"
    "\n"
    "  -o, --output DIR output directory, created if missing (default: .)\n"
    "  --size N         cube edge, 1..65536 (default 243 for menger, else 256)\n"
    "  --type T         uint8 (default) or float32\n"
    "  --level L        menger: recursion depth 0..20 (default: largest L with\n"
    "                   3^L <= N); a voxel is solid iff its centre survives all\n"
    "                   L levels; solid 255 (1.0), empty 0\n"
    "  --particles P    nbody: particles, 1..4294967296 (default\n"
    "                   200000*(N/256)^3: the same particles per voxel at any N)\n"
    "  --seed S         nbody: PRNG seed (default 1)\n"
    "\n"
    "menger  Menger sponge: empty space inside the object, the paper's hard case.\n"
    "nbody   8..15 Plummer-sphere clumps (count, centres in [0.2,0.8]^3, scale radii\n"
    "        0.012..0.05 N and masses over a factor 10, all from the seed), cut at 10\n"
    "        scale radii, cloud-in-cell deposited; v = log(1+d)/log(1+dmax) with d in\n"
    "        particles per voxel; uint8 stores 0 for d = 0, else 1 + round(254 v).\n"
    "shells  three hollow spheres about the centre at radii 0.30, 0.55, 0.80 of N/2,\n"
    "        peaks 1.0, 0.75, 0.5 (x255 for uint8), core half-thickness\n"
    "        max(0.75, N/512) voxels, smoothstep ramps over 1.5 voxels; 0 elsewhere.\n";

/* "--name value" or "--name=value"; returns 1 and sets *val when argv[*i]
 * is this option, advancing *i past a separate value. */
static int take(const char *name, int argc, char **argv, int *i, const char **val, int *missing)
{
    size_t len = strlen(name);
    const char *a = argv[*i];
    if (strncmp(a, name, len) != 0) return 0;
    if (a[len] == '=') {
        *val = a + len + 1;
        return 1;
    }
    if (a[len] != '\0') return 0;
    if (*i + 1 >= argc) {
        *missing = 1;
        return 1;
    }
    *val = argv[++*i];
    return 1;
}

int ess_cmd_gen(int argc, char **argv)
{
    const char *cmd = "gen";
    const char *kind_s = NULL, *dir = ".";
    const char *size_s = NULL, *level_s = NULL, *part_s = NULL, *seed_s = NULL, *type_s = NULL;

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        int missing = 0;
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            fputs(usage_text, stdout);
            return ESS_OK;
        }
        if (take("-o", argc, argv, &i, &v, &missing) || take("--output", argc, argv, &i, &v, &missing))
            dir = v;
        else if (take("--size", argc, argv, &i, &v, &missing)) size_s = v;
        else if (take("--level", argc, argv, &i, &v, &missing)) level_s = v;
        else if (take("--particles", argc, argv, &i, &v, &missing)) part_s = v;
        else if (take("--seed", argc, argv, &i, &v, &missing)) seed_s = v;
        else if (take("--type", argc, argv, &i, &v, &missing)) type_s = v;
        else if (a[0] == '-' && a[1] != '\0')
            return ess_usage_error(cmd, "unknown option %s", a);
        else if (kind_s)
            return ess_usage_error(cmd, "unexpected argument %s (kind is already %s)", a, kind_s);
        else
            kind_s = a;
        if (missing) return ess_usage_error(cmd, "%s needs a value", a);
    }
    if (!kind_s) return ess_usage_error(cmd, "missing kind: menger, nbody or shells");

    ess_gen_kind kind;
    if (ess_gen_kind_parse(kind_s, &kind))
        return ess_usage_error(cmd, "unknown kind '%s' (menger, nbody or shells)", kind_s);
    ess_gen_params p;
    ess_gen_params_default(kind, &p);

    if (size_s) {
        if (ess_parse_u32_range(size_s, 1, ESS_MAX_AXIS, &p.size))
            return ess_usage_error(cmd, "--size '%s' is not an integer in 1..%u", size_s,
                                   ESS_MAX_AXIS);
        p.level = ess_gen_menger_default_level(p.size);
        p.particles = ess_gen_nbody_default_particles(p.size);
    }
    if (type_s) {
        if (strcmp(type_s, "uint8") == 0) p.type = ESS_VOXEL_U8;
        else if (strcmp(type_s, "float32") == 0) p.type = ESS_VOXEL_F32;
        else return ess_usage_error(cmd, "--type '%s' is not uint8 or float32", type_s);
    }
    if (level_s) {
        if (kind != ESS_GEN_MENGER) return ess_usage_error(cmd, "--level applies to menger only");
        if (ess_parse_u32_range(level_s, 0, ESS_GEN_MENGER_MAX_LEVEL, &p.level))
            return ess_usage_error(cmd, "--level '%s' is not an integer in 0..%u", level_s,
                                   ESS_GEN_MENGER_MAX_LEVEL);
    }
    if (part_s) {
        if (kind != ESS_GEN_NBODY) return ess_usage_error(cmd, "--particles applies to nbody only");
        if (ess_parse_u64(part_s, &p.particles) || p.particles < 1 ||
            p.particles > ESS_GEN_MAX_PARTICLES)
            return ess_usage_error(cmd, "--particles '%s' is not an integer in 1..%llu", part_s,
                                   (unsigned long long)ESS_GEN_MAX_PARTICLES);
    }
    if (seed_s) {
        if (kind != ESS_GEN_NBODY) return ess_usage_error(cmd, "--seed applies to nbody only");
        if (ess_parse_u64(seed_s, &p.seed))
            return ess_usage_error(cmd, "--seed '%s' is not a non-negative 64-bit integer",
                                   seed_s);
    }
    if (!*dir) return ess_usage_error(cmd, "-o needs a directory");

    ess_error err = {{0}};
    ess_status st = ess_gen_params_check(&p, &err);
    if (st != ESS_OK) return ess_usage_error(cmd, "%s", err.msg);
    char path[4096];
    st = ess_gen_write(&p, dir, path, sizeof path, &err);
    if (st != ESS_OK) return ess_report(cmd, st, &err);
    printf("%s\n", path);
    return ESS_OK;
}
