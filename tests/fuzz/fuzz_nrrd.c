/* fuzz_nrrd - libFuzzer harness for the NRRD header reader
 * (preprocess/nrrd.c) through vol_open: the input is written as the
 * attached header in.nrrd (a detached header can name itself, "data file:
 * in.nrrd"), and a volume that opens is read through (fuzz_volume). */
#include "fuzz_common.h"
#include "volume.h"

#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct vol_opts o;
    memset(&o, 0, sizeof o);
    o.path = fuzz_write("in.nrrd", data, size);
    fuzz_volume(&o);
    return 0;
}
