/* gl/gl_util.c -- the GL plumbing every pass shares: one error check (with the injected
 * out-of-memory fault), one shader compile and program link (with the object count and the
 * failure checks), buffer uploads. */
#include "gl/gl_util.h"
#include "gl/shaders.h"
#include "testing.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <stdio.h>
#include <string.h>

void insitu__gl_clear_errors(void)
{
    while (glGetError() != GL_NO_ERROR)
        ;
}

insitu_result insitu__gl_check(const char *what, insitu__msg *m)
{
    GLenum e = glGetError(), first = e;
    while (e != GL_NO_ERROR)
        e = glGetError();
    if (insitu__fault_now() == INSITU__FAULT_GL_OUT_OF_MEMORY)
        first = GL_OUT_OF_MEMORY; /* as a driver reports an allocation it cannot make */
    if (first == GL_NO_ERROR)
        return INSITU_OK;
    if (first == GL_OUT_OF_MEMORY)
        return insitu__fail(m, INSITU_ERR_GL, "%s: the GPU is out of memory (GL_OUT_OF_MEMORY)", what);
    return insitu__fail(m, INSITU_ERR_GL, "%s: OpenGL error 0x%04x", what, (unsigned)first);
}

insitu_result insitu__gl_check_framebuffer(unsigned fbo, const char *doing, const char *pass, int w, int h,
                                          insitu__msg *m)
{
    GLenum st = glCheckNamedFramebufferStatus(fbo, GL_FRAMEBUFFER);
    insitu_result res = insitu__gl_check(doing, m);
    if (res == INSITU_OK && st != GL_FRAMEBUFFER_COMPLETE)
        res = insitu__fail(m, INSITU_ERR_GL, "%sframebuffer of %dx%d incomplete (0x%04x)", pass, w, h, (unsigned)st);
    return res;
}

insitu_result insitu__gl_compile(long *names, const char *pass, unsigned type, const char *src,
                                 const char *defines, unsigned *out, insitu__msg *m)
{
    /* gpu_layout.h and the defines go after the #version line. */
    const char *nl = strchr(src, '\n');
    size_t vlen = nl ? (size_t)(nl - src) + 1 : 0;
    const char *parts[4] = {src, insitu__shader_gpu_layout, defines, src + vlen};
    GLint lens[4] = {(GLint)vlen, (GLint)strlen(insitu__shader_gpu_layout), (GLint)strlen(defines),
                     (GLint)strlen(src + vlen)};
    GLuint sh = glCreateShader((GLenum)type);
    if (!sh)
        return insitu__gl_check("creating a shader", m) == INSITU_OK
                   ? insitu__fail(m, INSITU_ERR_GL, "glCreateShader failed") : INSITU_ERR_GL;
    INSITU__GL_NEW(names, 1);
    glShaderSource(sh, 4, parts, lens);
    glCompileShader(sh);
    GLint ok = 0;
    glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetShaderInfoLog(sh, sizeof log, NULL, log);
        glDeleteShader(sh);
        INSITU__GL_GONE(names, 1);
        return insitu__fail(m, INSITU_ERR_GL, "%s%s shader does not compile: %s", pass,
                            type == GL_VERTEX_SHADER ? "vertex"
                            : type == GL_COMPUTE_SHADER ? "compute" : "fragment", log);
    }
    *out = sh;
    return INSITU_OK;
}

insitu_result insitu__gl_link(long *names, const char *what, const unsigned *shaders, int n,
                              unsigned *out, insitu__msg *m)
{
    GLuint p = glCreateProgram();
    if (!p) {
        for (int i = 0; i < n; ++i)
            glDeleteShader(shaders[i]);
        INSITU__GL_GONE(names, n);
        char doing[64];
        snprintf(doing, sizeof doing, "creating the %s program", what);
        return insitu__gl_check(doing, m) == INSITU_OK
                   ? insitu__fail(m, INSITU_ERR_GL, "glCreateProgram failed") : INSITU_ERR_GL;
    }
    INSITU__GL_NEW(names, 1);
    for (int i = 0; i < n; ++i)
        glAttachShader(p, shaders[i]);
    glLinkProgram(p);
    /* Detached, the shaders really go (attached, a deleted shader lives as long as the
     * program, with its source and compiled code). */
    for (int i = 0; i < n; ++i) {
        glDetachShader(p, shaders[i]);
        glDeleteShader(shaders[i]);
    }
    INSITU__GL_GONE(names, n);
    GLint ok = 0;
    glGetProgramiv(p, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetProgramInfoLog(p, sizeof log, NULL, log);
        glDeleteProgram(p);
        INSITU__GL_GONE(names, 1);
        return insitu__fail(m, INSITU_ERR_GL, "%s program does not link: %s", what, log);
    }
    *out = p;
    return INSITU_OK;
}

void insitu__gl_delete_buffer(long *names, unsigned *name)
{
    if (*name) {
        glDeleteBuffers(1, name);
        INSITU__GL_GONE(names, 1);
    }
    *name = 0;
}

void insitu__gl_delete_texture(long *names, unsigned *name)
{
    if (*name) {
        glDeleteTextures(1, name);
        INSITU__GL_GONE(names, 1);
    }
    *name = 0;
}

void insitu__gl_delete_program(long *names, unsigned *name)
{
    if (*name) {
        glDeleteProgram(*name);
        INSITU__GL_GONE(names, 1);
    }
    *name = 0;
}

insitu_result insitu__gl_upload(long *names, unsigned *buf, size_t *cap, const void *data,
                                size_t bytes, const char *what, insitu__msg *m)
{
    if (bytes == 0)
        bytes = 4; /* an empty buffer cannot be bound */
    if (!*buf || *cap < bytes) {
        insitu__gl_delete_buffer(names, buf);
        glCreateBuffers(1, buf);
        INSITU__GL_NEW(names, 1);
        glNamedBufferData(*buf, (GLsizeiptr)bytes, NULL, GL_DYNAMIC_DRAW);
        *cap = bytes;
    }
    if (data)
        glNamedBufferSubData(*buf, 0, (GLsizeiptr)bytes, data);
    return insitu__gl_check(what, m);
}

void insitu__gl_uniform3(unsigned program, const char *name, const double v[3])
{
    glProgramUniform3f(program, glGetUniformLocation(program, name), (float)v[0], (float)v[1], (float)v[2]);
}

void insitu__gl_uniform1(unsigned program, const char *name, double v)
{
    glProgramUniform1f(program, glGetUniformLocation(program, name), (float)v);
}
