/* fuzz_raw - libFuzzer harness for prep's raw-input options (vol_opts_set,
 * preprocess/volume.c) and the raw reader.  Input: five lines, the values of
 * --dims, --type, --endian, --spacing and --range (an empty line: option not
 * given), then the raw voxel bytes.  Each accepted value must satisfy the
 * option's contract; when all are accepted the bytes are written as in.raw
 * and opened and read through (fuzz_volume). */
#include "fuzz_common.h"
#include "bw.h"
#include "volume.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static const char *const opts[5] = {"dims", "type", "endian", "spacing", "range"};

static void check_set(const struct vol_opts *o, int k)
{
    switch (k) {
    case 0:
        for (int a = 0; a < 3; a++)
            FUZZ_CHECK(o->dims[a] >= 1 && o->dims[a] <= ((int64_t)1 << 31),
                       "--dims accepted a size outside 1..2^31");
        break;
    case 1:
        FUZZ_CHECK(bw_type_size(o->type) != 0, "--type accepted an unknown type");
        break;
    case 3:
        FUZZ_CHECK(o->have_spacing, "--spacing accepted but not set");
        for (int a = 0; a < 3; a++)
            FUZZ_CHECK(isfinite(o->spacing[a]) && o->spacing[a] > 0,
                       "--spacing accepted a value not finite and > 0");
        break;
    case 4:
        FUZZ_CHECK(o->have_range && isfinite(o->range[0]) &&
                   isfinite(o->range[1]) && o->range[0] < o->range[1],
                   "--range accepted an empty or non-finite range");
        break;
    default:
        break;
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct vol_opts o;
    size_t pos = 0;
    int ok = 1;

    memset(&o, 0, sizeof o);
    for (int k = 0; k < 5; k++) {
        const uint8_t *nl = pos < size ? memchr(data + pos, '\n', size - pos) : NULL;
        size_t n = nl ? (size_t)(nl - (data + pos)) : size - pos;
        char *value = malloc(n + 1);
        FUZZ_CHECK(value != NULL, "out of memory");
        memcpy(value, data + pos, n);
        value[n] = '\0';
        pos += n + (nl != NULL);
        if (n > 0 && strlen(value) == n) {
            bw_errclear();
            if (vol_opts_set(&o, opts[k], value) == 0)
                check_set(&o, k);
            else {
                FUZZ_CHECK(bw_errmsg()[0] != '\0', "an option refused without a message");
                ok = 0;
            }
        }
        free(value);
    }
    if (ok) {
        o.path = fuzz_write("in.raw", data + pos, size - pos);
        fuzz_volume(&o);
    }
    return 0;
}
