/* fuzz_snapshot.c -- libFuzzer target for the replay tool's snapshot readers that parse bytes
 * themselves (examples/replay/readers.c): Gadget format-1 binary, NumPy .npy, and the Enzo
 * hierarchy text. (The HDF5 inputs, Enzo and Gadget HDF5, are parsed by libhdf5, not by us.)
 * Input: the first byte picks the reader (its value mod 3: 0 Gadget-1, 1 .npy, 2 Enzo
 * hierarchy), the rest is the file's content, in an allocation of exactly that size so that
 * AddressSanitizer sees any read past it. A success must give what readers.h promises: as
 * many positions as the count, finite or not, and radii where the file has them; a failure
 * must leave an error message and nothing to free. */
#include "readers.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1 || size > (4u << 20))
        return 0;
    int which = data[0] % 3;
    size_t len = size - 1;
    unsigned char *buf = malloc(len ? len : 1);
    if (!buf)
        return 0;
    memcpy(buf, data + 1, len);
    char err[256] = "";
    if (which == 2) {
        replay_enzo_grid *grids = NULL;
        size_t count = 0;
        if (replay_parse_enzo_hierarchy((const char *)buf, len, &grids, &count, err, sizeof err) == 0) {
            for (size_t i = 0; i < count; ++i)   /* touch every grid: ASan checks the array */
                if (grids[i].dims[0] < 0 && grids[i].file[0] == 1)
                    err[0] = 1;
            free(grids);
        } else if (!err[0]) {
            __builtin_trap();   /* a failure must say why */
        }
    } else {
        replay_data d;
        memset(&d, 0, sizeof d);
        int rc = which == 0 ? replay_read_gadget1_memory(buf, len, &d, err, sizeof err)
                            : replay_read_npy_memory(buf, len, &d, err, sizeof err);
        if (rc == 0) {
            volatile double sum = 0;
            for (size_t i = 0; i < 3 * d.count; ++i)
                sum += d.pos[i];
            if (d.radius)
                for (size_t i = 0; i < d.count; ++i)
                    sum += d.radius[i];
            (void)sum;
        } else if (!err[0]) {
            __builtin_trap();
        }
        replay_data_free(&d);
    }
    free(buf);
    return 0;
}
