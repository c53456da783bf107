/* fuzz_tiff - libFuzzer harness for the TIFF reader (preprocess/tiff.c,
 * libtiff underneath) through vol_open: the input is written as the
 * multi-page file in.tif, and a volume that opens is read through
 * (fuzz_volume). */
#include "fuzz_common.h"
#include "volume.h"

#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct vol_opts o;
    memset(&o, 0, sizeof o);
    o.path = fuzz_write("in.tif", data, size);
    fuzz_volume(&o);
    return 0;
}
