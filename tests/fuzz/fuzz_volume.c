/* fuzz_volume.c - the volume readers' common check for the fuzz harnesses
 * (fuzz_volume, see fuzz_common.h); apart from fuzz_common.c so that the
 * JSON harnesses need not link the readers. */
#include "fuzz_common.h"

#include "bw.h"
#include "volume.h"

#include <math.h>
#include <stdlib.h>

#define MAX_VOXELS ((int64_t)4 << 20)

int fuzz_volume(const struct vol_opts *o)
{
    struct vol *v;
    const struct vol_info *in;
    int64_t nvox = 1;
    void *slice;
    size_t vsize;

    bw_errclear();
    v = vol_open(o);
    if (v == NULL) {
        FUZZ_CHECK(bw_errmsg()[0] != '\0', "vol_open failed without a message");
        return 0;
    }
    in = vol_info(v);
    for (int a = 0; a < 3; a++) {
        FUZZ_CHECK(in->dims[a] >= 1, "vol_info: a dim < 1");
        FUZZ_CHECK(isfinite(in->spacing[a]) && in->spacing[a] > 0,
                   "vol_info: a spacing not finite and > 0");
        nvox = in->dims[a] > MAX_VOXELS / nvox ? MAX_VOXELS + 1 : nvox * in->dims[a];
    }
    FUZZ_CHECK(in->stored_type == BW_U8 || in->stored_type == BW_U16 ||
               in->stored_type == BW_RGBA8, "vol_info: stored type not u8/u16/rgba8");
    FUZZ_CHECK((in->stored_type == BW_RGBA8) ==
               (in->input_type == BW_RGB8 || in->input_type == BW_RGBA8),
               "vol_info: colour input not stored as rgba8");
    FUZZ_CHECK(bw_type_size(in->input_type) != 0, "vol_info: unknown input type");
    FUZZ_CHECK(isfinite(in->map_lo) && isfinite(in->map_hi) &&
               in->map_lo != in->map_hi, "vol_info: value mapping empty");
    if (nvox <= MAX_VOXELS) {
        vsize = bw_type_size(in->stored_type);
        slice = malloc((size_t)(in->dims[0] * in->dims[1]) * vsize);
        FUZZ_CHECK(slice != NULL, "out of memory");
        for (int64_t z = 0; z < in->dims[2]; z++)
            if (vol_read_slices(v, 1, slice) < 0) {
                FUZZ_CHECK(bw_errmsg()[0] != '\0', "a read failed without a message");
                break;
            }
        free(slice);
    }
    vol_close(v);
    return 1;
}
