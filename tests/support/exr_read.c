/* exr_read.c -- reads an EXR frame written by exr_writer.c back, every channel as float, for
 * tests and tools (replay_check). Moved here from the library, which never reads a frame. */
#define _POSIX_C_SOURCE 200809L
#define _FILE_OFFSET_BITS 64
#include "exr_read.h"

#include <openexr.h>

#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* OpenEXR's last message, so that it is reported instead of printed to stderr. As in
 * exr_writer.c the error handler finds it through a per-thread pointer, not the context's user
 * data (OpenEXRCore calls the handler with the context's mutex held). */
typedef struct exr_io {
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

/* The same conversion as exr_writer.c's (exact; NaN payloads kept), so that read-back values
 * stay bit for bit what they were when the reader lived there. */
static float half_to_float(uint16_t h)
{
    uint32_t sign = (uint32_t)(h & 0x8000u) << 16;
    uint32_t e = (h >> 10) & 0x1fu, mant = h & 0x3ffu, x;
    if (e == 0x1f)
        x = sign | 0x7f800000u | (mant << 13);
    else if (e != 0)
        x = sign | ((e + 112u) << 23) | (mant << 13);
    else if (mant == 0)
        x = sign;
    else {
        e = 113;
        while (!(mant & 0x400u)) {
            mant <<= 1;
            e--;
        }
        x = sign | (e << 23) | ((mant & 0x3ffu) << 13);
    }
    float f;
    memcpy(&f, &x, sizeof f);
    return f;
}

static bool from_exr_compression(exr_compression_t c, insitu__compression *out)
{
    switch (c) {
    case EXR_COMPRESSION_NONE: *out = INSITU__COMPRESS_NONE; return true;
    case EXR_COMPRESSION_RLE: *out = INSITU__COMPRESS_RLE; return true;
    case EXR_COMPRESSION_ZIPS: *out = INSITU__COMPRESS_ZIPS; return true;
    case EXR_COMPRESSION_ZIP: *out = INSITU__COMPRESS_ZIP; return true;
    case EXR_COMPRESSION_PIZ: *out = INSITU__COMPRESS_PIZ; return true;
    case EXR_COMPRESSION_PXR24: *out = INSITU__COMPRESS_PXR24; return true;
    case EXR_COMPRESSION_B44: *out = INSITU__COMPRESS_B44; return true;
    case EXR_COMPRESSION_B44A: *out = INSITU__COMPRESS_B44A; return true;
    case EXR_COMPRESSION_DWAA: *out = INSITU__COMPRESS_DWAA; return true;
    case EXR_COMPRESSION_DWAB: *out = INSITU__COMPRESS_DWAB; return true;
    default: return false;
    }
}

/* An OpenEXR failure as an insitu result and message (reading sees no OS write errors). */
static insitu_result exr_failure(insitu__msg *m, const exr_io *io, exr_result_t rv,
                                 const char *what, const char *path)
{
    insitu_result r = rv == EXR_ERR_OUT_OF_MEMORY ? INSITU_ERR_OUT_OF_MEMORY : INSITU_ERR_EXR;
    if (io->last_msg[0])
        return insitu__fail(m, r, "OpenEXR: %s '%s': %s: %s", what, path,
                            exr_get_error_code_as_string(rv), io->last_msg);
    return insitu__fail(m, r, "OpenEXR: %s '%s': %s: %s", what, path,
                        exr_get_error_code_as_string(rv), exr_get_default_error_message(rv));
}

#define EXR_TRY(call, what)                                                                \
    do {                                                                                   \
        exr_result_t rv_ = (call);                                                         \
        if (rv_ != EXR_ERR_SUCCESS) {                                                      \
            res = exr_failure(m, iop, rv_, what, path);                                    \
            goto done;                                                                     \
        }                                                                                  \
    } while (0)

void insitu__exr_readback_free(insitu__exr_readback *rb)
{
    if (!rb)
        return;
    for (int i = 0; i < INSITU__EXR_MAX_CHANNELS * 2; ++i)
        free(rb->channel_data[i]);
    free(rb->params_text);
    free(rb->camera_name);
    memset(rb, 0, sizeof *rb);
}

const float *insitu__exr_find(const insitu__exr_readback *rb, const char *name)
{
    if (!rb || !name)
        return NULL;
    for (int i = 0; i < rb->channel_count; ++i)
        if (strcmp(rb->channel_names[i], name) == 0)
            return rb->channel_data[i];
    return NULL;
}

static insitu_result read_string(exr_context_t ctx, const char *attr, char **out, exr_io *iop,
                                 const char *path, insitu__msg *m)
{
    int32_t len = 0;
    const char *s = NULL;
    exr_result_t rv = exr_attr_get_string(ctx, 0, attr, &len, &s);
    if (rv == EXR_ERR_NO_ATTR_BY_NAME)
        return INSITU_OK;
    if (rv != EXR_ERR_SUCCESS)
        return exr_failure(m, iop, rv, "cannot read an attribute of", path);
    if (len < 0 || (len > 0 && !s))
        return insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': bad string attribute %s", path,
                            attr);
    *out = malloc((size_t)len + 1);
    if (!*out)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading '%s'", path);
    if (len)
        memcpy(*out, s, (size_t)len);
    (*out)[len] = '\0';
    return INSITU_OK;
}

/* A chunk stored uncompressed although the part is compressed (the compressor could not make
 * it smaller): lines one after another, in each the channels in header order, little-endian.
 * OpenEXRCore 3.1 hands some of these (B44 with only FLOAT channels) to the decompressor, so
 * they are unpacked here, as the C++ library does. */
static insitu_result read_raw_chunk(exr_context_t ctx, const exr_chunk_info_t *ci,
                                    insitu__exr_readback *out, const exr_attr_chlist_t *chl,
                                    int64_t row0, exr_io *iop, const char *path, insitu__msg *m)
{
    const size_t w = (size_t)out->width;
    size_t line_bytes = 0;
    for (int c = 0; c < chl->num_channels; ++c)
        line_bytes += w * (out->channel_is_half[c] ? 2u : 4u);
    if (ci->width != out->width || ci->height <= 0 || row0 < 0 ||
        row0 + ci->height > out->height ||
        ci->packed_size != (uint64_t)line_bytes * (uint64_t)ci->height)
        return insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': chunk at line %d has a bad size",
                            path, (int)ci->start_y);
    unsigned char *buf = malloc((size_t)ci->packed_size);
    if (!buf)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading '%s'", path);
    exr_result_t rv = exr_read_chunk(ctx, 0, ci, buf);
    if (rv != EXR_ERR_SUCCESS) {
        free(buf);
        return exr_failure(m, iop, rv, "cannot read a chunk of", path);
    }
    const unsigned char *p = buf;
    for (int y = 0; y < ci->height; ++y) {
        for (int c = 0; c < chl->num_channels; ++c) {
            float *dst = out->channel_data[c] + ((size_t)row0 + (size_t)y) * w;
            for (size_t x = 0; x < w; ++x) {
                if (out->channel_is_half[c]) {
                    dst[x] = half_to_float((uint16_t)(p[0] | (p[1] << 8)));
                    p += 2;
                } else {
                    uint32_t bits = (uint32_t)p[0] | ((uint32_t)p[1] << 8) |
                                    ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
                    memcpy(&dst[x], &bits, sizeof bits);
                    p += 4;
                }
            }
        }
    }
    free(buf);
    return INSITU_OK;
}

insitu_result insitu__exr_read(const char *path, insitu__exr_readback *out, insitu__msg *m)
{
    if (!out)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "EXR read: NULL output");
    memset(out, 0, sizeof *out);
    if (!path || !path[0])
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "EXR read: empty or NULL path");

    insitu_result res = INSITU_OK;
    exr_io io = {.last_msg = ""};
    exr_io *iop = &io;
    exr_context_t ctx = NULL;
    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    bool dec_live = false;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = on_exr_error;
    init.user_data = &io;
    exr_io *outer = thread_io;
    thread_io = &io;

    exr_result_t rv0 = exr_start_read(&ctx, path, &init);
    if (rv0 != EXR_ERR_SUCCESS) {
        ctx = NULL;
        if (rv0 == EXR_ERR_FILE_ACCESS)
            res = insitu__fail(m, INSITU_ERR_IO, "cannot open '%s': %s", path,
                               io.last_msg[0] ? io.last_msg : "file access error");
        else
            res = exr_failure(m, &io, rv0, "cannot read", path);
        goto done;
    }
    exr_storage_t storage;
    EXR_TRY(exr_get_storage(ctx, 0, &storage), "cannot read");
    if (storage != EXR_STORAGE_SCANLINE) {
        res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s' is not a scanline image", path);
        goto done;
    }
    exr_attr_box2i_t dw;
    EXR_TRY(exr_get_data_window(ctx, 0, &dw), "cannot read the data window of");
    int64_t w64 = (int64_t)dw.max.x - dw.min.x + 1, h64 = (int64_t)dw.max.y - dw.min.y + 1;
    if (w64 <= 0 || h64 <= 0 || w64 > INT32_MAX / 4 || h64 > INT32_MAX) {
        res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': bad data window", path);
        goto done;
    }
    out->width = (int)w64;
    out->height = (int)h64;
    size_t pixels;
    if (!insitu__mul_size((size_t)w64, (size_t)h64, &pixels) || pixels > SIZE_MAX / sizeof(float)) {
        res = insitu__fail(m, INSITU_ERR_OVERFLOW, "'%s': image too large", path);
        goto done;
    }
    exr_compression_t comp;
    EXR_TRY(exr_get_compression(ctx, 0, &comp), "cannot read the compression of");
    if (!from_exr_compression(comp, &out->compression)) {
        res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': unknown compression %d", path,
                           (int)comp);
        goto done;
    }
    const exr_attr_chlist_t *chl = NULL;
    EXR_TRY(exr_get_channels(ctx, 0, &chl), "cannot read the channels of");
    if (!chl || chl->num_channels <= 0 || chl->num_channels > INSITU__EXR_MAX_CHANNELS * 2) {
        res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': %d channels (at most %d read)",
                           path, chl ? chl->num_channels : 0, INSITU__EXR_MAX_CHANNELS * 2);
        goto done;
    }
    for (int c = 0; c < chl->num_channels; ++c) {
        const exr_attr_chlist_entry_t *e = &chl->entries[c];
        if (e->name.length <= 0 || (size_t)e->name.length >= sizeof out->channel_names[c]) {
            res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': channel name too long", path);
            goto done;
        }
        if (e->x_sampling != 1 || e->y_sampling != 1 ||
            (e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT)) {
            res = insitu__fail(m, INSITU_ERR_EXR,
                               "OpenEXR: '%s': channel '%s' is subsampled or not half/float",
                               path, e->name.str);
            goto done;
        }
        memcpy(out->channel_names[c], e->name.str, (size_t)e->name.length);
        out->channel_names[c][e->name.length] = '\0';
        out->channel_is_half[c] = e->pixel_type == EXR_PIXEL_HALF;
        out->channel_data[c] = calloc(pixels, sizeof(float));
        if (!out->channel_data[c]) {
            res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading '%s'", path);
            goto done;
        }
        out->channel_count = c + 1;
    }

    int32_t step32 = 0;
    exr_result_t rv = exr_attr_get_int(ctx, 0, "insitu.step", &step32);
    if (rv != EXR_ERR_SUCCESS && rv != EXR_ERR_NO_ATTR_BY_NAME)
        EXR_TRY(rv, "cannot read insitu.step of");
    out->step = step32;
    char *step_text = NULL;
    res = read_string(ctx, "insitu.stepString", &step_text, &io, path, m);
    if (res != INSITU_OK)
        goto done;
    if (step_text) {
        char *end = NULL;
        errno = 0;
        long long v = strtoll(step_text, &end, 10);
        bool ok = errno == 0 && end != step_text && *end == '\0';
        free(step_text);
        if (!ok) {
            res = insitu__fail(m, INSITU_ERR_EXR, "'%s': bad insitu.stepString", path);
            goto done;
        }
        out->step = (int64_t)v;
    }
    rv = exr_attr_get_double(ctx, 0, "insitu.time", &out->time);
    if (rv != EXR_ERR_SUCCESS && rv != EXR_ERR_NO_ATTR_BY_NAME)
        EXR_TRY(rv, "cannot read insitu.time of");
    exr_attr_m44f_t mat;
    rv = exr_attr_get_m44f(ctx, 0, "worldToCamera", &mat);
    if (rv == EXR_ERR_SUCCESS)
        memcpy(out->world_to_camera, mat.m, sizeof mat.m);
    else if (rv != EXR_ERR_NO_ATTR_BY_NAME)
        EXR_TRY(rv, "cannot read worldToCamera of");
    rv = exr_attr_get_m44f(ctx, 0, "worldToNDC", &mat);
    if (rv == EXR_ERR_SUCCESS)
        memcpy(out->world_to_ndc, mat.m, sizeof mat.m);
    else if (rv != EXR_ERR_NO_ATTR_BY_NAME)
        EXR_TRY(rv, "cannot read worldToNDC of");
    res = read_string(ctx, "insitu.params", &out->params_text, &io, path, m);
    if (res != INSITU_OK)
        goto done;
    res = read_string(ctx, "insitu.camera", &out->camera_name, &io, path, m);
    if (res != INSITU_OK)
        goto done;

    int32_t chunks = 0;
    EXR_TRY(exr_get_chunk_count(ctx, 0, &chunks), "cannot read");
    const size_t w = (size_t)w64;
    for (int32_t k = 0; k < chunks; ++k) {
        exr_chunk_info_t ci;
        int lines = 0;
        EXR_TRY(exr_get_scanlines_per_chunk(ctx, 0, &lines), "cannot read");
        EXR_TRY(exr_read_scanline_chunk_info(ctx, 0, dw.min.y + k * lines, &ci),
                "cannot read a chunk of");
        if (ci.packed_size == ci.unpacked_size && ci.compression != EXR_COMPRESSION_NONE) {
            res = read_raw_chunk(ctx, &ci, out, chl, (int64_t)ci.start_y - dw.min.y, iop, path, m);
            if (res != INSITU_OK)
                goto done;
            continue;
        }
        if (!dec_live) {
            EXR_TRY(exr_decoding_initialize(ctx, 0, &ci, &dec), "cannot decode");
            dec_live = true;
        } else {
            EXR_TRY(exr_decoding_update(ctx, 0, &ci, &dec), "cannot decode");
        }
        if (dec.channel_count != out->channel_count || ci.start_y < dw.min.y ||
            (int64_t)ci.start_y - dw.min.y + ci.height > h64 || ci.width != (int32_t)w64) {
            res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': chunk %d does not fit", path,
                               (int)k);
            goto done;
        }
        size_t row0 = (size_t)((int64_t)ci.start_y - dw.min.y);
        for (int c = 0; c < dec.channel_count; ++c) {
            exr_coding_channel_info_t *ch = &dec.channels[c];
            int idx = -1;
            for (int i = 0; i < out->channel_count; ++i)
                if (strcmp(out->channel_names[i], ch->channel_name) == 0)
                    idx = i;
            if (idx < 0) {
                res = insitu__fail(m, INSITU_ERR_EXR, "OpenEXR: '%s': unexpected channel", path);
                goto done;
            }
            /* The library widens half to float, which is exact. */
            ch->user_bytes_per_element = 4;
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->user_pixel_stride = 4;
            ch->user_line_stride = (int32_t)(4 * w);
            ch->decode_to_ptr = (uint8_t *)(out->channel_data[idx] + row0 * w);
        }
        EXR_TRY(exr_decoding_choose_default_routines(ctx, 0, &dec), "cannot decode");
        EXR_TRY(exr_decoding_run(ctx, 0, &dec), "cannot decode a chunk of");
    }

done:
    if (dec_live) {
        exr_result_t rv = exr_decoding_destroy(ctx, &dec);
        if (rv != EXR_ERR_SUCCESS && res == INSITU_OK)
            res = exr_failure(m, &io, rv, "cannot finish decoding", path);
    }
    if (ctx)
        exr_finish(&ctx);
    thread_io = outer;
    if (res != INSITU_OK)
        insitu__exr_readback_free(out);
    return res;
}
