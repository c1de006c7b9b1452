/* exr_writer.h -- OpenEXR output, temp file + rename (exr_writer.c). Never installed. */
#ifndef INSITU_EXR_WRITER_H
#define INSITU_EXR_WRITER_H

#include "util.h"

typedef enum insitu__compression {
    INSITU__COMPRESS_NONE = 0, INSITU__COMPRESS_RLE, INSITU__COMPRESS_ZIPS,
    INSITU__COMPRESS_ZIP, INSITU__COMPRESS_PIZ, INSITU__COMPRESS_PXR24,
    INSITU__COMPRESS_B44, INSITU__COMPRESS_B44A, INSITU__COMPRESS_DWAA, INSITU__COMPRESS_DWAB
} insitu__compression;

#define INSITU__EXR_MAX_CHANNELS 16
#define INSITU__EXR_MAX_STRIDE 4


typedef struct insitu__exr_channel {
    const char *name;          /* "R", "G", "B", "A", "Z", "grid.R", ... */
    const float *data;         /* width*height values, row 0 at the top of the image; value i
                                  at data[i * stride] */
    size_t stride;             /* floats between values: 0 or 1 planar, 4 for one of RGBA
                                  interleaved (at most INSITU__EXR_MAX_STRIDE) */
    bool force_float;          /* write as FLOAT even when the image is half (Z) */
} insitu__exr_channel;

typedef struct insitu__exr_image {
    int width, height;
    int channel_count;
    insitu__exr_channel channels[INSITU__EXR_MAX_CHANNELS];
    bool half;
    insitu__compression compression;
    int64_t step;
    double time;
    bool has_matrices;
    float world_to_camera[16];
    float world_to_ndc[16];
    const char *params_text;   /* may be NULL */
    const char *camera_name;   /* may be NULL */
} insitu__exr_image;

/* Writes img to `path`: to a temporary file in the same folder, then rename(2). On any failure
 * the temporary file is removed, `path` is untouched, and a message names the cause.
 * Attributes: "insitu.step" (int, and "insitu.stepString" when it does not fit an int),
 * "insitu.time" (double), "worldToCamera", "worldToNDC" (m44f), "insitu.params" (string),
 * "insitu.camera" (string), "software". Premultiplied alpha, as EXR requires. */
insitu_result insitu__exr_write(const char *path, const insitu__exr_image *img, insitu__msg *m);
/* Temporary files of writers that died (killed mid-frame) in the output folder. */
typedef struct insitu__stale_report {
    int removed;               /* files removed */
    uint64_t bytes;            /* their size */
    int kept_recent;           /* dead pid here but changed within min_age_s: left alone */
    char first[320];           /* the first one removed, for the log */
} insitu__stale_report;
/* Removes from `dir` the temporary files insitu__exr_write leaves when its process is killed
 * mid-frame: exactly FRAME.tmp.PID.N where FRAME is a name `pattern` makes for one of the
 * cameras, a regular file (not a link) of ours, whose PID is not a live process (kill(pid, 0)
 * says ESRCH; never our own pid) and which has not changed for min_age_s seconds (a writer on
 * another machine sharing the folder has pids this one cannot see). Errors are ignored: a file
 * left behind costs disk, never a frame. */
void insitu__exr_remove_stale(const char *dir, const char *pattern, const char *const *cameras, int ncam,
                              double min_age_s, insitu__stale_report *rep);
/* Whether the OpenEXR library in use can write compression c, found by encoding a tiny image
 * in memory (OpenEXRCore 3.1 cannot write DWAA/DWAB: insitu__exr_write then fails with
 * INSITU_ERR_EXR). For checking a params file before the first frame. */
bool insitu__exr_compression_supported(insitu__compression c);

#endif /* INSITU_EXR_WRITER_H */
