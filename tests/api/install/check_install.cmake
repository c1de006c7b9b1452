# check_install.cmake -- the test install.consumers: install insitu into a fresh prefix and
# build and run a small consumer against it, once through the CMake package
# (find_package(insitu) + insitu::insitu) and once through pkg-config (insitu.pc). Each
# program is run as a user would run it, without LD_LIBRARY_PATH: the CMake build and its
# install through their RPATHs, the pkg-config build with -Wl,-rpath (and the one without
# must fail to start, naming libinsitu.so, as the README warns, until LD_LIBRARY_PATH is set).
#
# cmake -DSRC=<source dir> -DBIN=<build dir> -DWORK=<scratch dir> -P check_install.cmake
foreach(v SRC BIN WORK)
  if(NOT DEFINED ${v})
    message(FATAL_ERROR "check_install.cmake: -D${v}=... is required")
  endif()
endforeach()

set(prefix "${WORK}/prefix")
set(consumer_src "${SRC}/tests/api/install/consumer")
file(REMOVE_RECURSE "${WORK}")
file(MAKE_DIRECTORY "${WORK}")

# Runs a command; on failure stops the test with the step's name, the command and its output.
function(checked step)
  string(REPLACE ";" " " text "${ARGN}")
  message(STATUS "${step}: ${text}")
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc STREQUAL "0")
    message(FATAL_ERROR "install.consumers: ${step} failed (exit '${rc}')\n"
                        "command: ${text}\nstdout:\n${out}\nstderr:\n${err}")
  endif()
  set(checked_output "${out}" PARENT_SCOPE)
endfunction()

# Runs a program as a user's shell would, without LD_LIBRARY_PATH: it must find
# libinsitu.so by itself (an RPATH), or it does not start.
function(runs step exe)
  checked("${step}" "${CMAKE_COMMAND}" -E env --unset=LD_LIBRARY_PATH "${exe}" ${ARGN})
  set(checked_output "${checked_output}" PARENT_SCOPE)
endfunction()

# The trap the README warns of: linked without an RPATH, a program does not start unless the
# loader is told where libinsitu.so is. Where an insitu is on the loader's default path
# (installed into /usr/local and ldconfig run) it starts with that one: said, not failed.
function(does_not_start step exe)
  message(STATUS "${step}: ${exe} (without LD_LIBRARY_PATH: want a loader error)")
  execute_process(COMMAND "${CMAKE_COMMAND}" -E env --unset=LD_LIBRARY_PATH "${exe}"
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(rc STREQUAL "0")
    message(STATUS "${step}: it started: a libinsitu.so is on the loader's default path")
  elseif(NOT err MATCHES "libinsitu\\.so")
    message(FATAL_ERROR "install.consumers: ${step}: want a loader error naming libinsitu.so, "
                        "got exit '${rc}'\nstdout:\n${out}\nstderr:\n${err}")
  else()
    string(STRIP "${err}" err)
    message(STATUS "${step}: as the README says: ${err}")
  endif()
endfunction()

# The compiler the project was built with, for both consumers.
set(cc "cc")
if(EXISTS "${BIN}/CMakeCache.txt")
  file(STRINGS "${BIN}/CMakeCache.txt" cc_line REGEX "^CMAKE_C_COMPILER:[A-Z]+=")
  if(cc_line MATCHES "=(.+)$")
    set(cc "${CMAKE_MATCH_1}")
  endif()
endif()

# ---- install
checked("install" "${CMAKE_COMMAND}" --install "${BIN}" --prefix "${prefix}")

if(NOT EXISTS "${prefix}/include/insitu.h")
  message(FATAL_ERROR "install.consumers: ${prefix}/include/insitu.h was not installed")
endif()
file(GLOB_RECURSE installed_headers RELATIVE "${prefix}/include" "${prefix}/include/*")
if(NOT installed_headers STREQUAL "insitu.h")
  message(FATAL_ERROR "install.consumers: only insitu.h may be installed under include/, "
                      "found: ${installed_headers}")
endif()

file(GLOB config_files
  "${prefix}/lib*/cmake/insitu/insituConfig.cmake"
  "${prefix}/lib/*/cmake/insitu/insituConfig.cmake")
list(LENGTH config_files config_count)
if(NOT config_count EQUAL 1)
  message(FATAL_ERROR "install.consumers: want one insituConfig.cmake under ${prefix}/lib*, "
                      "found ${config_count}: ${config_files}")
endif()
get_filename_component(libdir "${config_files}" DIRECTORY)   # <libdir>/cmake/insitu
get_filename_component(libdir "${libdir}" DIRECTORY)
get_filename_component(libdir "${libdir}" DIRECTORY)
message(STATUS "libdir: ${libdir}")
file(GLOB shared_libs "${libdir}/libinsitu.so*")
if(NOT shared_libs)
  message(FATAL_ERROR "install.consumers: no libinsitu.so in ${libdir}")
endif()

# ---- the tools installed beside the library start as they are: their rpath finds it
# (TOOLS lists insitu_replay when the examples were built; insitu_bench comes with the tests)
set(bindir "${prefix}/${CMAKE_INSTALL_BINDIR}")
if(NOT CMAKE_INSTALL_BINDIR)
  set(bindir "${prefix}/bin")
endif()
if(NOT EXISTS "${bindir}/insitu_bench")
  message(FATAL_ERROR "install.consumers: insitu_bench was not installed into ${bindir}")
endif()
# without arguments it prints its usage and exits 2: enough to show that it starts
execute_process(COMMAND "${CMAKE_COMMAND}" -E env --unset=LD_LIBRARY_PATH "${bindir}/insitu_bench"
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc STREQUAL "2" OR NOT err MATCHES "usage: insitu_bench")
  message(FATAL_ERROR "install.consumers: the installed insitu_bench did not start: exit '${rc}'\n"
                      "stdout:\n${out}\nstderr:\n${err}")
endif()
message(STATUS "installed insitu_bench starts (its usage, exit 2)")
list(FIND TOOLS insitu_replay replay_at)
if(NOT replay_at EQUAL -1)
  if(NOT EXISTS "${bindir}/insitu_replay")
    message(FATAL_ERROR "install.consumers: insitu_replay was not installed into ${bindir}")
  endif()
  runs("insitu_replay --help" "${bindir}/insitu_replay" --help)
  if(NOT checked_output MATCHES "usage: insitu_replay")
    message(FATAL_ERROR "install.consumers: insitu_replay --help printed '${checked_output}'")
  endif()
  # and renders: the shared halo's particles through a copy of its params file
  set(halo "${DATA}/vtk/halo_low_res.npy")
  if(DATA AND EXISTS "${halo}")
    file(MAKE_DIRECTORY "${WORK}/replay")
    configure_file("${SRC}/examples/replay/params/halo.ini" "${WORK}/replay/halo.ini" COPYONLY)
    runs("insitu_replay (installed) renders" "${bindir}/insitu_replay" "${WORK}/replay/halo.ini" "${halo}")
    if(NOT EXISTS "${WORK}/replay/frames/halo_main_0000.exr")
      message(FATAL_ERROR "install.consumers: the installed insitu_replay wrote no frame:\n${checked_output}")
    endif()
    message(STATUS "installed insitu_replay rendered ${WORK}/replay/frames/halo_main_0000.exr")
  else()
    message(STATUS "no ${halo}: the installed insitu_replay is run with --help only")
  endif()
endif()

# ---- consumer 1: find_package(insitu) + insitu::insitu
set(fp_build "${WORK}/find_package")
checked("configure (find_package)" "${CMAKE_COMMAND}" -S "${consumer_src}" -B "${fp_build}"
        "-DCMAKE_PREFIX_PATH=${prefix}" "-DCMAKE_C_COMPILER=${cc}" -DCMAKE_BUILD_TYPE=Release)
file(STRINGS "${fp_build}/CMakeCache.txt" insitu_dir_line REGEX "^insitu_DIR:")
string(FIND "${insitu_dir_line}" "=${prefix}/" at)
if(at EQUAL -1)
  message(FATAL_ERROR "install.consumers: find_package found insitu elsewhere than the "
                      "fresh prefix ${prefix}: ${insitu_dir_line}")
endif()
checked("build (find_package)" "${CMAKE_COMMAND}" --build "${fp_build}")
runs("run (find_package, build tree)" "${fp_build}/consumer")
message(STATUS "${checked_output}")
checked("install (find_package)" "${CMAKE_COMMAND}" --install "${fp_build}" --prefix "${WORK}/consumer_prefix")
runs("run (find_package, installed)" "${WORK}/consumer_prefix/bin/consumer")
message(STATUS "${checked_output}")

# ---- consumer 2: pkg-config insitu
find_program(PKG_CONFIG_EXECUTABLE NAMES pkg-config pkgconf)
if(NOT PKG_CONFIG_EXECUTABLE)
  message(FATAL_ERROR "install.consumers: pkg-config not found (Debian package pkg-config)")
endif()
set(pc_dir "${libdir}/pkgconfig")
if(NOT EXISTS "${pc_dir}/insitu.pc")
  message(FATAL_ERROR "install.consumers: ${pc_dir}/insitu.pc was not installed")
endif()
checked("pkg-config" "${CMAKE_COMMAND}" -E env "PKG_CONFIG_PATH=${pc_dir}"
        "${PKG_CONFIG_EXECUTABLE}" --cflags --libs insitu)
string(STRIP "${checked_output}" pc_flags)
message(STATUS "pkg-config --cflags --libs insitu: ${pc_flags}")
separate_arguments(pc_args UNIX_COMMAND "${pc_flags}")
# What a user gets who installed with --prefix and points PKG_CONFIG_PATH at it: the flags
# must lead to this prefix, not to the prefix the build was configured with.
get_filename_component(want_include "${prefix}/include" REALPATH)
get_filename_component(want_lib "${libdir}" REALPATH)
set(found_include FALSE)
set(found_lib FALSE)
foreach(arg IN LISTS pc_args)
  if(arg MATCHES "^-I(.+)$")
    get_filename_component(dir "${CMAKE_MATCH_1}" REALPATH)
    if(dir STREQUAL want_include)
      set(found_include TRUE)
    endif()
  elseif(arg MATCHES "^-L(.+)$")
    get_filename_component(dir "${CMAKE_MATCH_1}" REALPATH)
    if(dir STREQUAL want_lib)
      set(found_lib TRUE)
    endif()
  endif()
endforeach()
if(NOT found_include OR NOT found_lib)
  message(FATAL_ERROR "install.consumers: insitu.pc installed with --prefix ${prefix} gives "
                      "'${pc_flags}', want -I${prefix}/include and -L${libdir}: insitu.pc is "
                      "not relocatable (its prefix should be derived from \${pcfiledir})")
endif()
set(pc_build "${WORK}/pkg-config")
file(MAKE_DIRECTORY "${pc_build}")
checked("pkg-config --variable=libdir" "${CMAKE_COMMAND}" -E env "PKG_CONFIG_PATH=${pc_dir}"
        "${PKG_CONFIG_EXECUTABLE}" --variable=libdir insitu)
string(STRIP "${checked_output}" pc_libdir)
# The README's line as it is: starts only with LD_LIBRARY_PATH.
checked("build (pkg-config)" "${cc}" -std=c11 -Wall -Wextra -Werror
        "${consumer_src}/main.c" ${pc_args} -o "${pc_build}/consumer")
does_not_start("run (pkg-config, no rpath)" "${pc_build}/consumer")
checked("run (pkg-config, LD_LIBRARY_PATH)" "${CMAKE_COMMAND}" -E env "LD_LIBRARY_PATH=${pc_libdir}"
        "${pc_build}/consumer")
message(STATUS "${checked_output}")
# ... and with the README's rpath: starts as it is.
checked("build (pkg-config, rpath)" "${cc}" -std=c11 -Wall -Wextra -Werror
        "${consumer_src}/main.c" ${pc_args} "-Wl,-rpath,${pc_libdir}" -o "${pc_build}/consumer_rpath")
runs("run (pkg-config, rpath)" "${pc_build}/consumer_rpath")
message(STATUS "${checked_output}")

message(STATUS "install.consumers: both consumers built and passed against ${prefix}")
