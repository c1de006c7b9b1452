# One concern per file, listed in the direction calls run (context -> scene / frame -> gl ->
# points -> octree -> helpers); README.md "Layout" maps the folders.
set(INSITU_SOURCES
  src/context.c               # public API: create/destroy, errors and logging, step scheduling
  src/extinction.c            # [particles] normalize_by, sigma = auto; [grid] opacity_scale = auto
  src/scene.c                 # insitu_set_grid / insitu_set_particles -> grid view, particle set
  src/frame.c                 # one camera: the renderer draws, frame -> EXR channels, write
  src/params.c                # params file (inih) -> insitu__config
  src/params_values.c         # the params file's value parsers (numbers, lists, ranges, curves)
  src/camera.c                # camera views, orbit, matrices
  src/colormap.c              # built-in colormaps and ParaView JSON presets (cJSON)
  src/transfer.c              # scalar scaling, ranges, opacity curves
  src/exr_writer.c            # OpenEXR (OpenEXRCore) output, temp file + rename
  src/writer.c                # [output] write = background: the writer thread and its queue
  src/reference.c             # double-precision CPU reference renderer (tests, benchmark)
  src/reference_particles.c   # its particles: merged copy, BVH, the chords on a ray
  src/gl/egl_context.c        # headless EGL display + OpenGL 4.5 core context
  src/gl/gl_util.c            # one gl_check, shader compile/link, GL object count, uploads
  src/gl/raycast.c            # GPU raycast of grid and particles: programs, grid, draw, passes
  src/gl/particle_upload.c    # the particle buffers: uploads of a points/ plan
  src/gl/splat.c              # far-field splats (the paper's hybrid two-pass mode)
  src/gl/testing_gl.c         # the renderer's test and bench hooks (testing.h)
  src/points/slots.c          # CPU: id/slot matching, the change scan
  src/points/coincidence.c    # CPU: coincident particles merged, the table kept step to step
  src/points/policy.c         # CPU: the update-or-rebuild cost model -> a plan
  src/points/outliers.c       # CPU: particles far outside the rest, kept out of the tree
  src/points/tree.c           # CPU: the octree's update and rebuild for the plan
  src/points/point_words.c    # CPU: the point words (gpu_layout.h) of a whole set
  src/octree/root_box.c       # point octree: particle checks, root box
  src/octree/build.c          # point octree: the build
  src/octree/build_threads.c  # point octree: the threaded build, BUILD REUSE
  src/octree/simd_x86.c       # point octree: AVX2 / AVX-512 passes and their dispatch
  src/octree/update.c         # point octree: incremental update
  src/octree/update_walks.c   # point octree: the update's walks (WALK VIEW)
  src/octree/update_lists.c   # point octree: the update's list edits (DENSE LISTS, HOLES)
  src/octree/update_apply.c   # point octree: list edits on threads (APPLY THREADS)
  src/octree/update_reuse.c   # point octree: list reservations (REUSE, COMPACTION)
  src/octree/update_ranges.c  # point octree: the update's word ranges (RANGE RUNS)
  src/octree/encode.c         # point octree: GPU encoding
  src/octree/auto.c           # point octree: leaf_threshold = auto
  src/octree/testing_octree.c # point octree: test hooks
  src/parallel.c              # threads for pieces of work
  src/memory.c                # large allocations on huge pages
  src/sort.c                  # integer sorts
  src/util.c                  # messages, small helpers
  src/host.c                  # what the host allows: the memory budget
  src/testing.c               # test and benchmark hooks: fault injection, a context's renderer
)
list(FILTER INSITU_SOURCES EXCLUDE REGEX "^#")

# GLSL files become C strings in the build folder (nothing generated is committed).
file(GLOB INSITU_SHADER_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/shaders/*.glsl)
# gl/gpu_layout.h too (insitu__shader_gpu_layout): prepended to every shader
list(APPEND INSITU_SHADER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/gl/gpu_layout.h)
set(INSITU_SHADERS_C ${CMAKE_CURRENT_BINARY_DIR}/shaders_embedded.c)
string(REPLACE ";" "|" INSITU_SHADER_LIST "${INSITU_SHADER_SOURCES}")
add_custom_command(OUTPUT ${INSITU_SHADERS_C}
  COMMAND ${CMAKE_COMMAND} -DOUT=${INSITU_SHADERS_C} "-DSOURCES=${INSITU_SHADER_LIST}"
          -P ${PROJECT_SOURCE_DIR}/cmake/embed_shaders.cmake
  DEPENDS ${INSITU_SHADER_SOURCES} ${PROJECT_SOURCE_DIR}/cmake/embed_shaders.cmake
  COMMENT "Embedding GLSL shaders" VERBATIM)

add_library(insitu_objects OBJECT ${INSITU_SOURCES} ${INSITU_SHADERS_C})
set_target_properties(insitu_objects PROPERTIES POSITION_INDEPENDENT_CODE ON C_VISIBILITY_PRESET hidden)
target_include_directories(insitu_objects
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_definitions(insitu_objects PRIVATE INSITU_BUILDING
  INSITU_VERSION_STRING="${PROJECT_VERSION}"
  INSITU_VERSION_MAJOR=${PROJECT_VERSION_MAJOR}
  INSITU_VERSION_MINOR=${PROJECT_VERSION_MINOR}
  INSITU_VERSION_PATCH=${PROJECT_VERSION_PATCH})
target_compile_options(insitu_objects PRIVATE -Wall -Wextra -Wpedantic -Wno-overlength-strings)
target_link_libraries(insitu_objects PRIVATE OpenGL::OpenGL OpenGL::EGL OpenEXR::OpenEXRCore cjson PkgConfig::INIH Threads::Threads m)

add_library(insitu SHARED)
add_library(insitu_static STATIC)
target_sources(insitu PRIVATE $<TARGET_OBJECTS:insitu_objects>)
target_sources(insitu_static PRIVATE $<TARGET_OBJECTS:insitu_objects>)
set_target_properties(insitu PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
                                         EXPORT_NAME insitu)
set_target_properties(insitu_static PROPERTIES OUTPUT_NAME insitu EXPORT_NAME insitu_static)
foreach(t insitu insitu_static)
  target_include_directories(${t} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
endforeach()
target_link_libraries(insitu PRIVATE OpenGL::OpenGL OpenGL::EGL OpenEXR::OpenEXRCore cjson PkgConfig::INIH Threads::Threads m)
target_link_libraries(insitu_static PUBLIC OpenGL::OpenGL OpenGL::EGL OpenEXR::OpenEXRCore cjson PkgConfig::INIH Threads::Threads m)
if(INSITU_SANITIZE_LINK)
  target_link_options(insitu INTERFACE ${INSITU_SANITIZE_LINK})
  target_link_options(insitu_static INTERFACE ${INSITU_SANITIZE_LINK})
endif()
add_library(insitu::insitu ALIAS insitu)
add_library(insitu::insitu_static ALIAS insitu_static)

# Internal headers are never installed; tests reach them through this target.
add_library(insitu_internal INTERFACE)
target_include_directories(insitu_internal INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(insitu_internal INTERFACE insitu_static)

install(TARGETS insitu insitu_static EXPORT insituTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES include/insitu.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
