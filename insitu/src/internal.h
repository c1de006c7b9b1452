/* internal.h -- TEMPORARY umbrella over the per-subsystem headers, while the files move to
 * them; removed when nothing includes it. Never installed. */
#ifndef INSITU_INTERNAL_H
#define INSITU_INTERNAL_H

#include "util.h"
#include "testing.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "exr_writer.h"
#include "scene.h"
#include "reference.h"
#include "parallel.h"
#include "memory.h"
#include "octree/octree.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"
#include "gl/splat.h"
#include "gl/shaders.h"

#endif /* INSITU_INTERNAL_H */
