/* exr_read.h -- reads an EXR frame back (every channel as float), for tests and tools that
 * check what the library wrote (tests/support/exr_read.c). Not part of the library. C
 * declarations without extern "C" of their own, like the library's internal headers. */
#ifndef INSITU_TESTS_EXR_READ_H
#define INSITU_TESTS_EXR_READ_H

#include "exr_writer.h"
#include "util.h"

typedef struct insitu__exr_readback {
    int width, height;
    int channel_count;
    char channel_names[INSITU__EXR_MAX_CHANNELS * 2][32];
    float *channel_data[INSITU__EXR_MAX_CHANNELS * 2];   /* malloc'd, width*height, top row first */
    int channel_is_half[INSITU__EXR_MAX_CHANNELS * 2];
    int64_t step;
    double time;
    float world_to_camera[16], world_to_ndc[16];
    char *params_text;         /* malloc'd or NULL */
    char *camera_name;         /* malloc'd or NULL */
    insitu__compression compression;
} insitu__exr_readback;
insitu_result insitu__exr_read(const char *path, insitu__exr_readback *out, insitu__msg *m);
void insitu__exr_readback_free(insitu__exr_readback *rb);
/* The channel named `name`, or NULL. */
const float *insitu__exr_find(const insitu__exr_readback *rb, const char *name);

#endif /* INSITU_TESTS_EXR_READ_H */
