/* prep.c - the preprocessing job; see prep.h. */
#include "prep.h"
#include "bricker.h"
#include "store.h"

#include <cjson/cJSON.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static char *metadata_json(const struct prep_opts *o, const struct vol_info *vi,
                           const struct store_meta *m)
{
    cJSON *root = cJSON_CreateObject(), *prov = cJSON_CreateObject(),
          *map = cJSON_CreateObject();
    char when[64];
    time_t now = time(NULL);
    strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", gmtime(&now));
    cJSON_AddStringToObject(root, "format", "brickwall-store");
    cJSON_AddNumberToObject(root, "version", STORE_VERSION);
    cJSON_AddItemToObject(root, "provenance", prov);
    cJSON_AddStringToObject(prov, "input", vi->source);
    cJSON_AddStringToObject(prov, "input_format", vi->format);
    cJSON_AddStringToObject(prov, "tool", "brickwall-prep");
    if (o->provenance)
        cJSON_AddStringToObject(prov, "command", o->provenance);
    cJSON_AddStringToObject(prov, "created", when);
    double dims[3] = {(double)m->dims[0], (double)m->dims[1], (double)m->dims[2]};
    cJSON_AddItemToObject(root, "dims", cJSON_CreateDoubleArray(dims, 3));
    cJSON_AddItemToObject(root, "spacing", cJSON_CreateDoubleArray(m->spacing, 3));
    cJSON_AddNumberToObject(root, "brick", m->brick);
    cJSON_AddNumberToObject(root, "shards", m->nshards);
    cJSON_AddItemToObject(root, "value_mapping", map);
    cJSON_AddStringToObject(map, "input_type", bw_type_name(vi->input_type));
    cJSON_AddStringToObject(map, "stored_type", bw_type_name(vi->stored_type));
    cJSON_AddNumberToObject(map, "input_at_stored_0", m->map_lo);
    cJSON_AddNumberToObject(map, "input_at_stored_max", m->map_hi);
    cJSON_AddBoolToObject(map, "declared_range", vi->have_range);
    if (vi->have_range)
        cJSON_AddNumberToObject(map, "clamped_voxels", (double)vi->clamped);
    if (vi->inf_count)
        cJSON_AddNumberToObject(map, "infinite_voxels", (double)vi->inf_count);
    if (vi->nodata) {
        cJSON *nd = cJSON_CreateObject();
        cJSON_AddItemToObject(root, "no_data", nd);
        cJSON_AddNumberToObject(nd, "stored", 0);
        cJSON_AddNumberToObject(nd, "voxels", (double)vi->nan_count);
        cJSON_AddStringToObject(nd, "input", "NaN");
    }
    char *s = cJSON_PrintUnformatted(root);
    cJSON_Delete(root);
    return s;
}

static void progress_bar(int64_t done, int64_t total, double t0, size_t slice_bytes)
{
    double dt = bw_now() - t0, frac = total ? (double)done / (double)total : 1.0;
    int fill = (int)(frac * 40);
    char bar[41];
    for (int i = 0; i < 40; i++)
        bar[i] = i < fill ? '#' : ' ';
    bar[40] = '\0';
    fprintf(stderr, "\rbrickwall-prep [%s] %3.0f%%  %7.1f MB/s", bar, 100 * frac,
            dt > 0 ? (double)done * (double)slice_bytes / dt / 1e6 : 0.0);
    if (done == total)
        fputc('\n', stderr);
}

int prep_store(const struct prep_opts *o, struct prep_result *r)
{
    struct vol *vol = NULL;
    struct store_writer *w = NULL;
    struct bricker *br = NULL;
    void *buf = NULL;
    char *json = NULL;
    int rc = 0;
    double t0 = bw_now();
    size_t mem = o->mem ? o->mem : (size_t)1 << 30;

    memset(r, 0, sizeof *r);
    if (!(vol = vol_open(&o->vol)))
        return -BW_EFORMAT;
    const struct vol_info *vi = vol_info(vol);
    struct store_meta m = {0};
    memcpy(m.dims, vi->dims, sizeof m.dims);
    memcpy(m.spacing, vi->spacing, sizeof m.spacing);
    m.brick = o->brick ? o->brick : 64;
    m.type = vi->stored_type;
    m.input_type = vi->input_type;
    m.map_lo = vi->map_lo;
    m.map_hi = vi->map_hi;
    m.nodata = vi->nodata;
    m.nshards = o->shards ? o->shards : 1;
    if (!(w = store_writer_create(o->out, &m, o->replicated_max ? o->replicated_max
                                                                : STORE_REPLICATED_MAX,
                                  o->force))) {
        rc = -BW_EIO;
        goto out;
    }
    store_writer_set_cancel(w, o->interrupted);
    /* Slices are read in batches that, with the bricker's buffers, fit mem. */
    size_t slice = (size_t)vi->dims[0] * (size_t)vi->dims[1] * bw_type_size(vi->stored_type);
    size_t fixed = bricker_memory(w, vi->stored_type);
    if (fixed + slice > mem) {
        rc = bw_error(BW_ENOMEM, "--mem: %zu bytes is too small: slices of %lldx%lld need %zu MiB",
                      mem, (long long)vi->dims[0], (long long)vi->dims[1],
                      ((fixed + slice) >> 20) + 1);
        goto out;
    }
    /* Row mode (whole-brick writes) when a row of bricks per level fits too. */
    size_t rows = bricker_row_memory(w, vi->stored_type);
    int row_mode = fixed + slice + rows <= mem;
    if (row_mode)
        fixed += rows;
    int64_t batch = (int64_t)((mem - fixed) / 2 / slice);
    if (batch > (int64_t)((64u << 20) / slice))
        batch = (int64_t)((64u << 20) / slice);
    if (batch < 1)
        batch = 1;
    if (batch > vi->dims[2])
        batch = vi->dims[2];
    if (!(buf = malloc((size_t)batch * slice)) || !(br = bricker_create(w, vi->stored_type, row_mode))) {
        rc = bw_error(BW_ENOMEM, "brickwall-prep: no memory for %lld slices", (long long)batch);
        goto out;
    }
    double last = 0;
    for (int64_t z = 0; z < vi->dims[2]; z += batch) {
        int64_t n = vi->dims[2] - z < batch ? vi->dims[2] - z : batch;
        if ((rc = vol_read_slices(vol, n, buf)) < 0)
            goto out;
        for (int64_t k = 0; k < n; k++)
            if ((rc = bricker_slice(br, (char *)buf + (size_t)k * slice)) < 0)
                goto out;
        if (o->interrupted && *o->interrupted) {
            rc = bw_error(BW_EIO, "interrupted by signal %d; no store written", *o->interrupted);
            goto out;
        }
        if (o->progress && (bw_now() - last > 0.1 || z + n == vi->dims[2])) {
            progress_bar(z + n, vi->dims[2], t0, slice);
            last = bw_now();
        }
    }
    if ((rc = bricker_finish(br)) < 0)
        goto out;
    /* last chance to honour a signal; the commit below is atomic anyway */
    if (o->interrupted && *o->interrupted) {
        rc = bw_error(BW_EIO, "interrupted by signal %d; no store written", *o->interrupted);
        goto out;
    }
    const struct oct_layout *lay = store_writer_layout(w);
    memcpy(r->dims, vi->dims, sizeof r->dims);
    r->levels = lay->nlevels;
    r->bricks = lay->nbricks;
    r->store_bytes = store_writer_bytes(w);
    r->input_bytes = (uint64_t)slice * (uint64_t)vi->dims[2];
    r->stored_type = bw_type_name(vi->stored_type);
    r->input_type = bw_type_name(vi->input_type);
    r->have_range = vi->have_range;
    r->map_lo = m.map_lo;
    r->map_hi = m.map_hi;
    r->clamped = vi->clamped;
    r->nodata = vi->nodata;
    r->nan_count = vi->nan_count;
    r->inf_count = vi->inf_count;
    if (!(json = metadata_json(o, vi, &m))) {
        rc = bw_error(BW_ENOMEM, "no memory for metadata");
        goto out;
    }
    rc = store_writer_commit(w, json);
    w = NULL;
    r->seconds = bw_now() - t0;
out:
    store_writer_abort(w);
    bricker_destroy(br);
    vol_close(vol);
    free(buf);
    free(json);
    return rc;
}
