/* gl/egl_context.c -- a headless EGL display and an OpenGL 4.5 core context with no surface.
 * Device platform first (the GPU on an NVIDIA node, llvmpipe's software device elsewhere),
 * then Mesa's surfaceless platform. Rendering goes to framebuffer objects. */
#define _POSIX_C_SOURCE 200809L
#include "gl/egl_context.h"
#include "host.h"
#include "testing.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct insitu__gl {
    EGLDisplay display;
    EGLContext context;
    char renderer[256];
    const char *platform;
};

static bool has_ext(const char *list, const char *ext)
{
    if (!list)
        return false;
    size_t n = strlen(ext);
    for (const char *s = list; (s = strstr(s, ext)) != NULL; s += n)
        if ((s == list || s[-1] == ' ') && (s[n] == ' ' || s[n] == '\0'))
            return true;
    return false;
}

static const char *egl_error_name(EGLint e)
{
    switch (e) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    default: return "EGL error";
    }
}

/* Initialises `dpy` and creates a 4.5 core context. A failure never calls eglTerminate: an
 * EGLDisplay of a platform and device is one per process, shared with the simulation's own
 * contexts and other insitu contexts, and eglTerminate is not reference counted. */
static bool try_display(EGLDisplay dpy, insitu__gl *gl, char *why, size_t n, EGLint *err)
{
    EGLint major = 0, minor = 0;
    if (dpy == EGL_NO_DISPLAY) {
        *err = eglGetError();
        snprintf(why, n, "no display (%s)", egl_error_name(*err));
        return false;
    }
    if (!eglInitialize(dpy, &major, &minor)) {
        *err = eglGetError();
        snprintf(why, n, "eglInitialize failed (%s)", egl_error_name(*err));
        return false;
    }
    const char *exts = eglQueryString(dpy, EGL_EXTENSIONS);
    if (!has_ext(exts, "EGL_KHR_surfaceless_context") && !has_ext(exts, "EGL_KHR_no_config_context")) {
        snprintf(why, n, "EGL %d.%d without EGL_KHR_surfaceless_context", major, minor);
        return false;
    }
    if (!eglBindAPI(EGL_OPENGL_API)) {
        snprintf(why, n, "eglBindAPI(EGL_OPENGL_API) failed (%s)", egl_error_name(eglGetError()));
        return false;
    }
    EGLConfig config = NULL;
    EGLint nconf = 0;
    const EGLint cattr[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_SURFACE_TYPE, 0, EGL_NONE};
    if (!has_ext(exts, "EGL_KHR_no_config_context")) {
        if (!eglChooseConfig(dpy, cattr, &config, 1, &nconf) || nconf < 1) {
            snprintf(why, n, "no EGL config for desktop OpenGL");
                return false;
        }
    }
    bool refuse = insitu__fault_now() == INSITU__FAULT_CONTEXT_REFUSED;
    const EGLint attr[] = {EGL_CONTEXT_MAJOR_VERSION, refuse ? 9 : 4, EGL_CONTEXT_MINOR_VERSION, refuse ? 9 : 5,
                           EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                           EGL_NONE};
    EGLContext ctx = eglCreateContext(dpy, config ? config : (EGLConfig)0, EGL_NO_CONTEXT, attr);
    if (ctx == EGL_NO_CONTEXT) {
        *err = eglGetError();
        snprintf(why, n, "no OpenGL 4.5 core context (%s)", egl_error_name(*err));
        return false;
    }
    if (!eglMakeCurrent(dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, ctx)) {
        *err = eglGetError();
        snprintf(why, n, "eglMakeCurrent failed (%s)", egl_error_name(*err));
        eglDestroyContext(dpy, ctx);
        return false;
    }
    const char *r = (const char *)glGetString(GL_RENDERER);
    const char *v = (const char *)glGetString(GL_VERSION);
    GLint gmaj = 0, gmin = 0;
    glGetIntegerv(GL_MAJOR_VERSION, &gmaj);
    glGetIntegerv(GL_MINOR_VERSION, &gmin);
    if (gmaj * 10 + gmin < 45) {
        snprintf(why, n, "OpenGL %d.%d < 4.5 (%s)", gmaj, gmin, r ? r : "?");
        eglMakeCurrent(dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
        eglDestroyContext(dpy, ctx);
        return false;
    }
    gl->display = dpy;
    gl->context = ctx;
    snprintf(gl->renderer, sizeof gl->renderer, "%s; OpenGL %s", r ? r : "?", v ? v : "?");
    return true;
}

insitu_result insitu__gl_open(int device, insitu__gl **out, insitu__msg *m)
{
    *out = NULL;
    insitu__gl *gl = calloc(1, sizeof *gl);
    if (!gl)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    if (device < 0) {
        const char *env = getenv("INSITU_EGL_DEVICE");
        device = env && *env ? atoi(env) : 0;
        if (device < 0)
            device = 0;
    }
    char why_dev[256] = "EGL_EXT_platform_device not offered", why_sl[256] = "EGL_MESA_platform_surfaceless not offered";
    const char *cexts = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
    EGLint err_dev = EGL_SUCCESS, err_sl = EGL_SUCCESS;
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_platform_display =
        (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    if (has_ext(cexts, "EGL_EXT_platform_device") && get_platform_display) {
        PFNEGLQUERYDEVICESEXTPROC query_devices =
            (PFNEGLQUERYDEVICESEXTPROC)eglGetProcAddress("eglQueryDevicesEXT");
        EGLDeviceEXT devs[64];
        EGLint ndev = 0;
        if (!query_devices || !query_devices(64, devs, &ndev) || ndev < 1) {
            snprintf(why_dev, sizeof why_dev, "eglQueryDevicesEXT found no device");
        } else if (device >= ndev) {
            snprintf(why_dev, sizeof why_dev, "device %d requested, %d found", device, (int)ndev);
        } else {
            EGLDisplay dpy = get_platform_display(EGL_PLATFORM_DEVICE_EXT, devs[device], NULL);
            if (try_display(dpy, gl, why_dev, sizeof why_dev, &err_dev)) {
                gl->platform = "device";
                *out = gl;
                return INSITU_OK;
            }
        }
    }
    if (has_ext(cexts, "EGL_MESA_platform_surfaceless") && get_platform_display) {
        EGLDisplay dpy = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
        if (try_display(dpy, gl, why_sl, sizeof why_sl, &err_sl)) {
            gl->platform = "surfaceless";
            *out = gl;
            return INSITU_OK;
        }
    }
    free(gl);
    /* A driver that could not start for lack of memory says EGL_BAD_ALLOC, or (Mesa under a
     * small address space or cgroup) EGL_NOT_INITIALIZED: "install Mesa" would send the user
     * the wrong way. */
    bool bad_alloc = err_dev == EGL_BAD_ALLOC || err_sl == EGL_BAD_ALLOC;
    bool not_init = err_dev == EGL_NOT_INITIALIZED || err_sl == EGL_NOT_INITIALIZED;
    insitu__memory_budget b = {0};
    if (bad_alloc || not_init)
        insitu__memory_budget_get(&b);
    if (bad_alloc || (not_init && b.known && b.bytes < ((uint64_t)512 << 20)))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                            "no headless OpenGL 4.5 core context: the driver could not start for lack "
                            "of memory (device platform: %s; surfaceless platform: %s; this process may "
                            "still take %.1f MiB: %s); give the job more memory",
                            why_dev, why_sl, b.known ? (double)b.bytes / 1048576.0 : 0.0,
                            b.known ? b.source : "no limit found");
    bool offered = has_ext(cexts, "EGL_EXT_platform_device") || has_ext(cexts, "EGL_MESA_platform_surfaceless");
    return insitu__fail(m, INSITU_ERR_NO_DISPLAY,
                        "no headless OpenGL 4.5 core context: device platform: %s; surfaceless "
                        "platform: %s%s", why_dev, why_sl,
                        offered ? "" : " (install Mesa's libegl-mesa0 and libgl1-mesa-dri, or a GPU "
                                       "driver with EGL)");
}

insitu_result insitu__gl_make_current(insitu__gl *gl, insitu__msg *m)
{
    if (eglGetCurrentContext() == gl->context)
        return INSITU_OK;
    if (!eglMakeCurrent(gl->display, EGL_NO_SURFACE, EGL_NO_SURFACE, gl->context))
        return insitu__fail(m, INSITU_ERR_GL, "eglMakeCurrent failed (%s)", egl_error_name(eglGetError()));
    return INSITU_OK;
}

void insitu__gl_save(insitu__gl_saved *s)
{
    /* eglGetCurrentContext answers for the bound API: ask under the caller's API first */
    s->api = (unsigned)eglQueryAPI();
    s->display = eglGetCurrentDisplay();
    s->context = eglGetCurrentContext();
    s->draw = eglGetCurrentSurface(EGL_DRAW);
    s->read = eglGetCurrentSurface(EGL_READ);
    s->ours = false;
    if (s->api != EGL_OPENGL_API)
        eglBindAPI(EGL_OPENGL_API);
}

insitu_result insitu__gl_begin(insitu__gl *gl, insitu__gl_saved *s, insitu__msg *m)
{
    insitu__gl_save(s);
    s->ours = eglGetCurrentContext() == gl->context;
    if (s->ours)
        return INSITU_OK;
    if (!eglMakeCurrent(gl->display, EGL_NO_SURFACE, EGL_NO_SURFACE, gl->context)) {
        EGLint e = eglGetError();
        insitu__gl_end(gl, s);
        return insitu__fail(m, INSITU_ERR_GL, "eglMakeCurrent failed (%s)%s", egl_error_name(e),
                            e == EGL_BAD_ACCESS ? ": the context is current on another thread" : "");
    }
    return INSITU_OK;
}

void insitu__gl_end(insitu__gl *gl, const insitu__gl_saved *s)
{
    if (!s->ours) {
        if (s->context != EGL_NO_CONTEXT && s->display != EGL_NO_DISPLAY) {
            /* also after a failed open (gl NULL), which may have released it */
            eglBindAPI((EGLenum)s->api);
            eglMakeCurrent((EGLDisplay)s->display, (EGLSurface)s->draw, (EGLSurface)s->read,
                           (EGLContext)s->context);
        } else if (gl && eglGetCurrentContext() == gl->context) {
            eglMakeCurrent(gl->display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
        }
    }
    if ((unsigned)eglQueryAPI() != s->api)
        eglBindAPI((EGLenum)s->api);
}

void insitu__gl_close(insitu__gl **glp)
{
    if (!glp || !*glp)
        return;
    insitu__gl *gl = *glp;
    EGLenum api = eglQueryAPI();
    if (api != EGL_OPENGL_API)
        eglBindAPI(EGL_OPENGL_API);
    /* Release ours only: whatever else is current on this thread (the simulation's context)
     * stays current. */
    if (eglGetCurrentContext() == gl->context)
        eglMakeCurrent(gl->display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    eglDestroyContext(gl->display, gl->context);
    /* eglTerminate is per display and displays are shared by every context in the process:
     * terminating here would pull the display from under another insitu context. The
     * thread's EGL state is freed only when nothing is current on it any more. */
    if (eglGetCurrentContext() == EGL_NO_CONTEXT && api == EGL_OPENGL_API) {
        eglReleaseThread();
        eglBindAPI(api); /* eglReleaseThread reset it to the default */
    } else if (api != EGL_OPENGL_API) {
        eglBindAPI(api);
    }
    free(gl);
    *glp = NULL;
}

const char *insitu__gl_renderer(const insitu__gl *gl) { return gl->renderer; }
const char *insitu__gl_platform(const insitu__gl *gl) { return gl->platform; }
