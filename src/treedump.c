/* --dump-tree writers. Every one goes through a temporary file renamed into
 * place, like every other output. */
#include "essbench/treedump.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "essbench/outfile.h"

static int ends_with(const char *path, const char *ext)
{
    size_t n = strlen(path), e = strlen(ext);
    return n > e && strcasecmp(path + n - e, ext) == 0;
}

ess_status ess_tree_dump_csv(const char *path, const ess_hierarchy *h, ess_error *err)
{
    uint32_t *depth = h->count ? malloc((size_t)h->count * sizeof *depth) : NULL;
    if (h->count && !depth) return ess_fail(err, ESS_E_NOMEM, "--dump-tree: out of memory for %u nodes", h->count);
    ess_outfile out;
    ess_status st = ess_outfile_begin(&out, path, 1, err);
    if (st) {
        free(depth);
        return st;
    }
    fputs("id,parent,depth,leaf,x0,y0,z0,x1,y1,z1\n", out.fp);
    for (uint32_t i = 0; i < h->count; i++) {
        const ess_node *n = &h->nodes[i];
        /* parents come first (ess_hierarchy_check), so their depth is known */
        depth[i] = i == 0 || n->parent >= i ? 0 : depth[n->parent] + 1u;
        fprintf(out.fp, "%u,%lld,%u,%d,%d,%d,%d,%d,%d,%d\n", i, i == 0 ? -1LL : (long long)n->parent, depth[i],
                n->first_child == 0, n->lo[0], n->lo[1], n->lo[2], n->hi[0], n->hi[1], n->hi[2]);
    }
    free(depth);
    return ess_outfile_commit(&out, err);
}

/* The corner k (bit a of k: lo or hi along axis a) of a box. */
static void corner(const ess_node *n, int k, double p[3])
{
    for (int a = 0; a < 3; a++) p[a] = (double)((k >> a) & 1 ? n->hi[a] : n->lo[a]);
}

/* The 12 edges of a box as pairs of corners: corners differing in one bit. */
static const int box_edges[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3},
                                     {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};

ess_status ess_tree_dump_obj(const char *path, const ess_hierarchy *h, const double spacing[3], ess_error *err)
{
    const double smin = fmin(spacing[0], fmin(spacing[1], spacing[2]));
    double scale[3];
    for (int a = 0; a < 3; a++) scale[a] = spacing[a] / smin;
    ess_outfile out;
    ess_status st = ess_outfile_begin(&out, path, 1, err);
    if (st) return st;
    fputs("# essbench tree dump: the leaf boxes' edges, world coordinates (voxel * spacing / min spacing)\n", out.fp);
    uint64_t leaves = 0;
    for (uint32_t i = 0; i < h->count; i++) {
        const ess_node *n = &h->nodes[i];
        if (n->first_child) continue;
        fprintf(out.fp, "o leaf%u\n", i);
        for (int k = 0; k < 8; k++) {
            double p[3];
            corner(n, k, p);
            fprintf(out.fp, "v %.9g %.9g %.9g\n", p[0] * scale[0], p[1] * scale[1], p[2] * scale[2]);
        }
        const uint64_t base = leaves * 8u + 1u; /* OBJ indices start at 1 */
        for (int e = 0; e < 12; e++)
            fprintf(out.fp, "l %llu %llu\n", (unsigned long long)(base + (uint64_t)box_edges[e][0]),
                    (unsigned long long)(base + (uint64_t)box_edges[e][1]));
        leaves++;
    }
    return ess_outfile_commit(&out, err);
}

/* World point -> continuous pixel coordinates: the inverse of
 * ess_camera_ray, whose image plane point is eye + u*right + v*up with
 * right and up orthogonal (each scaled by the view's extent). */
static void project(const ess_camera *cam, const double w[3], double *px, double *py)
{
    double du = 0.0, dv = 0.0, rr = 0.0, uu = 0.0;
    for (int a = 0; a < 3; a++) {
        double d = w[a] - (double)cam->eye[a];
        du += d * (double)cam->right[a];
        dv += d * (double)cam->up[a];
        rr += (double)cam->right[a] * (double)cam->right[a];
        uu += (double)cam->up[a] * (double)cam->up[a];
    }
    const double u = du / rr, v = dv / uu;
    *px = (u + 0.5) * (double)cam->width - 0.5;
    *py = (0.5 - v) * (double)cam->height - 0.5;
}

static void plot(ess_image *img, double x, double y)
{
    const long px = lround(x), py = lround(y);
    if (px < 0 || py < 0 || px >= (long)img->width || py >= (long)img->height) return;
    float *p = img->rgba + 4 * ((size_t)py * img->width + (size_t)px);
    /* opaque green: visible over dark and bright renderings alike */
    p[0] = 0.1f;
    p[1] = 1.0f;
    p[2] = 0.2f;
    p[3] = 1.0f;
}

static void draw_line(ess_image *img, double x0, double y0, double x1, double y1)
{
    const double len = fmax(fabs(x1 - x0), fabs(y1 - y0));
    /* a box far off screen: nothing to draw, and no huge loop */
    const double W = img->width, H = img->height;
    if ((x0 < -1 && x1 < -1) || (y0 < -1 && y1 < -1) || (x0 > W && x1 > W) || (y0 > H && y1 > H)) return;
    const long steps = (long)ceil(len * 2.0);
    if (steps <= 0 || steps > 1L << 24) {
        plot(img, x0, y0);
        return;
    }
    for (long s = 0; s <= steps; s++) {
        const double t = (double)s / (double)steps;
        plot(img, x0 + t * (x1 - x0), y0 + t * (y1 - y0));
    }
}

void ess_tree_draw_leaves(ess_image *img, const ess_camera *cam, const ess_hierarchy *h)
{
    double scale[3];
    for (int a = 0; a < 3; a++) scale[a] = 1.0 / (double)cam->inv_scale[a];
    for (uint32_t i = 0; i < h->count; i++) {
        const ess_node *n = &h->nodes[i];
        if (n->first_child) continue;
        double px[8], py[8];
        for (int k = 0; k < 8; k++) {
            double p[3];
            corner(n, k, p);
            for (int a = 0; a < 3; a++) p[a] *= scale[a];
            project(cam, p, &px[k], &py[k]);
        }
        for (int e = 0; e < 12; e++)
            draw_line(img, px[box_edges[e][0]], py[box_edges[e][0]], px[box_edges[e][1]], py[box_edges[e][1]]);
    }
}

ess_status ess_tree_dump(const char *path, const ess_hierarchy *h, const double spacing[3], const ess_image *frame0,
                         const ess_camera *cam, ess_error *err)
{
    if (ends_with(path, ".csv")) return ess_tree_dump_csv(path, h, err);
    if (ends_with(path, ".obj")) return ess_tree_dump_obj(path, h, spacing, err);
    if (!ends_with(path, ".png")) return ess_fail(err, ESS_E_USAGE, "--dump-tree '%s': expected .csv, .obj or .png", path);
    if (!frame0 || !frame0->rgba || !cam)
        return ess_fail(err, ESS_E_INTERNAL, "--dump-tree '%s': no frame 0 image to draw on", path);
    ess_image img;
    ess_status st = ess_image_alloc(&img, frame0->width, frame0->height, err);
    if (st) return st;
    memcpy(img.rgba, frame0->rgba, (size_t)img.width * img.height * 4 * sizeof(float));
    ess_tree_draw_leaves(&img, cam, h);
    st = ess_image_write(path, &img, err);
    ess_image_free(&img);
    return st;
}
