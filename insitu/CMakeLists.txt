# One file per subsystem; see DESIGN.md.
set(INSITU_SOURCES
  src/context.c       # public API, step scheduling, error and log plumbing
  src/params.c        # params file (inih) -> insitu__config
  src/camera.c        # camera views, orbit, matrices
  src/colormap.c      # built-in colormaps and ParaView JSON presets (cJSON)
  src/transfer.c      # scalar scaling, ranges, opacity curves
  src/egl_context.c   # headless EGL display + OpenGL 4.5 core context
  src/render_gl.c     # GPU raycast of grid and particles
  src/splat_gl.c      # far-field splats (the paper's hybrid two-pass mode)
  src/exr_writer.c    # OpenEXR (OpenEXRCore) output, temp file + rename
  src/reference.c     # double-precision CPU reference renderer (tests, benchmark)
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
  src/parallel.c      # threads for pieces of work
  src/memory.c        # large allocations on huge pages
  src/sort.c          # integer sorts
  src/util.c          # messages, small helpers
)
list(FILTER INSITU_SOURCES EXCLUDE REGEX "^#")

# GLSL files become C strings in the build folder (nothing generated is committed).
file(GLOB INSITU_SHADER_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/shaders/*.glsl)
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
