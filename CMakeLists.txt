cmake_minimum_required(VERSION 3.18)
project(insitu VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(INSITU_BUILD_TESTS "Build the tests" ON)
option(INSITU_BUILD_EXAMPLES "Build the examples and benchmark" ON)
option(INSITU_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(INSITU_FUZZ "Build the libFuzzer targets in tests/fuzz (clang; implies ASan + UBSan)" OFF)

include(GNUInstallDirs)
# The tools installed beside the library (insitu_replay, insitu_bench) find it from bin/ through
# this rpath, relative to themselves, so an install under any --prefix starts as it is.
if(IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}")
  set(INSITU_TOOL_RPATH "${CMAKE_INSTALL_LIBDIR}")
else()
  file(RELATIVE_PATH INSITU_BIN_TO_LIB "/${CMAKE_INSTALL_BINDIR}" "/${CMAKE_INSTALL_LIBDIR}")
  set(INSITU_TOOL_RPATH "$ORIGIN/${INSITU_BIN_TO_LIB}")
endif()
# Fortran (the `use insitu` module, adapters/fortran) only where a compiler is found.
option(INSITU_WITH_FORTRAN "Build the Fortran module when a Fortran compiler is found" ON)
if(INSITU_WITH_FORTRAN)
  include(CheckLanguage)
  check_language(Fortran)
  if(CMAKE_Fortran_COMPILER)
    enable_language(Fortran)
  else()
    message(STATUS "insitu: no Fortran compiler found; the Fortran module and example are not built")
  endif()
endif()
set(OpenGL_GL_PREFERENCE GLVND)
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
find_package(OpenEXR 3 REQUIRED CONFIG)
find_package(cJSON REQUIRED CONFIG)
find_package(PkgConfig REQUIRED)
pkg_check_modules(INIH REQUIRED IMPORTED_TARGET inih)
set(THREADS_PREFER_PTHREAD_FLAG ON)
find_package(Threads REQUIRED)   # the octree build's threads (insitu/src/parallel.c)

if(INSITU_SANITIZE OR INSITU_FUZZ)
  # -fno-sanitize-recover: a UBSan finding ends the process (a failed test), not a line on stderr
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  # gfortran passes an absent optional array on to another optional dummy by reading its
  # (null) descriptor's bounds, which UBSan's null check reports although nothing is used;
  # Fortran sources keep every other check and AddressSanitizer
  add_compile_options($<$<COMPILE_LANGUAGE:Fortran>:-fno-sanitize=null>)
  add_link_options(-fsanitize=address,undefined)
  # whatever links a sanitizer build of the library needs the runtimes, first in line
  set(INSITU_SANITIZE_LINK -fsanitize=address,undefined)
  set(INSITU_PC_EXTRA_LIBS " -fsanitize=address,undefined")
endif()
if(INSITU_FUZZ)
  if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "INSITU_FUZZ=ON needs clang (libFuzzer): "
                        "cmake -DINSITU_FUZZ=ON -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++")
  endif()
  # coverage instrumentation for everything the fuzz targets reach; libFuzzer's main is linked
  # into the targets only (tests/fuzz/CMakeLists.txt)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

add_subdirectory(insitu)
add_subdirectory(adapters)
if(INSITU_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(INSITU_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/insituConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/insituConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/insitu)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/insituConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/insituConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/insituConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/insitu)
install(EXPORT insituTargets NAMESPACE insitu:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/insitu)
# The .pc file finds its prefix from its own location, so `cmake --install --prefix X` works.
file(RELATIVE_PATH INSITU_PC_PREFIX_FROM_PCFILEDIR "${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig" "${CMAKE_INSTALL_PREFIX}")
configure_file(cmake/insitu.pc.in ${CMAKE_CURRENT_BINARY_DIR}/insitu.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/insitu.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
