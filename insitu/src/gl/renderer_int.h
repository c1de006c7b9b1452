/* gl/renderer_int.h -- the renderer's state, shared by the files of gl/ that make it up:
 * raycast.c (programs, grid, draw), particle_upload.c (the particle buffers: uploads of a
 * points/ plan), testing_gl.c (test and bench hooks). Never installed.
 *
 * Scene space: world coordinates shifted and scaled in double on the CPU so that the shader
 * works on numbers near [0,1] in float. With particles it is the octree's root cube
 * (p_scene = (p - root_min) / root_size), so a particle at 1e9 with radius 1e-3 keeps its
 * precision; without particles it is the grid's box. */
#ifndef INSITU_GL_RENDERER_INT_H
#define INSITU_GL_RENDERER_INT_H

#include "gl/renderer.h"
#include "gl/splat.h"
#include "gl/gpu_layout.h"
#include "points/points.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#define INSITU__TF_SIZE 4096
#define INSITU__MAX_PROGRAMS 32

enum { /* program feature bits */
    INSITU__F_GRID = 1u << 0, INSITU__F_GRID_INVALID = 1u << 1, INSITU__F_EXACT = 1u << 2,
    INSITU__F_PARTICLES = 1u << 3, INSITU__F_SORT = 1u << 4, INSITU__F_LAYERS = 1u << 5,
    INSITU__F_DEPTH = 1u << 6, INSITU__F_SPLATS = 1u << 7,
    INSITU__F_MODE_SHIFT = 8 /* two bits of point mode */
};

typedef struct insitu__program {
    unsigned key;
    GLuint id;
} insitu__program;

struct insitu__renderer {
    GLuint vao;
    insitu__program programs[INSITU__MAX_PROGRAMS];
    int program_count;
    /* grid */
    bool has_grid;
    GLuint grid_tex, tf_tex;
    int64_t gdims[3];
    bool grid_invalid;         /* texture is RG: (t * valid, valid) */
    /* R16F instead of R32F (grids without invalid values): half the texture, and faster on
     * llvmpipe, whose trilinear fetches wait on memory (docs/renderer_notes.md; t keeps 11
     * bits, the LUT itself has 4096 entries). Chosen per draw (not with exact_filter);
     * set_grid uploads in the last draw's choice. */
    bool grid_half, grid_want_half;
    double glo[3], ghi[3];     /* world box of the cells */
    double gorigin[3], gspacing[3];
    float *scratch;
    size_t scratch_len;
    size_t grid_bytes;
    /* particles: the CPU side (slots, tree, cost model) in points/, the buffers here */
    insitu__points pts;
    bool has_particles;
    GLuint ssbo[4];            /* INSITU_BUF_NODES .. INSITU_BUF_COLORS */
    size_t ssbo_bytes[4];      /* capacity of each buffer */
    /* Buffer textures over the same four buffers (or the far-field splats' near octree),
     * what the raycast reads them through: on llvmpipe a texel fetch is one gather and an
     * SSBO load a per-lane loop (faster; docs/renderer_notes.md). */
    GLuint tbo[4];
    double kappa;
    /* What the point buffers hold, in slot order: &pts.slots or &pts.merged (NULL: none). */
    const insitu__particle_set *uploaded;
    bool copy_points;          /* tests: a rebuild's point words through memory of our own */
    /* ray state images (see raycast_frag.glsl), an attachment-less framebuffer, counters */
    GLuint fbo, targets[4], counters;
    int fb_w, fb_h;
    unsigned fb_layers;
    int budget;                /* loop iterations per shader invocation and pass */
    bool budget_pinned;        /* tests: set by insitu__renderer_set_budget, kept by set_list_holes */
    bool software;             /* llvmpipe or softpipe: the GPU is the host's cores */
    bool flush_explicit;       /* mapped uploads flush range by range (a GPU's way; see upload_ranges) */
    bool holes;                /* updates edit lists with holes (see set_list_holes) */
    int lists_asked;           /* the settings' update_lists last applied */
    int last_passes;
    long gl_names;             /* live GL objects created here (INSITU__GL_NEW / _GONE) */
    /* far-field splats (splat.c), created on first use */
    insitu__splat *splat;
    uint64_t particle_generation;  /* bumped by every particle upload */
    size_t particle_count;         /* particles in the point buffers */
    size_t last_splats;
    double last_samples;       /* mean march steps per pixel of the last draw */
};

/* raycast.c: how a renderer made from now on flushes its mapped uploads: -1 (the default)
 * range by range on a GPU and not on a software rasteriser, 1 always, 0 never (tests:
 * insitu__renderer_set_explicit_flush). */
extern int insitu__gl_explicit_flush;

/* particle_upload.c: the particle buffers and textures deleted, the tree dropped. */
void insitu__renderer_free_particles(insitu__renderer *r);

#endif /* INSITU_GL_RENDERER_INT_H */
