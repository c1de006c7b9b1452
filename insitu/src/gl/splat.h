/* gl/splat.h -- far-field splats, the paper's hybrid two-pass mode. Never installed. */
#ifndef INSITU_GL_SPLAT_H
#define INSITU_GL_SPLAT_H

#include "camera.h"
#include "scene.h"

struct insitu__points;

typedef struct insitu__splat insitu__splat;
typedef struct insitu__splat_scene {
    size_t count;              /* particles in the point buffers */
    uint64_t generation;       /* changes whenever the point buffers are re-uploaded */
    /* The particles in the point buffers, in their order (what the renderer uploaded), and
     * the points/ frame their words were made in: the classification's centres are these
     * words (insitu__point_words), the very floats the point buffer holds. */
    const insitu__particle_set *set;
    const struct insitu__points *points;
    unsigned points_buffer;    /* GL buffers: vec4 centre, radius (scene); uvec2 rgb10, sigma */
    unsigned colors_buffer;
    unsigned vao;              /* an empty vertex array */
    double eye[3];             /* scene space */
    double scale;              /* world length per scene length */
    double kappa;
    double far_distance;       /* world units; INFINITY: off */
    size_t far_from;           /* particles [far_from, count) are always far (points/outliers.c:
                                * far outside the rest, in no octree); count: none */
    int leaf_threshold, max_depth; /* for the near particles' octree */
    int build_threads;         /* its build's threads (0: auto) */
} insitu__splat_scene;
insitu_result insitu__splat_create(insitu__splat **out, insitu__msg *m);
void insitu__splat_destroy(insitu__splat **s);
/* Live GL objects the splat pass holds (insitu__renderer_gl_objects adds them). */
long insitu__splat_gl_objects(const insitu__splat *s);
/* Classifies the particles for this view (far: centre farther than far_distance from the eye,
 * or at or past far_from, and the eye outside the sphere), sorts the far ones far to near and
 * uploads that order, builds and uploads the octree of the near ones (when some are far; not
 * when the near ones are exactly the renderer's tree's, [0, far_from): that tree stays bound). Kept while the view,
 * distance, tree knobs and particles stay the same. Counts: insitu__splat_far_count /
 * _near_count; insitu__splat_build_ms: time this call spent (0 when it kept the last). */
insitu_result insitu__splat_prepare(insitu__splat *s, const insitu__splat_scene *sc, insitu__msg *m);
double insitu__splat_build_ms(const insitu__splat *s);
size_t insitu__splat_far_count(const insitu__splat *s);
size_t insitu__splat_near_count(const insitu__splat *s);
/* Draws the far particles into the splat colour and depth textures (nothing if none). */
insitu_result insitu__splat_draw(insitu__splat *s, const insitu__splat_scene *sc, const insitu__view *v,
                                 insitu__msg *m);
/* For the raycast: binds the splat textures to the given units and, when there are near
 * particles, sets u_oct_min/size to their octree's box (see insitu__splat_near_buffers). */
void insitu__splat_bind(const insitu__splat *s, unsigned program, int color_unit, int depth_unit);
/* The near particles' octree buffers (nodes, entries) for the raycast to read in place of the
 * full tree's; left as they are when there are no near particles. */
void insitu__splat_near_buffers(const insitu__splat *s, unsigned *nodes, unsigned *entries);

#endif /* INSITU_GL_SPLAT_H */
