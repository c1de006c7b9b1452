/* exr_writer.c -- OpenEXR (OpenEXRCore) output, temp file + rename. The reader the tests use
 * is tests/support/exr_read.c. */
#define _GNU_SOURCE
#define _FILE_OFFSET_BITS 64
#include "exr_writer.h"
#include "util.h"

#include <openexr.h>

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

/* State shared with OpenEXR's callbacks: our own fd (so that every write error, EFBIG and
 * ENOSPC included, is seen and reported with its errno) and the library's last message (it
 * would otherwise print to stderr). The write callback gets it as its user data argument.
 * The error handler cannot ask the context for it: OpenEXRCore calls the handler with the
 * context's mutex held (from exr_write_header, for instance) and exr_get_user_data takes
 * that mutex again, which deadlocked the simulation on a full disk. So the handler finds the
 * state through a per-thread pointer, set for as long as this thread drives a context. */
typedef struct exr_io {
    int fd;
    int os_errno;              /* first OS error from a write, 0 if none */
    char last_msg[512];
} exr_io;

static _Thread_local exr_io *thread_io;

static void on_exr_error(exr_const_context_t ctxt, exr_result_t code, const char *msg)
{
    (void)ctxt;
    (void)code;
    exr_io *io = thread_io;
    if (!io)
        return;
    snprintf(io->last_msg, sizeof io->last_msg, "%s", msg ? msg : "");
}

static int64_t write_cb(exr_const_context_t ctxt, void *ud, const void *buffer, uint64_t sz,
                        uint64_t offset, exr_stream_error_func_ptr_t error_cb)
{
    exr_io *io = ud;
    const unsigned char *p = buffer;
    uint64_t done = 0;
    if (io->fd < 0)
        return (int64_t)sz;
    if (sz > (uint64_t)INT64_MAX || offset > (uint64_t)INT64_MAX - sz) {
        io->os_errno = io->os_errno ? io->os_errno : EFBIG;
        if (error_cb)
            error_cb(ctxt, EXR_ERR_WRITE_IO, "write past the largest file offset");
        return -1;
    }
    while (done < sz) {
        uint64_t left = sz - done;
        size_t n = left > ((uint64_t)1 << 30) ? ((size_t)1 << 30) : (size_t)left;
        ssize_t w = pwrite(io->fd, p + done, n, (off_t)(offset + done));
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0) {
            int e = w < 0 ? errno : EIO;
            if (!io->os_errno)
                io->os_errno = e;
            if (error_cb)
                error_cb(ctxt, EXR_ERR_WRITE_IO, "cannot write %" PRIu64 " bytes at offset %" PRIu64
                         ": %s", left, offset + done, strerror(e));
            return -1;
        }
        done += (uint64_t)w;
    }
    return (int64_t)done;
}

/* Round to nearest, ties to even, as IEEE 754 and Imath's half(float) do. Overflow (|x| >=
 * 65520, the midpoint between 65504 and 2^16) goes to +-inf, results below 2^-14 become
 * denormals or (at or below 2^-25) signed zero, NaN stays a quiet NaN. */
static uint16_t float_to_half(float f)
{
    uint32_t x;
    memcpy(&x, &f, sizeof x);
    uint16_t sign = (uint16_t)((x >> 16) & 0x8000u);
    uint32_t ax = x & 0x7fffffffu;
    if (ax > 0x7f800000u)
        return (uint16_t)(sign | 0x7e00u | ((ax >> 13) & 0x3ffu));
    if (ax >= 0x477ff000u)
        return (uint16_t)(sign | 0x7c00u);
    if (ax < 0x38800000u) {
        if (ax <= 0x33000000u)
            return sign;
        uint32_t e = ax >> 23;                      /* 102 .. 112 */
        uint32_t mant = (ax & 0x7fffffu) | 0x800000u;
        uint32_t shift = 126u - e;                  /* 14 .. 24 */
        uint32_t h = mant >> shift;
        uint32_t rem = mant & ((1u << shift) - 1u);
        uint32_t halfway = 1u << (shift - 1u);
        if (rem > halfway || (rem == halfway && (h & 1u)))
            h++;
        return (uint16_t)(sign | h);
    }
    uint32_t h = (ax >> 13) - (112u << 10);
    uint32_t rem = ax & 0x1fffu;
    if (rem > 0x1000u || (rem == 0x1000u && (h & 1u)))
        h++;
    return (uint16_t)(sign | h);
}

static exr_compression_t to_exr_compression(insitu__compression c)
{
    switch (c) {
    case INSITU__COMPRESS_NONE: return EXR_COMPRESSION_NONE;
    case INSITU__COMPRESS_RLE: return EXR_COMPRESSION_RLE;
    case INSITU__COMPRESS_ZIPS: return EXR_COMPRESSION_ZIPS;
    case INSITU__COMPRESS_ZIP: return EXR_COMPRESSION_ZIP;
    case INSITU__COMPRESS_PIZ: return EXR_COMPRESSION_PIZ;
    case INSITU__COMPRESS_PXR24: return EXR_COMPRESSION_PXR24;
    case INSITU__COMPRESS_B44: return EXR_COMPRESSION_B44;
    case INSITU__COMPRESS_B44A: return EXR_COMPRESSION_B44A;
    case INSITU__COMPRESS_DWAA: return EXR_COMPRESSION_DWAA;
    case INSITU__COMPRESS_DWAB: return EXR_COMPRESSION_DWAB;
    }
    return EXR_COMPRESSION_LAST_TYPE;
}

/* An OpenEXR failure as an insitu result and message; an OS error seen by write_cb wins,
 * because "No space left on device" says more than EXR_ERR_WRITE_IO. */
static insitu_result exr_failure(insitu__msg *m, const exr_io *io, exr_result_t rv,
                                 const char *what, const char *path)
{
    if (io->os_errno)
        return insitu__fail(m, INSITU_ERR_IO, "cannot write '%s': %s", path,
                            strerror(io->os_errno));
    insitu_result r = rv == EXR_ERR_OUT_OF_MEMORY ? INSITU_ERR_OUT_OF_MEMORY : INSITU_ERR_EXR;
    if (io->last_msg[0])
        return insitu__fail(m, r, "OpenEXR: %s '%s': %s: %s", what, path,
                            exr_get_error_code_as_string(rv), io->last_msg);
    return insitu__fail(m, r, "OpenEXR: %s '%s': %s: %s", what, path,
                        exr_get_error_code_as_string(rv), exr_get_default_error_message(rv));
}

static insitu_result check_image(const char *path, const insitu__exr_image *img, insitu__msg *m,
                                 size_t *pixels)
{
    if (!path || !path[0])
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "EXR write: empty or NULL path");
    if (!img)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "EXR write '%s': NULL image", path);
    if (img->width <= 0 || img->height <= 0)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "EXR write '%s': image size %dx%d is not positive", path,
                            img->width, img->height);
    if (!insitu__mul_size((size_t)img->width, (size_t)img->height, pixels) ||
        *pixels > SIZE_MAX / sizeof(float))
        return insitu__fail(m, INSITU_ERR_OVERFLOW, "EXR write '%s': image %dx%d is too large",
                            path, img->width, img->height);
    if (img->channel_count <= 0 || img->channel_count > INSITU__EXR_MAX_CHANNELS)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "EXR write '%s': %d channels (want 1 to %d)", path,
                            img->channel_count, INSITU__EXR_MAX_CHANNELS);
    if (to_exr_compression(img->compression) == EXR_COMPRESSION_LAST_TYPE)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "EXR write '%s': bad compression %d",
                            path, (int)img->compression);
    for (int i = 0; i < img->channel_count; ++i) {
        const insitu__exr_channel *c = &img->channels[i];
        if (!c->name || !c->name[0] || strlen(c->name) > 255)
            return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                "EXR write '%s': channel %d has an empty or over-long name",
                                path, i);
        if (!c->data)
            return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                "EXR write '%s': channel '%s' has no data", path, c->name);
        if (c->stride > INSITU__EXR_MAX_STRIDE)
            return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                "EXR write '%s': channel '%s' has stride %zu (at most %d)", path,
                                c->name, c->stride, INSITU__EXR_MAX_STRIDE);
        for (int j = 0; j < i; ++j)
            if (strcmp(img->channels[j].name, c->name) == 0)
                return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                    "EXR write '%s': channel '%s' appears twice", path, c->name);
    }
    return INSITU_OK;
}

/* A write past RLIMIT_FSIZE fails with EFBIG and also raises SIGXFSZ at the writing thread,
 * whose default action ends the process. The process's disposition is the simulation's, not
 * ours to change, so the signal is blocked on this thread for the length of the writes and,
 * when a write of ours got EFBIG, the SIGXFSZ it raised is taken off the pending set
 * (sigtimedwait, zero timeout) before the old mask comes back. A SIGXFSZ that was pending
 * before is left alone. */
typedef struct xfsz_guard {
    sigset_t old;
    bool active;
    bool was_pending;
} xfsz_guard;

static void xfsz_block(xfsz_guard *g)
{
    sigset_t s, pend;
    sigemptyset(&s);
    sigaddset(&s, SIGXFSZ);
    g->active = pthread_sigmask(SIG_BLOCK, &s, &g->old) == 0;
    g->was_pending = sigpending(&pend) == 0 && sigismember(&pend, SIGXFSZ) == 1;
}

static void xfsz_restore(xfsz_guard *g, int os_errno)
{
    if (!g->active)
        return;
    sigset_t s, pend;
    sigemptyset(&s);
    sigaddset(&s, SIGXFSZ);
    if (os_errno == EFBIG && !g->was_pending && !sigismember(&g->old, SIGXFSZ)) {
        const struct timespec zero = {0, 0};
        while (sigpending(&pend) == 0 && sigismember(&pend, SIGXFSZ) == 1) {
            if (sigtimedwait(&s, NULL, &zero) < 0 && errno != EINTR)
                break;
        }
    }
    pthread_sigmask(SIG_SETMASK, &g->old, NULL);
}

/* Whether name is a frame name the [output] pattern makes: {step} as an optional '-' and
 * digits, {camera} as one of the cameras' names. */
static bool frame_name_matches(const char *pat, const char *name, const char *const *cameras, int ncam)
{
    while (*pat) {
        if (!strncmp(pat, "{step}", 6)) {
            const char *s = name;
            if (*s == '-')
                s++;
            if (*s < '0' || *s > '9')
                return false;
            /* digits are greedy but the pattern may go on with digits: try each split */
            for (const char *e = s; *e >= '0' && *e <= '9'; ++e)
                if (frame_name_matches(pat + 6, e + 1, cameras, ncam))
                    return true;
            return false;
        }
        if (!strncmp(pat, "{camera}", 8)) {
            for (int i = 0; i < ncam; ++i) {
                size_t l = strlen(cameras[i]);
                if (!strncmp(name, cameras[i], l) && frame_name_matches(pat + 8, name + l, cameras, ncam))
                    return true;
            }
            return false;
        }
        if (*pat != *name)
            return false;
        pat++;
        name++;
    }
    return *name == '\0';
}

/* Digits only, at least one, into *v (false on overflow). */
static bool all_digits(const char *s, size_t n, unsigned long long *v)
{
    if (n == 0 || n > 19)
        return false;
    unsigned long long x = 0;
    for (size_t i = 0; i < n; ++i) {
        if (s[i] < '0' || s[i] > '9')
            return false;
        x = x * 10 + (unsigned long long)(s[i] - '0');
    }
    *v = x;
    return true;
}

void insitu__exr_remove_stale(const char *dir, const char *pattern, const char *const *cameras, int ncam,
                              double min_age_s, insitu__stale_report *rep)
{
    memset(rep, 0, sizeof *rep);
    int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd < 0)
        return;
    DIR *dp = fdopendir(dfd);
    if (!dp) {
        close(dfd);
        return;
    }
    time_t now = time(NULL);
    struct dirent *e;
    while ((e = readdir(dp))) {
        const char *name = e->d_name;
        /* <frame>.tmp.<pid>.<n>, as create_temp names them */
        const char *dot2 = strrchr(name, '.');
        if (!dot2 || dot2 == name)
            continue;
        const char *dot1 = dot2 - 1;
        while (dot1 > name && *dot1 != '.')
            dot1--;
        unsigned long long pid, n;
        if (*dot1 != '.' || !all_digits(dot1 + 1, (size_t)(dot2 - dot1 - 1), &pid) ||
            !all_digits(dot2 + 1, strlen(dot2 + 1), &n) || pid == 0 || pid > (unsigned long long)INT_MAX)
            continue;
        size_t frame_len = (size_t)(dot1 - name);
        if (frame_len < 5 || strncmp(dot1 - 4, ".tmp", 4) != 0)
            continue;
        frame_len -= 4;
        char frame[512];
        if (frame_len == 0 || frame_len >= sizeof frame)
            continue;
        memcpy(frame, name, frame_len);
        frame[frame_len] = '\0';
        if (!frame_name_matches(pattern, frame, cameras, ncam))
            continue;
        struct stat st;
        if (fstatat(dfd, name, &st, AT_SYMLINK_NOFOLLOW) != 0 || !S_ISREG(st.st_mode) || st.st_uid != geteuid())
            continue;
        /* a live process's (ours included), or one that kill cannot judge (EPERM: alive) */
        if ((pid_t)pid == getpid() || kill((pid_t)pid, 0) == 0 || errno != ESRCH)
            continue;
        /* The pid is dead here, but a writer on another machine sharing the folder has pids of
         * its own: a file that changed recently is left for a later create. */
        if (difftime(now, st.st_mtime) < min_age_s) {
            rep->kept_recent++;
            continue;
        }
        if (unlinkat(dfd, name, 0) == 0) {
            if (rep->removed == 0)
                snprintf(rep->first, sizeof rep->first, "%s", name);
            rep->removed++;
            rep->bytes += (uint64_t)st.st_size;
        }
    }
    closedir(dp);
}

/* Creates path + ".tmp.<pid>.<n>" with O_EXCL, so the file is ours and unique between the
 * threads and processes that write into the same folder. It inherits the umask like any
 * file the simulation creates. */
static insitu_result create_temp(const char *path, char **tmp_out, int *fd_out, insitu__msg *m)
{
    static atomic_uint counter;
    size_t len = strlen(path) + 64;
    char *tmp = malloc(len);
    if (!tmp)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory writing '%s'", path);
    for (int attempt = 0; attempt < 100; ++attempt) {
        unsigned n = atomic_fetch_add(&counter, 1u);
        snprintf(tmp, len, "%s.tmp.%ld.%u", path, (long)getpid(), n);
        int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd >= 0) {
            *tmp_out = tmp;
            *fd_out = fd;
            return INSITU_OK;
        }
        if (errno == EINTR || errno == EEXIST)
            continue;
        int e = errno;
        free(tmp);
        return insitu__fail(m, INSITU_ERR_IO, "cannot create a temporary file next to '%s': %s",
                            path, strerror(e));
    }
    free(tmp);
    return insitu__fail(m, INSITU_ERR_IO, "cannot create a temporary file next to '%s': %s",
                        path, strerror(EEXIST));
}

#define EXR_TRY(call, what)                                                                \
    do {                                                                                   \
        exr_result_t rv_ = (call);                                                         \
        if (rv_ != EXR_ERR_SUCCESS) {                                                      \
            res = exr_failure(m, iop, rv_, what, path);                                    \
            goto done;                                                                     \
        }                                                                                  \
    } while (0)

static insitu_result set_header(exr_context_t ctx, const insitu__exr_image *img, exr_io *iop,
                                const char *path, insitu__msg *m)
{
    insitu_result res = INSITU_OK;
    int part = 0;
    bool long_names = false;
    for (int i = 0; i < img->channel_count; ++i)
        if (strlen(img->channels[i].name) > 31)
            long_names = true;
    if (long_names)
        EXR_TRY(exr_set_longname_support(ctx, 1), "cannot enable long names for");
    EXR_TRY(exr_add_part(ctx, NULL, EXR_STORAGE_SCANLINE, &part), "cannot add a part to");
    EXR_TRY(exr_initialize_required_attr_simple(ctx, part, img->width, img->height,
                                                to_exr_compression(img->compression)),
            "cannot set the header of");
    /* exr_add_channel keeps the list sorted by name, as the file format requires. */
    for (int i = 0; i < img->channel_count; ++i) {
        const insitu__exr_channel *c = &img->channels[i];
        exr_pixel_type_t t = (img->half && !c->force_float) ? EXR_PIXEL_HALF : EXR_PIXEL_FLOAT;
        EXR_TRY(exr_add_channel(ctx, part, c->name, t, EXR_PERCEPTUALLY_LOGARITHMIC, 1, 1),
                "cannot add a channel to");
    }
    int32_t step32 = img->step > INT32_MAX ? INT32_MAX
                   : img->step < INT32_MIN ? INT32_MIN : (int32_t)img->step;
    EXR_TRY(exr_attr_set_int(ctx, part, "insitu.step", step32), "cannot set insitu.step of");
    if ((int64_t)step32 != img->step) {
        char s[32];
        snprintf(s, sizeof s, "%" PRId64, img->step);
        EXR_TRY(exr_attr_set_string(ctx, part, "insitu.stepString", s),
                "cannot set insitu.stepString of");
    }
    EXR_TRY(exr_attr_set_double(ctx, part, "insitu.time", img->time), "cannot set insitu.time of");
    if (img->has_matrices) {
        exr_attr_m44f_t w2c, w2n;
        memcpy(w2c.m, img->world_to_camera, sizeof w2c.m);
        memcpy(w2n.m, img->world_to_ndc, sizeof w2n.m);
        EXR_TRY(exr_attr_set_m44f(ctx, part, "worldToCamera", &w2c),
                "cannot set worldToCamera of");
        EXR_TRY(exr_attr_set_m44f(ctx, part, "worldToNDC", &w2n), "cannot set worldToNDC of");
    }
    if (img->params_text) {
        if (strlen(img->params_text) > (size_t)INT32_MAX / 2) {
            res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                               "EXR write '%s': params text too long for a header", path);
            goto done;
        }
        EXR_TRY(exr_attr_set_string(ctx, part, "insitu.params", img->params_text),
                "cannot set insitu.params of");
    }
    if (img->camera_name)
        EXR_TRY(exr_attr_set_string(ctx, part, "insitu.camera", img->camera_name),
                "cannot set insitu.camera of");
    EXR_TRY(exr_attr_set_string(ctx, part, "software", "insitu"), "cannot set software of");
done:
    return res;
}

/* Readers take a chunk whose packed size equals its unpacked size as stored raw. OpenEXRCore
 * 3.1's zip (and possibly other) compressors keep their output when it is exactly that size,
 * and the chunk then decodes as garbage (upstream issue #2306). So whenever a compressor's
 * output is not smaller than its input, store the input instead, as the format intends. */
typedef struct compress_guard {
    exr_result_t (*inner)(exr_encode_pipeline_t *);
} compress_guard;

static exr_result_t guarded_compress(exr_encode_pipeline_t *enc)
{
    const compress_guard *g = enc->encoding_user_data;
    exr_result_t rv = g->inner(enc);
    if (rv != EXR_ERR_SUCCESS || enc->compressed_buffer == enc->packed_buffer ||
        enc->compressed_bytes < enc->packed_bytes)
        return rv;
    if (!enc->compressed_buffer || !enc->packed_buffer ||
        enc->compressed_alloc_size < enc->packed_bytes)
        return EXR_ERR_CORRUPT_CHUNK;
    memcpy(enc->compressed_buffer, enc->packed_buffer, enc->packed_bytes);
    enc->compressed_bytes = enc->packed_bytes;
    return EXR_ERR_SUCCESS;
}

static void guard_compressor(exr_encode_pipeline_t *enc, compress_guard *g)
{
    if (!enc->compress_fn || enc->compress_fn == guarded_compress)
        return;
    g->inner = enc->compress_fn;
    enc->encoding_user_data = g;
    enc->compress_fn = guarded_compress;
}

static insitu_result write_pixels(exr_context_t ctx, const insitu__exr_image *img,
                                  exr_io *iop, const char *path, insitu__msg *m)
{
    insitu_result res = INSITU_OK;
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    bool enc_live = false;
    uint16_t *scratch = NULL;
    const int part = 0;
    const size_t w = (size_t)img->width;
    int32_t lines = 0, chunks = 0;
    int src[INSITU__EXR_MAX_CHANNELS];
    compress_guard guard = {NULL};

    EXR_TRY(exr_get_scanlines_per_chunk(ctx, part, &lines), "cannot query chunks of");
    EXR_TRY(exr_get_chunk_count(ctx, part, &chunks), "cannot query chunks of");
    if (lines <= 0 || chunks <= 0) {
        res = insitu__fail(m, INSITU_ERR_INTERNAL, "OpenEXR: '%s': %d chunks of %d lines", path,
                           (int)chunks, (int)lines);
        goto done;
    }
    /* Half channels are converted a chunk at a time into scratch, one slab per channel. */
    size_t slab, scratch_bytes;
    if (!insitu__mul_size(w, (size_t)lines, &slab) ||
        !insitu__mul_size(slab, (size_t)img->channel_count * sizeof(uint16_t), &scratch_bytes)) {
        res = insitu__fail(m, INSITU_ERR_OVERFLOW, "EXR write '%s': image too wide", path);
        goto done;
    }
    if (img->half) {
        scratch = malloc(scratch_bytes);
        if (!scratch) {
            res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory writing '%s'", path);
            goto done;
        }
    }
    for (int32_t k = 0; k < chunks; ++k) {
        exr_chunk_info_t ci;
        int y = k * lines;
        EXR_TRY(exr_write_scanline_chunk_info(ctx, part, y, &ci), "cannot start a chunk of");
        if (!enc_live) {
            EXR_TRY(exr_encoding_initialize(ctx, part, &ci, &enc), "cannot encode");
            enc_live = true;
            if (enc.channel_count != img->channel_count) {
                res = insitu__fail(m, INSITU_ERR_INTERNAL, "OpenEXR: '%s': %d channels, want %d",
                                   path, (int)enc.channel_count, img->channel_count);
                goto done;
            }
            for (int c = 0; c < enc.channel_count; ++c) {
                src[c] = -1;
                for (int i = 0; i < img->channel_count; ++i)
                    if (strcmp(enc.channels[c].channel_name, img->channels[i].name) == 0)
                        src[c] = i;
                if (src[c] < 0) {
                    res = insitu__fail(m, INSITU_ERR_INTERNAL,
                                       "OpenEXR: '%s': unexpected channel '%s'", path,
                                       enc.channels[c].channel_name);
                    goto done;
                }
            }
        } else {
            EXR_TRY(exr_encoding_update(ctx, part, &ci, &enc), "cannot encode");
        }
        size_t row0 = (size_t)(ci.start_y);
        size_t n = (size_t)ci.height * w;
        for (int c = 0; c < enc.channel_count; ++c) {
            exr_coding_channel_info_t *ch = &enc.channels[c];
            size_t st = img->channels[src[c]].stride ? img->channels[src[c]].stride : 1;
            const float *data = img->channels[src[c]].data + row0 * w * st;
            if (ch->data_type == EXR_PIXEL_HALF) {
                uint16_t *h = scratch + (size_t)c * slab;
                for (size_t i = 0; i < n; ++i)
                    h[i] = float_to_half(data[i * st]);
                ch->user_bytes_per_element = 2;
                ch->user_data_type = EXR_PIXEL_HALF;
                ch->user_pixel_stride = 2;
                ch->user_line_stride = (int32_t)(2 * w);
                ch->encode_from_ptr = (const uint8_t *)h;
            } else {
                ch->user_bytes_per_element = 4;
                ch->user_data_type = EXR_PIXEL_FLOAT;
                ch->user_pixel_stride = (int32_t)(4 * st);
                ch->user_line_stride = (int32_t)(4 * w * st);
                ch->encode_from_ptr = (const uint8_t *)data;
            }
        }
        EXR_TRY(exr_encoding_choose_default_routines(ctx, part, &enc), "cannot encode");
        guard_compressor(&enc, &guard);
        EXR_TRY(exr_encoding_run(ctx, part, &enc), "cannot write a chunk of");
        if (iop->os_errno)
            break;
    }
done:
    if (enc_live) {
        exr_result_t rv = exr_encoding_destroy(ctx, &enc);
        if (rv != EXR_ERR_SUCCESS && res == INSITU_OK)
            res = exr_failure(m, iop, rv, "cannot finish encoding", path);
    }
    free(scratch);
    return res;
}

static insitu_result encode_started(exr_context_t ctx, const char *path, const insitu__exr_image *img,
                                    exr_io *io, insitu__msg *m)
{
    insitu_result res = set_header(ctx, img, io, path, m);
    exr_result_t rv;
    if (res != INSITU_OK)
        goto fail;
    rv = exr_write_header(ctx);
    if (rv != EXR_ERR_SUCCESS || io->os_errno) {
        res = exr_failure(m, io, rv != EXR_ERR_SUCCESS ? rv : EXR_ERR_WRITE_IO,
                          "cannot write the header of", path);
        goto fail;
    }
    res = write_pixels(ctx, img, io, path, m);
    if (res != INSITU_OK)
        goto fail;
    if (io->os_errno) {
        res = exr_failure(m, io, EXR_ERR_WRITE_IO, "cannot write", path);
        goto fail;
    }
    /* exr_finish writes the chunk offset table. */
    rv = exr_finish(&ctx);
    if (rv != EXR_ERR_SUCCESS || io->os_errno)
        return exr_failure(m, io, rv != EXR_ERR_SUCCESS ? rv : EXR_ERR_WRITE_IO,
                           "cannot finish", path);
    return INSITU_OK;
fail:
    exr_finish(&ctx);
    return res;
}

/* Header, pixels and offset table of img through io (io->fd < 0: bytes are discarded).
 * `name` is what OpenEXR calls the stream, `path` what messages call it. */
static insitu_result encode(const char *name, const char *path, const insitu__exr_image *img,
                            exr_io *io, insitu__msg *m)
{
    exr_context_t ctx = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = on_exr_error;
    init.user_data = io;
    init.write_fn = write_cb;
    exr_io *outer = thread_io;
    thread_io = io;
    insitu_result res;
    exr_result_t rv = exr_start_write(&ctx, name, EXR_WRITE_FILE_DIRECTLY, &init);
    if (rv != EXR_ERR_SUCCESS)
        res = exr_failure(m, io, rv, "cannot start writing", path);
    else
        res = encode_started(ctx, path, img, io, m);
    thread_io = outer;
    return res;
}

static _Atomic int rename_delay_ms;

void insitu__exr_set_rename_delay_ms(int ms)
{
    rename_delay_ms = ms;
}

insitu_result insitu__exr_write(const char *path, const insitu__exr_image *img, insitu__msg *m)
{
    size_t pixels = 0;
    insitu_result res = check_image(path, img, m, &pixels);
    if (res != INSITU_OK)
        return res;
    if (img->width > INT32_MAX / (4 * INSITU__EXR_MAX_STRIDE))
        return insitu__fail(m, INSITU_ERR_OVERFLOW, "EXR write '%s': image too wide", path);

    char *tmp = NULL;
    exr_io io = {.fd = -1};
    res = create_temp(path, &tmp, &io.fd, m);
    if (res != INSITU_OK)
        return res;
    xfsz_guard guard;
    xfsz_block(&guard);
    res = encode(tmp, path, img, &io, m);
    xfsz_restore(&guard, io.os_errno);
    if (res != INSITU_OK)
        goto fail;
    /* Durable before it becomes visible: a crash after rename must not leave a short frame. */
    if (fsync(io.fd) != 0) {
        res = insitu__fail(m, INSITU_ERR_IO, "cannot write '%s': %s", path, strerror(errno));
        goto fail;
    }
    int fd = io.fd;
    io.fd = -1;
    if (close(fd) != 0) {
        res = insitu__fail(m, INSITU_ERR_IO, "cannot write '%s': %s", path, strerror(errno));
        goto fail;
    }
    for (int d = rename_delay_ms; d > 0; d -= 10) {
        struct timespec ts = {0, 10000000L};
        nanosleep(&ts, NULL);
    }
    if (rename(tmp, path) != 0) {
        res = insitu__fail(m, INSITU_ERR_IO, "cannot rename '%s' to '%s': %s", tmp, path,
                           strerror(errno));
        goto fail;
    }
    free(tmp);
    return INSITU_OK;

fail:
    if (io.fd >= 0)
        close(io.fd);
    unlink(tmp);
    free(tmp);
    return res;
}

/* The answer depends only on the OpenEXR library loaded, so it is found once per process and
 * compression (a PIZ probe alone costs tens of milliseconds of table set-up). 0: not known
 * yet, 1: yes, 2: no; threads that race compute the same answer. */
static atomic_int compression_known[INSITU__COMPRESS_DWAB + 1];

static bool probe_compression(insitu__compression c);

bool insitu__exr_compression_supported(insitu__compression c)
{
    if (to_exr_compression(c) == EXR_COMPRESSION_LAST_TYPE || (int)c < 0 || c > INSITU__COMPRESS_DWAB)
        return false;
    int known = atomic_load(&compression_known[c]);
    if (!known) {
        known = probe_compression(c) ? 1 : 2;
        atomic_store(&compression_known[c], known);
    }
    return known == 1;
}

static bool probe_compression(insitu__compression c)
{
    float px[64];
    for (int i = 0; i < 64; ++i)
        px[i] = (float)i / 64.0f;
    insitu__exr_image img;
    memset(&img, 0, sizeof img);
    img.width = 8;
    img.height = 8;
    img.channel_count = 2;
    img.channels[0].name = "R";
    img.channels[0].data = px;
    img.channels[1].name = "Z";
    img.channels[1].data = px;
    img.channels[1].force_float = true;
    img.half = true;
    img.compression = c;
    exr_io io = {.fd = -1};
    insitu__msg m;
    return encode("probe", "probe", &img, &io, &m) == INSITU_OK;
}
