/* points/point_words.c -- REBUILT POINTS: the point words of a whole set.
 *
 * A rebuild's point words (INSITU__POINT_BYTES a particle, insitu__point_words) were written
 * into a buffer of their own and then copied into GL's: at 1,000,000 particles 24 MB of fresh
 * pages and a copy each step (docs/renderer_notes.md). They are now written into the mapped
 * buffers (gl/particle_upload.c: nothing to keep) in pieces of POINT_PIECE particles on the
 * tree's threads; the same words either way. A buffer that cannot be made or mapped falls
 * back to the copy (these words into memory of the renderer's own, then an upload). */
#include "points/points.h"
#include "parallel.h"

#define POINT_PIECE 65536

typedef struct points_pass {
    const insitu__points *p;
    const insitu__particle_set *ps;
    float *pts;
    uint32_t *cols;
} points_pass;

static void points_piece(void *ctx, size_t k)
{
    points_pass *pp = ctx;
    size_t n = pp->ps->count, i1 = (k + 1) * POINT_PIECE < n ? (k + 1) * POINT_PIECE : n;
    for (size_t i = k * POINT_PIECE; i < i1; ++i)
        insitu__point_words(pp->p, pp->ps, i, pp->pts + INSITU_POINT_WORDS * i, pp->cols + INSITU_COLOR_WORDS * i);
}

void insitu__points_fill_words(const insitu__points *p, const insitu__particle_set *ps, float *pts,
                               uint32_t *cols, int threads)
{
    points_pass pp = {p, ps, pts, cols};
    size_t pieces = (ps->count + POINT_PIECE - 1) / POINT_PIECE;
    if (threads < 2 || pieces < 2)
        for (size_t k = 0; k < pieces; ++k)
            points_piece(&pp, k);
    else
        insitu__run_pieces(threads, pieces, points_piece, &pp);
}
