/* The CUDA backend's ops table: describe/create/destroy and device selection.
 *
 * The runtime is linked statically (-cudart static), so this plugin loads on
 * a machine without a driver; describe() then reports the runtime's own
 * reason (cudaGetDeviceCount's error) and create() refuses with it. */
#include <stdlib.h>
#include <string.h>

#include "backend.cuh"
#include "kd_level.cuh"   /* KP_SMALL, the k-d builder's default small-node threshold */

/* Fills info for device `device`; returns the cudaDeviceProp through prop
 * when available. Never fails: unavailability is reported in info. */
static void cuda_describe_prop(int device, ess_device_info *info, cudaDeviceProp *prop)
{
    memset(info, 0, sizeof *info);
    /* Every CUDA call of the plugin comes after this one, so the runtime is
     * not yet initialised: ask it to load all kernels when the context is
     * created. With the default lazy loading the first launch of each kernel
     * loads it inside the phase that launches it (the first H100 run: the
     * 1024^3 classification 2.06 ms lazy, 1.61 ms eager), and the phases
     * are what essbench reports. A CUDA_MODULE_LOADING the user set wins. */
    setenv("CUDA_MODULE_LOADING", "EAGER", 0);
    int count = 0;
    cudaError_t e = cudaGetDeviceCount(&count);
    if (e != cudaSuccess) {
        (void)cudaGetLastError();
        snprintf(info->reason, sizeof info->reason, "cudaGetDeviceCount: %s", cudaGetErrorString(e));
        return;
    }
    if (count <= 0) {
        snprintf(info->reason, sizeof info->reason, "cudaGetDeviceCount: no CUDA device found");
        return;
    }
    if (device < 0 || device >= count) {
        snprintf(info->reason, sizeof info->reason,
                 "--device %d is out of range: this machine has %d CUDA device%s (0..%d)", device,
                 count, count == 1 ? "" : "s", count - 1);
        return;
    }
    cudaDeviceProp p;
    e = cudaGetDeviceProperties(&p, device);
    if (e != cudaSuccess) {
        (void)cudaGetLastError();
        snprintf(info->reason, sizeof info->reason, "cudaGetDeviceProperties(%d): %s", device,
                 cudaGetErrorString(e));
        return;
    }
    info->available = 1;
    snprintf(info->name, sizeof info->name, "%.200s (cc %d.%d, %.1f GiB)", p.name, p.major, p.minor,
             ess_cuda_gib((double)p.totalGlobalMem));
    if (prop) *prop = p;
}

static void cuda_describe(int device, ess_device_info *info)
{
    cuda_describe_prop(device, info, NULL);
}

static void cuda_destroy(void *ctx)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    if (!c) return;
    (void)cudaSetDevice(c->device);
    ess_cuda_free_render(c);
    ess_cuda_free_classify(c);
    ess_cuda_free_grid(c);
    ess_cuda_free_lbvh(c);
    ess_cuda_free_kd(c);
    ess_cuda_free_tf(c);
    ess_cuda_free_volume(c);
    if (c->ev0) cudaEventDestroy(c->ev0);
    if (c->ev1) cudaEventDestroy(c->ev1);
    if (c->stream) cudaStreamDestroy(c->stream);
    (void)cudaGetLastError();
    free(c);
}

/* A tuning knob's value: NULL when unset or empty (the default). */
static const char *cuda_knob(const char *name)
{
    const char *v = getenv(name);
    return v && *v ? v : NULL;
}

/* Whether v (set) is one of the words of the space-separated list. */
static int cuda_knob_is(const char *v, const char *words)
{
    const size_t n = strlen(v);
    for (const char *w = words; *w;) {
        const size_t m = strcspn(w, " ");
        if (m == n && strncmp(w, v, n) == 0) return 1;
        w += m;
        w += *w == ' ';
    }
    return 0;
}

/* The tuning knobs' values, checked before anything is made: a typo in a
 * job script fails the run with the knob's name instead of measuring the
 * default unnoticed. */
static ess_status cuda_check_knobs(ess_error *err)
{
    static const char *const words[][2] = {{"ESSBENCH_CUDA_BLOCK", "128 256"},   {"ESSBENCH_CUDA_SMEM_TF", "0 1"},
                                           {"ESSBENCH_CUDA_TREE", "lane warp spans"}, {"ESSBENCH_CUDA_PACKED", "0 1"},
                                           {"ESSBENCH_CUDA_KD_NO_PDL", "0 1"},  {"ESSBENCH_CUDA_LINEAR", "0 1"},
                                           {"ESSBENCH_CUDA_KD_HOST_NUMBERING", "0 1"}};
    for (size_t k = 0; k < sizeof words / sizeof words[0]; k++) {
        const char *v = cuda_knob(words[k][0]);
        if (v && !cuda_knob_is(v, words[k][1]))
            return ess_fail(err, ESS_E_USAGE, "cuda: %s=%s is not one of: %s", words[k][0], v, words[k][1]);
    }
    static const char *const counts[] = {"ESSBENCH_CUDA_KD_SMALL", "ESSBENCH_CUDA_KD_TASKS"};
    for (size_t k = 0; k < sizeof counts / sizeof counts[0]; k++) {
        const char *ks = cuda_knob(counts[k]);
        if (!ks) continue;
        char *end = NULL;
        const unsigned long v = strtoul(ks, &end, 10);
        if (*ks < '0' || *ks > '9' || *end || v > (1ul << 20))
            return ess_fail(err, ESS_E_USAGE, "cuda: %s=%s is not a number of cells from 0 to %lu", counts[k], ks,
                            1ul << 20);
    }
    return ESS_OK;
}

static ess_status cuda_create(const ess_backend_config *cfg, void **ctx, ess_device_info *info,
                              ess_error *err)
{
    *ctx = NULL;
    ess_device_info local;
    if (!info) info = &local;
    cudaDeviceProp prop;
    int device = cfg ? cfg->device : 0;
    cuda_describe_prop(device, info, &prop);
    if (!info->available) return ess_fail(err, ESS_E_BACKEND, "cuda: %s", info->reason);
    ess_status knobs = cuda_check_knobs(err);
    if (knobs) return knobs;

    ess_cuda_ctx *c = (ess_cuda_ctx *)calloc(1, sizeof *c);
    if (!c) return ess_fail(err, ESS_E_NOMEM, "cuda: out of host memory for the context");
    c->device = device;
    c->filter = cfg ? cfg->filter : ESS_FILTER_HW;
    c->will_render = cfg ? cfg->will_render : 1;
    /* Tuning knobs (see render.cu), their values checked above; unset or
     * empty keeps the default. */
    const char *blk = cuda_knob("ESSBENCH_CUDA_BLOCK"), *stf = cuda_knob("ESSBENCH_CUDA_SMEM_TF");
    c->render_block = blk && strcmp(blk, "256") == 0 ? 256u : 128u;
    c->smem_tf = stf && strcmp(stf, "1") == 0;
    const char *tm = cuda_knob("ESSBENCH_CUDA_TREE");
    c->tree_mode = !tm                        ? TREE_AUTO
                   : strcmp(tm, "lane") == 0  ? TREE_LANE
                   : strcmp(tm, "warp") == 0  ? TREE_WARP
                   : strcmp(tm, "spans") == 0 ? TREE_SPANS
                                              : TREE_AUTO;
    const char *pk = cuda_knob("ESSBENCH_CUDA_PACKED");
    c->classify_packed = !(pk && strcmp(pk, "0") == 0);
    /* the k-d builder's small nodes (kd_parallel.cu), chosen by a warp
     * from their cells: at most ESSBENCH_CUDA_KD_SMALL cells (0: none, the
     * reduce folds every node; a number up to 2^20, checked above),
     * KP_SMALL unless set */
    const char *ks = cuda_knob("ESSBENCH_CUDA_KD_SMALL");
    c->kd_small = ks ? (unsigned)strtoul(ks, NULL, 10) : KP_SMALL;
    /* its narrow nodes, below which tasks build the tree: at most
     * ESSBENCH_CUDA_KD_TASKS cells (0: no tasks), KP_TASKS unless set */
    const char *kt = cuda_knob("ESSBENCH_CUDA_KD_TASKS");
    c->kd_tasks = kt ? (unsigned)strtoul(kt, NULL, 10) : KP_TASKS;
    /* the tasks' nodes numbered on the host, as where their sort keys
     * overflow (kd_parallel.cu), for tests and A/B */
    const char *hn = cuda_knob("ESSBENCH_CUDA_KD_HOST_NUMBERING");
    c->kd_host_numbering = hn && strcmp(hn, "1") == 0;
    /* The k-d builder's level launches (kd_parallel.cu): 1 turns PDL off,
     * otherwise the first build decides from the loaded code. */
    const char *np = cuda_knob("ESSBENCH_CUDA_KD_NO_PDL");
    c->kd_pdl = np && strcmp(np, "1") == 0 ? 0 : -1;
    snprintf(c->device_name, sizeof c->device_name, "%s", info->name);
    c->total_mem = prop.totalGlobalMem;
    for (int a = 0; a < 3; a++) c->max_tex3d[a] = prop.maxTexture3D[a];
    c->use_kind = ESS_STRUCT_NAIVE;

    ess_status st = ESS_OK;
    cudaError_t e = cudaSetDevice(device);
    if (e == cudaSuccess) e = cudaStreamCreateWithFlags(&c->stream, cudaStreamNonBlocking);
    if (e == cudaSuccess) e = cudaEventCreate(&c->ev0);
    if (e == cudaSuccess) e = cudaEventCreate(&c->ev1);
    if (e == cudaSuccess) e = cudaMalloc((void **)&c->d_counters, 4 * sizeof(unsigned long long));
    if (e != cudaSuccess) {
        st = ess_cuda_fail(err, e, "cuda: creating the context on device %d (%s)", device, info->name);
        cuda_destroy(c);
        /* A device that is listed but cannot take a context (e.g. busy in
         * exclusive mode) cannot run this backend. */
        return st == ESS_E_NOMEM ? st : ESS_E_BACKEND;
    }
    *ctx = c;
    return ESS_OK;
}

/* The k-d builder of a KD or HYBRID build: the cell builders run here, the
 * default is the parallel one (the core resolves DEFAULT before build(), a
 * direct caller may pass it), the sweep builder is the OpenMP backend's. */
static ess_status cuda_kd_builder(const ess_build_params *params, int *builder, ess_error *err)
{
    switch (params->builder) {
    case ESS_KD_BUILDER_DEFAULT:
    case ESS_KD_BUILDER_PARALLEL: *builder = ESS_KD_BUILDER_PARALLEL; return ESS_OK;
    case ESS_KD_BUILDER_BINNED: *builder = ESS_KD_BUILDER_BINNED; return ESS_OK;
    case ESS_KD_BUILDER_SWEEP:
        return ess_fail(err, ESS_E_USAGE,
                        "cuda: the sweep builder runs on the CPU; use --build-backend omp or --builder parallel|binned");
    default: return ess_fail(err, ESS_E_USAGE, "cuda: unknown k-d builder %d", params->builder);
    }
}

/* build(): what each structure is built by. */
static ess_status cuda_build(void *ctx, const ess_build_params *params, ess_accel *out, ess_phases *ph,
                             ess_error *err)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    ess_status st = ess_cuda_enter(c, err);
    if (st) return st;
    memset(out, 0, sizeof *out);
    out->kind = params->kind;
    int builder = 0;
    switch (params->kind) {
    case ESS_STRUCT_NAIVE: return ESS_OK;
    case ESS_STRUCT_GRID: break;
    case ESS_STRUCT_LBVH: break;
    case ESS_STRUCT_KD:
    case ESS_STRUCT_HYBRID:
        st = cuda_kd_builder(params, &builder, err);
        if (st) return st;
        break;
    default: return ess_fail(err, ESS_E_USAGE, "cuda: unknown structure kind %d", (int)params->kind);
    }
    if (!c->vol || !c->have_tf)
        return ess_fail(err, ESS_E_INTERNAL, "cuda build: called before load_volume/set_tf");
    switch (params->kind) {
    case ESS_STRUCT_LBVH: return ess_cuda_lbvh_build(c, params, &out->tree, ph, err);
    case ESS_STRUCT_KD: return ess_cuda_kd_build(c, params, builder, &out->tree, ph, err);
    case ESS_STRUCT_HYBRID: return ess_cuda_hybrid_build(c, params, builder, out, ph, err);
    default: return ess_cuda_grid_build(c, params, out, ph, err);
    }
}

extern "C" __attribute__((visibility("default"))) const ess_backend_v1 essbench_backend_v1 = {
    ESS_BACKEND_ABI_VERSION, /* abi_version */
    sizeof(ess_backend_v1),  /* struct_size */
    "cuda",                  /* name */
    cuda_describe,
    cuda_create,
    cuda_destroy,
    ess_cuda_load_volume,
    ess_cuda_set_tf,
    ess_cuda_classify,
    cuda_build,
    ess_cuda_use_accel,
    ess_cuda_render,
};
