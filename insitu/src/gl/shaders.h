/* gl/shaders.h -- embedded shader sources, generated from the .glsl files in shaders/. Never installed. */
#ifndef INSITU_GL_SHADERS_H
#define INSITU_GL_SHADERS_H


/* gl/gpu_layout.h, inserted after each shader's #version line (gl_util.c) */
extern const char insitu__shader_gpu_layout[];
extern const char insitu__shader_raycast_vert[];
extern const char insitu__shader_raycast_frag[];
extern const char insitu__shader_splat_vert[];
extern const char insitu__shader_splat_frag[];

#endif /* INSITU_GL_SHADERS_H */
