/* --dump-tree: a hierarchy as a table, as line geometry, or drawn over an
 * image of the volume (the paper's Figure 2). */
#ifndef ESSBENCH_TREEDUMP_H
#define ESSBENCH_TREEDUMP_H

#include "camera.h"
#include "hierarchy.h"
#include "image.h"
#include "status.h"

/* CSV: header id,parent,depth,leaf,x0,y0,z0,x1,y1,z1, one row per node in
 * array order (parents before children), the root's parent -1 and depth 0,
 * half-open voxel boxes. */
ess_status ess_tree_dump_csv(const char *path, const ess_hierarchy *h, ess_error *err);

/* OBJ: the 12 edges of every leaf box as `l` line segments, vertices in
 * world coordinates (voxel coordinates * spacing / min(spacing), the world
 * of camera.h). */
ess_status ess_tree_dump_obj(const char *path, const ess_hierarchy *h, const double spacing[3], ess_error *err);

/* Draws the edges of every leaf box, seen through cam, into img (opaque
 * lines, one pixel wide). */
void ess_tree_draw_leaves(ess_image *img, const ess_camera *cam, const ess_hierarchy *h);

/* By extension: .csv, .obj, or .png (frame0 with the leaf boxes drawn over
 * it; frame0 and cam are needed for it only). Written atomically. */
ess_status ess_tree_dump(const char *path, const ess_hierarchy *h, const double spacing[3], const ess_image *frame0,
                         const ess_camera *cam, ess_error *err);

#endif
