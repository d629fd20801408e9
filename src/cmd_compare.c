/* essbench compare A B: the difference of two images as one JSON object, so
 * scripts can check a skipping render against the naive one. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "commands.h"
#include "essbench/image.h"

static const char *const compare_help =
    "usage: essbench compare [--] A B\n"
    "\n"
    "Compares two images of the same size, each PNG or EXR (chosen by the .png/.exr\n"
    "extension, any mix), and prints one JSON object on stdout:\n"
    "  {\"rmse\": R, \"psnr\": P, \"max_abs\": M, \"identical_fraction\": F,\n"
    "   \"width\": W, \"height\": H}\n"
    "\n"
    "Every channel of R, G, B, A is clamped to [0,1] first (NaN counts as 0). PNG of\n"
    "any depth or colour type is expanded to RGBA and read as value/255 (value/65535\n"
    "at 16 bits); EXR R, G, B, A channels (half or float) as stored, a missing A = 1.\n"
    "  rmse                root mean square difference over all four channels\n"
    "  psnr                20*log10(1/rmse) in dB; null when the images are identical\n"
    "                      (rmse 0), since JSON has no infinity\n"
    "  max_abs             largest absolute difference of any channel\n"
    "  identical_fraction  fraction of pixels whose four channels are all equal\n"
    "\n"
    "exit codes: 0 compared; 1 usage error, an unknown extension or a format this\n"
    "build lacks; "
    "2 unreadable image or different sizes\n";

/* JSON numbers: enough digits to tell close renders apart. */
static void print_number(const char *key, double v, const char *sep)
{
    if (isfinite(v))
        printf("\"%s\": %.10g%s", key, v, sep);
    else
        printf("\"%s\": null%s", key, sep);
}

int ess_cmd_compare(int argc, char **argv)
{
    const char *paths[2] = {NULL, NULL};
    int npaths = 0, options_done = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!options_done && a[0] == '-' && a[1] != '\0') {
            if (!strcmp(a, "--")) {
                options_done = 1;
                continue;
            }
            if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
                fputs(compare_help, stdout);
                return 0;
            }
            return ess_usage_error("compare", "unknown option '%s'", a);
        }
        if (npaths == 2) return ess_usage_error("compare", "unexpected argument '%s' (takes two images)", a);
        paths[npaths++] = a;
    }
    if (npaths < 2)
        return ess_usage_error("compare", npaths ? "missing the second image" : "missing the two images A and B");

    ess_error err;
    ess_image img[2] = {{0, 0, NULL}, {0, 0, NULL}};
    for (int k = 0; k < 2; k++) {
        ess_status st = ess_image_read(paths[k], &img[k], &err);
        if (st != ESS_OK) {
            ess_image_free(&img[0]);
            return ess_report("compare", st, &err);
        }
    }
    if (img[0].width != img[1].width || img[0].height != img[1].height) {
        ess_status st = ess_fail(&err, ESS_E_INPUT, "'%s' is %ux%u but '%s' is %ux%u", paths[0], img[0].width,
                                 img[0].height, paths[1], img[1].width, img[1].height);
        ess_image_free(&img[0]);
        ess_image_free(&img[1]);
        return ess_report("compare", st, &err);
    }
    ess_image_diff d;
    ess_status st = ess_image_compare(&img[0], &img[1], &d, &err);
    uint32_t w = img[0].width, h = img[0].height;
    ess_image_free(&img[0]);
    ess_image_free(&img[1]);
    if (st != ESS_OK) return ess_report("compare", st, &err);

    printf("{");
    print_number("rmse", d.rmse, ", ");
    print_number("psnr", d.psnr, ", ");
    print_number("max_abs", d.max_abs, ", ");
    print_number("identical_fraction", d.identical_fraction, ", ");
    printf("\"width\": %u, \"height\": %u}\n", w, h);
    if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "essbench compare: cannot write to stdout\n");
        return ESS_E_INTERNAL;
    }
    return 0;
}
