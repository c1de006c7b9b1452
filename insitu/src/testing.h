/* testing.h -- test and benchmark hooks, fault injection. Never installed. */
#ifndef INSITU_TESTING_H
#define INSITU_TESTING_H

#include "util.h"
#include "octree/octree.h"
#include "gl/renderer.h"

/* Every hook that exists for tests and benchmarks, in one place, so the subsystems' headers
 * show only what the library itself uses. The hooks are compiled in (the tests link the
 * static library), and the library never calls a setter here. */

/* ------------------------------------------------------------------ fault injection (testing.c) */

/* Fault injection, for tests only (tests/gl/test_robust.c, gl_faults): makes one EGL or GL stage
 * fail the way a driver does, so the paths that turn such failures into results and on_error
 * behaviour run on a driver that never fails. Per thread, so one test's fault is never seen
 * by another thread's context; the library itself never sets it. Where it can, the fault is
 * real (an EGL context request the driver refuses, GLSL the compiler or linker rejects);
 * GL_OUT_OF_MEMORY is reported by the upload checks as glGetError would (tests/gl/test_robust.c
 * huge_frame gets a real one from llvmpipe under an address-space limit). */
typedef enum insitu__fault {
    INSITU__FAULT_NONE = 0,
    INSITU__FAULT_CONTEXT_REFUSED = 1, /* eglCreateContext is asked for OpenGL 9.9 */
    INSITU__FAULT_SHADER_COMPILE = 2,  /* the fragment shader gets an #error line */
    INSITU__FAULT_SHADER_LINK = 3,     /* the program gets two fragment shaders with main() */
    INSITU__FAULT_GL_OUT_OF_MEMORY = 4, /* GL checks after allocations see GL_OUT_OF_MEMORY */
    INSITU__FAULT_NAN_PIXEL = 5        /* frame.c: one pixel of a drawn frame becomes NaN (the
                                          safety net before writing must catch it) */
} insitu__fault;
void insitu__set_fault(insitu__fault f);
insitu__fault insitu__fault_now(void);

/* Tests: the memory budget (host.c) is `bytes` on this thread instead of what the cgroup,
 * /proc/meminfo and RLIMIT_AS say; 0 (the default) lets them speak. */
void insitu__set_memory_budget(uint64_t bytes);
uint64_t insitu__memory_budget_override(void);

/* ------------------------------------------------------------------ background writer (testing.c) */

/* [output] write = background: waits until the context's writer holds no frame (false when
 * the context has none). */
bool insitu__context_writer_drain(insitu_context *ctx);
/* The time the context's writer spent encoding and writing, and the frames it wrote; false
 * when it has none. */
bool insitu__context_writer_totals(insitu_context *ctx, double *ms, long *frames);
/* The writer sleeps this long before each frame (writer.c); process-wide. */
void insitu__writer_set_delay_ms(int ms);
/* insitu__exr_write sleeps this long with its temporary file complete, before the rename
 * (exr_writer.c): a process killed then leaves the temporary file; process-wide. */
void insitu__exr_set_rename_delay_ms(int ms);

/* ------------------------------------------------------------------ octree hooks */

/* Defined in octree/testing_octree.c. */

/* One leaf: its depth (root = 0; the root is always internal), its integer cell coordinates
 * at that depth (0 .. 2^depth - 1 per axis, x/y/z) and its particles (ascending indices). */
typedef struct insitu__octree_leaf {
    int depth;
    uint32_t coord[3];
    size_t count;
    const uint32_t *particles;
} insitu__octree_leaf;
typedef void (*insitu__leaf_fn)(void *user, const insitu__octree_leaf *leaf);
/* Calls fn for every non-empty leaf of the CPU tree. */
void insitu__octree_for_each_leaf(const insitu__octree *t, insitu__leaf_fn fn, void *user);
/* Decodes a GPU encoding back into leaves (tests use it on buffers read back from GL).
 * Fails with a message if the encoding is malformed (index out of range, cycles). */
insitu_result insitu__octree_gpu_for_each_leaf(const uint32_t *nodes, size_t node_words,
                                               const uint32_t *entries, size_t entry_count,
                                               insitu__leaf_fn fn, void *user, insitu__msg *m);
/* Tests: 0 makes every later build use the scalar child-mask pass only, 1 the AVX2 one where
 * the CPU has it, 2 (the default) the AVX-512 one where it has that, else AVX2; the trees must
 * be identical. Process-wide. */
void insitu__octree_set_simd(int level);
/* Tests: builds start at most k threads of their own (as if pthread_create failed for the
 * rest); process-wide. */
void insitu__octree_set_thread_limit(int k);
/* Tests: 1 makes every job of a build's own threads fail as out of memory (the calling
 * thread redoes them); process-wide. */
void insitu__octree_set_worker_oom(int on);
/* Tests: whether two trees are the same node for node (every field an update reads) and
 * entry for entry. */
bool insitu__octree_same(const insitu__octree *a, const insitu__octree *b);
/* Tests: puts every list without holes in another order (a shuffle from seed), as updates'
 * edits may leave it (octree/update_lists.c, DENSE LISTS): the shader must render the same
 * frame. */
void insitu__octree_shuffle_lists(insitu__octree *t, uint64_t seed);
/* Tests: walks each sphere of ps (any spheres; the tree need not hold them) down t with the
 * plain walk and with the walk view (octree/update_walks.c) and counts the spheres whose inner
 * nodes or leaves (with their count-sum shares) differ, in content or order: 0 when they all
 * agree; -1 where no view is made (no AVX-512, insitu__octree_set_simd below 2, ...), -2 out
 * of memory. */
long insitu__octree_check_walks(insitu__octree *t, const insitu__particle_set *ps);
/* on (the default): updates cut new list reservations from the ones lists gave up
 * (octree/update_reuse.c); off (tests): always at the end of the entries. */
void insitu__octree_set_reuse(insitu__octree *t, bool on);

/* ------------------------------------------------------------------ renderer hooks */

/* Live GL objects the renderer created and has not deleted (textures, buffers, framebuffers,
 * vertex arrays, programs, shaders), its far-field splat pass's included, for the soak
 * benchmark. */
long insitu__renderer_gl_objects(const insitu__renderer *r);
/* The renderer behind a context (NULL for quality = reference), for benchmarks and tests. */
const insitu__renderer *insitu__context_renderer(const insitu_context *ctx);
/* GPU memory held for the scene (grid texture + transfer table + particle buffers). */
size_t insitu__renderer_gpu_bytes(const insitu__renderer *r);
/* Passes the last draw needed (rays are cut into passes of a bounded loop budget). */
int insitu__renderer_last_passes(const insitu__renderer *r);
/* How this renderer's updates edit leaf lists: 1 with holes, 0 dense, -1 (the default) holes
 * on a GPU, dense on a software rasteriser (gl/raycast.c says why); also sets the loop budget
 * that goes with it. Frames equal a fresh build's either way (at the same setting). */
void insitu__renderer_set_list_holes(insitu__renderer *r, int on);
/* Whether this renderer's updates edit lists with holes now. */
bool insitu__renderer_list_holes(const insitu__renderer *r);
/* Tests: the loop budget of a ray per pass (iterations; at least 1024, else unchanged), kept
 * from then on when the list setting changes (insitu__renderer_set_list_holes). */
void insitu__renderer_set_budget(insitu__renderer *r, int budget);
/* Tests: how renderers created from now on flush their mapped uploads: -1 (the default) range
 * by range (GL_MAP_FLUSH_EXPLICIT_BIT) on a GPU and not at all on a software rasteriser, where
 * the mapping is the buffer's own memory; 1 range by range on any driver (the GPU's way, run
 * on llvmpipe); 0 never. Process-wide. */
void insitu__renderer_set_explicit_flush(int on);
/* Mean ray-march steps per pixel of the last draw (one step: a grid sample and/or the
 * particles' contributions over it; empty-space skips are not steps). */
double insitu__renderer_last_samples(const insitu__renderer *r);
/* Octree + point data buffers alone. */
size_t insitu__renderer_particle_bytes(const insitu__renderer *r);
/* The CPU tree behind the uploaded buffers, or NULL. Its particle indices are slots (below). */
const insitu__octree *insitu__renderer_octree(const insitu__renderer *r);
/* The slot order of the uploaded particles: slot s holds particle slots[s] of the set last
 * given to insitu__renderer_set_particles; *count = slots in use. NULL when coincident
 * particles were merged (the slots are then indices of the merged set). */
const uint32_t *insitu__renderer_slots(const insitu__renderer *r, size_t *count);
/* Tests: find_changes scans on the tree's threads from this many slots (0: the default). */
void insitu__renderer_set_find_min(size_t slots);
void insitu__renderer_set_update_policy(insitu__renderer *r, insitu__update_policy p);
/* Tests: shuffles the lists of the renderer's tree (insitu__octree_shuffle_lists) and uploads
 * its entries again, whole. */
insitu_result insitu__renderer_shuffle_lists(insitu__renderer *r, uint64_t seed, insitu__msg *m);
/* Tests: on, a rebuild writes its point words into memory of its own and copies them into the
 * point buffers (the way taken where the buffers cannot be mapped); off (the default), into
 * the buffers' mappings (points/point_words.c, REBUILT POINTS). */
void insitu__renderer_set_copy_points(insitu__renderer *r, bool on);
/* Bench: rebuilds in memory of their own, the old tree freed after (as before BUILD REUSE). */
void insitu__renderer_set_fresh_builds(insitu__renderer *r, bool on);
/* Reads the point buffers back from GL (malloc'd), for tests: 4 floats a slot (centre and
 * radius relative to the root cube) and 2 words (rgb10, sigma's float bits). */
insitu_result insitu__renderer_read_points(insitu__renderer *r, float **pts, uint32_t **cols,
                                           size_t *count, insitu__msg *m);
/* Reads the octree node and entry buffers back from GL (malloc'd), for tests. */
insitu_result insitu__renderer_read_octree(insitu__renderer *r, uint32_t **nodes, size_t *node_words,
                                           uint32_t **entries, size_t *entry_count, insitu__msg *m);
/* Far particles drawn as splats by the last draw (0 when the splat pass did not run), and the
 * time it spent classifying and building the near-field octree (0 when it kept the last). */
size_t insitu__renderer_last_splats(const insitu__renderer *r);
double insitu__renderer_last_far_field_ms(const insitu__renderer *r);

/* ------------------------------------------------------------------ EXR reader (tests) */

/* The EXR reader the tests and replay_check use is no part of the library: it lives in
 * tests/support/exr_read.h (insitu__exr_read, insitu__exr_find, insitu__exr_readback). */

#endif /* INSITU_TESTING_H */
