/* fuzz_nifti - libFuzzer harness for the NIfTI-1 and NIfTI-2 header reader
 * (preprocess/nifti.c) through vol_open: the input is written as in.nii
 * (plain or gzip: the reader goes by the bytes, not the name), and a volume
 * that opens is read through (fuzz_volume). */
#include "fuzz_common.h"
#include "volume.h"

#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct vol_opts o;
    memset(&o, 0, sizeof o);
    o.path = fuzz_write("in.nii", data, size);
    fuzz_volume(&o);
    return 0;
}
