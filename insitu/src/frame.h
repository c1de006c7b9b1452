/* frame.h -- one camera's frame: draw, EXR channels, write (frame.c). Never installed. */
#ifndef INSITU_FRAME_H
#define INSITU_FRAME_H

#include "scene.h"
#include "params.h"

/* Host bytes a pixel a frame of config c costs while it is made (frame.c says by whom):
 * gl: drawn by the GL renderer (not quality = reference); software_gl: its render targets
 * are host memory (llvmpipe). */
size_t insitu__frame_host_bytes_per_pixel(const insitu__config *c, bool gl, bool software_gl);

/* Renders camera `ci` of ctx's config for `step` (the GL renderer has the step's scene
 * already; gv is the grid view, NULL without a grid, for the reference renderer) and writes
 * its EXR file; adds the times spent to *render_ms and *write_ms and counts the frame into
 * ctx->stats. On failure the error is recorded on ctx (insitu__set_error). Called by
 * context.c with our GL context current. */
insitu_result insitu__frame_render(insitu_context *ctx, int ci, int64_t step, double time,
                                   const insitu__grid_view *gv, double *render_ms, double *write_ms);

#endif /* INSITU_FRAME_H */
