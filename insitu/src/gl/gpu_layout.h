/* gl/gpu_layout.h -- every binding number the C side and the shaders share, and the point-word
 * layout. Never installed.
 *
 * Included by the C files of gl/ and points/, and prepended to every shader's source after its
 * #version line (cmake/embed_shaders.cmake embeds this file as insitu__shader_gpu_layout), so
 * both sides read the same numbers. Written in the subset C and GLSL share: comments and plain
 * "#define NAME value" lines, nothing else. */
#ifndef INSITU_GL_GPU_LAYOUT_H
#define INSITU_GL_GPU_LAYOUT_H

/* Texture units (glBindTextureUnit; sampler uniforms in the shaders). */
#define INSITU_TEX_GRID 0           /* sampler3D u_grid: the grid's scaled values */
#define INSITU_TEX_TF 1             /* sampler1D u_tf: the transfer function table */
#define INSITU_TEX_SPLAT_COLOR 2    /* sampler2D u_splat_color: far-field splats, colour */
#define INSITU_TEX_SPLAT_DEPTH 3    /* sampler2D u_splat_depth: far-field splats, depth */
#define INSITU_TEX_NODES 4          /* usamplerBuffer u_tb_nodes, over the node buffer */
#define INSITU_TEX_ENTRIES 5        /* usamplerBuffer u_tb_entries, over the entry buffer */
#define INSITU_TEX_POINTS 6         /* samplerBuffer u_tb_points, over the point buffer */
#define INSITU_TEX_COLORS 7         /* usamplerBuffer u_tb_colors, over the colour buffer */

/* Image units (glBindImageTexture): the raycast's ray state. */
#define INSITU_IMG_STATE0 0         /* C.rgb, T */
#define INSITU_IMG_STATE1 1         /* t (resume), status, depth, 2 * samples + splat done */
#define INSITU_IMG_STATE2 2         /* LAYERS: the grid's share */
#define INSITU_IMG_STATE3 3         /* LAYERS: the points' share */

/* Atomic counter buffer binding: unfinished rays at offset 0, failed rays at offset 4. */
#define INSITU_ATOMIC_COUNTERS 0

/* Shader storage buffer bindings, and the renderer's particle buffers in that order
 * (the raycast reads the first four through the buffer textures above). */
#define INSITU_BUF_NODES 0          /* octree nodes: uvec2 per child slot */
#define INSITU_BUF_ENTRIES 1        /* octree entries: a particle (slot) index each */
#define INSITU_BUF_POINTS 2         /* point words: centre, radius */
#define INSITU_BUF_COLORS 3         /* point words: rgb10, sigma */
#define INSITU_BUF_ORDER 5          /* far-field splats: far particles, far to near */

/* Point words: 24 bytes a particle. INSITU_BUF_POINTS holds INSITU_POINT_WORDS floats (the
 * centre and radius relative to the octree's root cube); INSITU_BUF_COLORS holds
 * INSITU_COLOR_WORDS words: the linear colour as three unorms of INSITU_RGB_BITS bits (r in
 * the lowest) and the float bits of sigma (per scene length). */
#define INSITU_POINT_WORDS 4
#define INSITU_COLOR_WORDS 2
#define INSITU_RGB_BITS 10
#define INSITU_RGB_MASK 1023u

#endif
