/* load_volume and set_tf: the volume goes into a 3-D CUDA array behind two
 * texture objects, the baked TF into a float4 table plus its alpha prefix.
 *
 * Why two textures on one array: the hardware filter (--filter hw) needs
 * linear filtering, which for integer texels only exists in normalised-float
 * read mode; the software filter and exact range work need the stored
 * integers back unchanged, which point sampling in element-type mode gives.
 *
 * Why a second, linear copy (when it fits): classification and the grid's
 * range build read every voxel plus a halo; coalesced global loads do that
 * several times faster than texture fetches, which return one texel per
 * fetch. On 1024^3 uint8 it costs 1 GiB; when the card has no room for it
 * the kernels read through the point texture instead (same results). */
#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include "backend.cuh"

void ess_cuda_free_volume(ess_cuda_ctx *c)
{
    if (c->tex_filter) cudaDestroyTextureObject(c->tex_filter);
    if (c->tex_point) cudaDestroyTextureObject(c->tex_point);
    if (c->array) cudaFreeArray(c->array);
    if (c->d_linear) cudaFree(c->d_linear);
    c->tex_filter = 0;
    c->tex_point = 0;
    c->array = NULL;
    c->d_linear = NULL;
    c->vol = NULL;
    c->voxels = 0;
    /* Ranges and flags belong to the volume. */
    c->grid.ranges_valid = 0;
    c->grid.flags_valid = 0;
    c->grid.host_visible = NULL;
    c->grid.host_range = NULL;
    c->use_kind = ESS_STRUCT_NAIVE;
    c->d_use_visible = NULL;
    /* So does the LBVH built here. */
    c->lbvh.valid = 0;
    c->lbvh.host_nodes = NULL;
    c->d_use_nodes = NULL;
}

void ess_cuda_free_tf(ess_cuda_ctx *c)
{
    if (c->d_tf) cudaFree(c->d_tf);
    if (c->d_prefix) cudaFree(c->d_prefix);
    c->d_tf = NULL;
    c->d_prefix = NULL;
    c->tf_cap = 0;
    c->have_tf = 0;
}

static cudaChannelFormatDesc channel_of(ess_voxel_type t)
{
    switch (t) {
    case ESS_VOXEL_U8: return cudaCreateChannelDesc<unsigned char>();
    case ESS_VOXEL_U16: return cudaCreateChannelDesc<unsigned short>();
    case ESS_VOXEL_I16: return cudaCreateChannelDesc<short>();
    default: return cudaCreateChannelDesc<float>();
    }
}

/* Normalised-float texels back to data units (unorm: v/(2^n-1); snorm16:
 * v/32767, so -32768 reads as -32767: a one-step difference at the very
 * bottom of the int16 range that only the hardware filter has). */
static float hw_scale_of(ess_voxel_type t)
{
    switch (t) {
    case ESS_VOXEL_U8: return 255.0f;
    case ESS_VOXEL_U16: return 65535.0f;
    case ESS_VOXEL_I16: return 32767.0f;
    default: return 1.0f;
    }
}

/* Bytes per voxel (ess_voxel_size is in the core, which the plugin does not
 * link). */
static size_t esize_of(ess_voxel_type type)
{
    switch (type) {
    case ESS_VOXEL_U8: return 1;
    case ESS_VOXEL_U16: return 2;
    case ESS_VOXEL_I16: return 2;
    case ESS_VOXEL_F32: return 4;
    case ESS_VOXEL_F64: return 8;
    default: return 0;
    }
}

/* Stages `rows` consecutive rows of the volume, starting at row r0
 * (row = z*dy + y), as pitched rows of device elements: element LEAD + x
 * holds voxel x, the padding before and after holds copies of the row's
 * first and last voxel (backend.cuh). float64 is narrowed to float32 here,
 * the same cast the CPU applies. */
template <typename T>
static void fill_edges(T *row, uint64_t dx, uint32_t pitch)
{
    for (uint32_t i = 0; i < ESS_CUDA_LIN_LEAD; i++) row[i] = row[ESS_CUDA_LIN_LEAD];
    for (uint64_t i = ESS_CUDA_LIN_LEAD + dx; i < pitch; i++) row[i] = row[ESS_CUDA_LIN_LEAD + dx - 1];
}

static void stage_rows(const ess_volume *v, uint64_t r0, uint64_t rows, uint32_t pitch, size_t es, void *dst)
{
    const uint64_t dx = v->dims[0];
    for (uint64_t r = 0; r < rows; r++) {
        char *row = (char *)dst + r * pitch * es;
        uint64_t first = (r0 + r) * dx;
        if (v->type == ESS_VOXEL_F64) {
            const double *src = (const double *)v->data + first;
            float *d = (float *)row + ESS_CUDA_LIN_LEAD;
            for (uint64_t i = 0; i < dx; i++) d[i] = (float)src[i];
        } else {
            memcpy(row + ESS_CUDA_LIN_LEAD * es, (const char *)v->data + first * es, (size_t)(dx * es));
        }
        switch (es) {
        case 1: fill_edges((uint8_t *)row, dx, pitch); break;
        case 2: fill_edges((uint16_t *)row, dx, pitch); break;
        default: fill_edges((uint32_t *)row, dx, pitch); break;
        }
    }
}

static const char *type_name(ess_voxel_type t)
{
    switch (t) {
    case ESS_VOXEL_U8: return "uint8";
    case ESS_VOXEL_U16: return "uint16";
    case ESS_VOXEL_I16: return "int16";
    case ESS_VOXEL_F32: return "float32";
    case ESS_VOXEL_F64: return "float64";
    default: return "?";
    }
}

/* The slab upload: z-slabs (or row blocks of one slice, when a slice is
 * larger than a staging buffer) copied from the mapped file into pinned
 * memory as pitched rows, and from there, asynchronously, into the array
 * (which reads the rows' data part) and the linear copy (which takes them
 * whole). Host memory stays at two staging buffers whatever the volume. */
static ess_status upload(ess_cuda_ctx *c, const ess_volume *v, ess_error *err)
{
    const uint64_t dx = (uint64_t)c->dims[0], dy = (uint64_t)c->dims[1], dz = (uint64_t)c->dims[2];
    const size_t es = c->esize;
    const uint32_t pitch = c->lin_pitch;
    const uint64_t row_bytes = (uint64_t)pitch * es, slice_bytes = row_bytes * dy;
    const uint64_t total = slice_bytes * dz;
    size_t cap = ESS_CUDA_STAGING_BYTES;
    if ((uint64_t)cap > total) cap = (size_t)total;
    if ((uint64_t)cap < row_bytes) cap = (size_t)row_bytes;

    /* A chunk is `slices` whole slices, or `rows` rows of one slice. */
    uint64_t slices = cap / slice_bytes, rows = dy;
    if (slices == 0) {
        slices = 1;
        rows = cap / row_bytes;
    }

    void *stage[2] = {NULL, NULL};
    cudaEvent_t done[2] = {NULL, NULL};
    ess_status st = ESS_OK;
    cudaError_t e = cudaSuccess;
    char sz[32];
    const char *what = "";
    for (int b = 0; b < 2 && e == cudaSuccess; b++) {
        what = "cudaHostAlloc(upload staging)";
        e = cudaHostAlloc(&stage[b], cap, cudaHostAllocDefault);
        if (e == cudaSuccess) {
            what = "cudaEventCreate(upload)";
            e = cudaEventCreateWithFlags(&done[b], cudaEventDisableTiming);
        }
    }
    int buf = 0;
    for (uint64_t z = 0; z < dz && e == cudaSuccess; z += slices) {
        uint64_t nz = dz - z < slices ? dz - z : slices;
        for (uint64_t y = 0; y < dy && e == cudaSuccess; y += rows) {
            uint64_t ny = dy - y < rows ? dy - y : rows;
            what = "cudaEventSynchronize(upload slab)";
            e = cudaEventSynchronize(done[buf]);
            if (e != cudaSuccess) break;
            uint64_t r0 = z * dy + y, nrows = nz * ny;   /* ny == dy whenever nz > 1 */
            stage_rows(v, r0, nrows, pitch, es, stage[buf]);

            if (c->array) {
                cudaMemcpy3DParms p;
                memset(&p, 0, sizeof p);
                p.srcPtr = make_cudaPitchedPtr((char *)stage[buf] + ESS_CUDA_LIN_LEAD * es, (size_t)row_bytes,
                                               (size_t)dx, (size_t)ny);
                p.dstArray = c->array;
                p.dstPos = make_cudaPos(0, (size_t)y, (size_t)z);
                p.extent = make_cudaExtent((size_t)dx, (size_t)ny, (size_t)nz);
                p.kind = cudaMemcpyHostToDevice;
                what = "cudaMemcpy3DAsync(volume slab -> array)";
                e = cudaMemcpy3DAsync(&p, c->stream);
            }
            if (e == cudaSuccess && c->d_linear) {
                what = "cudaMemcpyAsync(volume slab -> linear copy)";
                e = cudaMemcpyAsync((char *)c->d_linear + r0 * row_bytes, stage[buf], (size_t)(nrows * row_bytes),
                                    cudaMemcpyHostToDevice, c->stream);
            }
            if (e == cudaSuccess) {
                what = "cudaEventRecord(upload slab)";
                e = cudaEventRecord(done[buf], c->stream);
            }
            buf ^= 1;
        }
    }
    if (e == cudaSuccess) {
        what = "cudaStreamSynchronize(upload)";
        e = cudaStreamSynchronize(c->stream);
    }
    if (e != cudaSuccess)
        st = ess_cuda_fail(err, e, "%s of %s (%s)", what, v->path[0] ? v->path : "volume",
                           ess_cuda_size_str(sz, sizeof sz, (double)total));
    for (int b = 0; b < 2; b++) {
        if (done[b]) cudaEventDestroy(done[b]);
        if (stage[b]) cudaFreeHost(stage[b]);
    }
    return st;
}

ess_status ess_cuda_load_volume(void *ctx, const ess_volume *vol, ess_phases *ph, ess_error *err)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    ess_status st = ess_cuda_enter(c, err);
    if (st) return st;
    ess_cuda_free_volume(c);

    const char *name = vol->path[0] ? vol->path : "volume";
    ess_voxel_type dtype = vol->type == ESS_VOXEL_F64 ? ESS_VOXEL_F32 : vol->type;
    size_t es = esize_of(dtype);
    if (es == 0) return ess_fail(err, ESS_E_INPUT, "%s: unknown voxel type %d", name, (int)vol->type);
    for (int a = 0; a < 3; a++)
        if (vol->dims[a] == 0)
            return ess_fail(err, ESS_E_INPUT, "%s: axis %d has no voxels", name, a);

    /* Memory first, before anything touches vol->data: a volume that cannot
     * fit is refused with the sizes, never attempted. Doubles, since
     * dims*size can exceed 64 bits for absurd inputs. A rendering context
     * needs the texture array (the linear copy is optional); a build-only
     * one (will_render = 0) needs only the linear copy. */
    double vox = (double)vol->dims[0] * (double)vol->dims[1] * (double)vol->dims[2];
    double arr_bytes = vox * (double)es;
    size_t free_b = 0, total_b = 0;
    ESS_CU(err, cudaMemGetInfo(&free_b, &total_b), "cudaMemGetInfo(device %d)", c->device);
    char need[32], res[32], fr[32], tot[32];
    if (arr_bytes + (double)ESS_CUDA_RESERVE_BYTES > (double)free_b)
        return ess_fail(err, ESS_E_NOMEM,
                        "%s: %llux%llux%llu %s needs %s on the GPU for its %s (plus %s "
                        "working memory); %s has %s free of %s",
                        name, (unsigned long long)vol->dims[0], (unsigned long long)vol->dims[1],
                        (unsigned long long)vol->dims[2], type_name(vol->type),
                        ess_cuda_size_str(need, sizeof need, arr_bytes),
                        c->will_render ? "3-D texture" : "voxels",
                        ess_cuda_size_str(res, sizeof res, (double)ESS_CUDA_RESERVE_BYTES),
                        c->device_name, ess_cuda_size_str(fr, sizeof fr, (double)free_b),
                        ess_cuda_size_str(tot, sizeof tot, (double)total_b));
    static const char axis[3] = {'x', 'y', 'z'};
    for (int a = 0; a < 3; a++)
        if (c->will_render && vol->dims[a] > (uint64_t)c->max_tex3d[a])
            return ess_fail(err, ESS_E_BACKEND,
                            "%s: %c axis of %llu voxels exceeds the 3-D texture limit %d of %s", name,
                            axis[a], (unsigned long long)vol->dims[a], c->max_tex3d[a],
                            c->device_name);

    c->vol = vol;
    for (int a = 0; a < 3; a++) c->dims[a] = (int)vol->dims[a];
    c->voxels = vol->dims[0] * vol->dims[1] * vol->dims[2];
    c->dtype = dtype;
    c->esize = es;
    c->hw_scale = hw_scale_of(dtype);
    c->lin_pitch = ess_cuda_lin_pitch(vol->dims[0]);
    /* The pitched linear copy, plus 16 bytes so that a word load at the end
     * of the last row stays inside the allocation. */
    double lin_bytes = (double)c->lin_pitch * (double)vol->dims[1] * (double)vol->dims[2] * (double)es + 16.0;

    double t0 = ess_cuda_now_ms();
    cudaError_t e;
    if (c->will_render) {
        cudaChannelFormatDesc fd = channel_of(dtype);
        cudaExtent ext = make_cudaExtent((size_t)c->dims[0], (size_t)c->dims[1], (size_t)c->dims[2]);
        e = cudaMalloc3DArray(&c->array, &fd, ext, 0);
        if (e != cudaSuccess) {
            c->array = NULL;
            st = ess_cuda_fail(err, e, "cudaMalloc3DArray(%s, %s)", name,
                               ess_cuda_size_str(need, sizeof need, arr_bytes));
            ess_cuda_free_volume(c);
            return st;
        }
    }

    /* The linear copy: required without the array; with it, only where it
     * leaves the reserve free, and a failure to get it is not an error (the
     * texture path computes the same). ESSBENCH_CUDA_LINEAR=0 turns it off
     * (tests use it to run the texture path). */
    const char *lin_env = getenv("ESSBENCH_CUDA_LINEAR"); /* its value checked at create (backend.cu) */
    int want_linear = !c->will_render || !(lin_env && strcmp(lin_env, "0") == 0);
    if (want_linear && cudaMemGetInfo(&free_b, &total_b) == cudaSuccess &&
        (!c->will_render || lin_bytes + (double)ESS_CUDA_RESERVE_BYTES <= (double)free_b)) {
        e = cudaMalloc(&c->d_linear, (size_t)lin_bytes);
        if (e != cudaSuccess) {
            c->d_linear = NULL;
            if (!c->will_render) {
                st = ess_cuda_fail(err, e, "cudaMalloc(%s voxels %s)", name,
                                   ess_cuda_size_str(need, sizeof need, lin_bytes));
                ess_cuda_free_volume(c);
                return st;
            }
        }
    }
    (void)cudaGetLastError();

    if (c->array) {
        cudaResourceDesc rd;
        memset(&rd, 0, sizeof rd);
        rd.resType = cudaResourceTypeArray;
        rd.res.array.array = c->array;
        cudaTextureDesc td;
        memset(&td, 0, sizeof td);
        for (int a = 0; a < 3; a++) td.addressMode[a] = cudaAddressModeClamp;
        td.normalizedCoords = 0;
        td.filterMode = cudaFilterModeLinear;
        td.readMode = dtype == ESS_VOXEL_F32 ? cudaReadModeElementType : cudaReadModeNormalizedFloat;
        e = cudaCreateTextureObject(&c->tex_filter, &rd, &td, NULL);
        if (e == cudaSuccess) {
            td.filterMode = cudaFilterModePoint;
            td.readMode = cudaReadModeElementType;
            e = cudaCreateTextureObject(&c->tex_point, &rd, &td, NULL);
        }
        if (e != cudaSuccess) {
            st = ess_cuda_fail(err, e, "cudaCreateTextureObject(%s)", name);
            ess_cuda_free_volume(c);
            return st;
        }
    }

    st = upload(c, vol, err);
    if (st) {
        ess_cuda_free_volume(c);
        return st;
    }
    ess_phases_add(ph, "upload", ess_cuda_now_ms() - t0);
    return ESS_OK;
}

/* The renderer's and classifier's view of the baked table: ess_tf_lut_of
 * (tf.h), the float arithmetic the OpenMP backend uses too, so that table
 * positions, and with them occupancy, agree bit for bit; the table itself
 * is the device copy. */
static ess_tf_lut lut_of(const ess_tf *tf, const float *d_rgba)
{
    ess_tf_lut l = ess_tf_lut_of(tf);
    l.rgba = d_rgba;
    return l;
}

ess_status ess_cuda_set_tf(void *ctx, const ess_tf *tf, ess_error *err)
{
    ess_cuda_ctx *c = (ess_cuda_ctx *)ctx;
    ess_status st = ess_cuda_enter(c, err);
    if (st) return st;
    if (tf->entries < 2 || !tf->rgba || !(tf->hi > tf->lo))
        return ess_fail(err, ESS_E_INPUT, "%s: transfer function table of %u entries over [%g, %g]",
                        tf->path[0] ? tf->path : "tf", tf->entries, tf->lo, tf->hi);
    uint32_t n = tf->entries;
    uint32_t *prefix = (uint32_t *)malloc(((size_t)n + 1) * sizeof *prefix);
    if (!prefix) return ess_fail(err, ESS_E_NOMEM, "cuda: out of host memory for the TF prefix");
    prefix[0] = 0;
    for (uint32_t i = 0; i < n; i++) prefix[i + 1] = prefix[i] + (tf->rgba[4u * i + 3u] > 0.0f ? 1u : 0u);

    if (c->tf_cap < n) {
        ess_cuda_free_tf(c);
        char sz[32];
        cudaError_t e = cudaMalloc((void **)&c->d_tf, (size_t)n * sizeof(float4));
        if (e == cudaSuccess) e = cudaMalloc((void **)&c->d_prefix, ((size_t)n + 1) * sizeof(uint32_t));
        if (e != cudaSuccess) {
            free(prefix);
            ess_cuda_free_tf(c);
            return ess_cuda_fail(err, e, "cudaMalloc(transfer function %s)",
                                 ess_cuda_size_str(sz, sizeof sz, (double)n * 20.0));
        }
        c->tf_cap = n;
    }
    cudaError_t e = ess_cuda_copy(c, c->d_tf, tf->rgba, (size_t)n * sizeof(float4), cudaMemcpyHostToDevice);
    if (e == cudaSuccess)
        e = ess_cuda_copy(c, c->d_prefix, prefix, ((size_t)n + 1) * sizeof(uint32_t), cudaMemcpyHostToDevice);
    free(prefix);
    if (e != cudaSuccess) {
        c->have_tf = 0;
        return ess_cuda_fail(err, e, "cudaMemcpyAsync(transfer function, %u entries)", n);
    }
    c->lut = lut_of(tf, (const float *)c->d_tf);
    c->have_tf = 1;
    c->tf_serial++;
    c->grid.flags_valid = 0;
    return ESS_OK;
}
