/* The rotating orthographic orbit of the paper's benchmark. */
#include <math.h>

#include "essbench/camera.h"

static void normalize(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int a = 0; a < 3; a++) v[a] /= n;
}

void ess_camera_orbit(ess_camera *cam, const uint64_t dims[3], const double spacing[3],
                      uint32_t width, uint32_t height, uint32_t frame, uint32_t frames,
                      double elevation_deg)
{
    const double pi = 3.14159265358979323846;
    double smin = fmin(spacing[0], fmin(spacing[1], spacing[2]));
    double ext[3], longest = 0.0;
    for (int a = 0; a < 3; a++) {
        double scale = spacing[a] / smin;
        ext[a] = (double)dims[a] * scale;
        longest = fmax(longest, ext[a]);
        cam->inv_scale[a] = (float)(1.0 / scale);
        cam->dims[a] = (float)dims[a];
    }
    double az = 2.0 * pi * (double)frame / (double)(frames ? frames : 1);
    double el = elevation_deg * pi / 180.0;
    /* Direction from the centre to the eye; the view looks back along it. */
    double to_eye[3] = {cos(el) * sin(az), sin(el), cos(el) * cos(az)};
    double dir[3] = {-to_eye[0], -to_eye[1], -to_eye[2]};
    /* up = world y made orthogonal to dir; near the poles use world z. */
    double wup[3] = {0.0, 1.0, 0.0};
    if (fabs(dir[1]) > 0.999999) { wup[1] = 0.0; wup[2] = -1.0; }
    double d_up = wup[0] * dir[0] + wup[1] * dir[1] + wup[2] * dir[2];
    double up[3] = {wup[0] - d_up * dir[0], wup[1] - d_up * dir[1], wup[2] - d_up * dir[2]};
    normalize(up);
    double right[3] = {dir[1] * up[2] - dir[2] * up[1], dir[2] * up[0] - dir[0] * up[2],
                       dir[0] * up[1] - dir[1] * up[0]};
    normalize(right);
    /* The shorter image side spans the longest box side: the volume fills the window. */
    double short_side = width < height ? width : height;
    double view_w = longest * (double)width / short_side;
    double view_h = longest * (double)height / short_side;
    /* The eye plane sits outside the box's bounding sphere. */
    double radius = 0.5 * sqrt(ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]);
    for (int a = 0; a < 3; a++) {
        double centre = 0.5 * ext[a];
        cam->eye[a] = (float)(centre + to_eye[a] * (radius + 1.0));
        cam->dir[a] = (float)dir[a];
        cam->right[a] = (float)(right[a] * view_w);
        cam->up[a] = (float)(up[a] * view_h);
    }
    cam->width = width;
    cam->height = height;
}
