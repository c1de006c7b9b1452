# The LAMMPS example, built when LAMMPS's C library interface is found (Debian: liblammps-dev).
# pkg-config rather than LAMMPSConfig.cmake: the latter wants MPI's CMake package as well, and
# the C interface this example uses (lammps_open_no_mpi) needs no MPI headers.
find_package(PkgConfig QUIET)
if(PKG_CONFIG_FOUND)
  pkg_check_modules(LAMMPS QUIET IMPORTED_TARGET liblammps)
endif()
# Debian's liblammps.pc says -I/usr/include, but library.h lives in /usr/include/lammps.
if(LAMMPS_FOUND)
  find_path(INSITU_LAMMPS_INCLUDE library.h HINTS ${LAMMPS_INCLUDE_DIRS} PATH_SUFFIXES lammps)
  if(NOT INSITU_LAMMPS_INCLUDE)
    set(LAMMPS_FOUND FALSE)
  endif()
endif()
if(NOT LAMMPS_FOUND)
  message(STATUS "insitu: LAMMPS (liblammps-dev) not found; the LAMMPS example is not built")
  return()
endif()
message(STATUS "insitu: LAMMPS ${LAMMPS_VERSION} found; building the LAMMPS example")
add_executable(insitu_example_lammps lammps_pour.c)
target_link_libraries(insitu_example_lammps PRIVATE insitu::insitu PkgConfig::LAMMPS m)
target_include_directories(insitu_example_lammps PRIVATE ${INSITU_LAMMPS_INCLUDE})
target_compile_definitions(insitu_example_lammps PRIVATE
  INSITU_LAMMPS_DEFAULT_INPUT="${CMAKE_CURRENT_SOURCE_DIR}/pour.lmp")
target_compile_options(insitu_example_lammps PRIVATE -Wall -Wextra)
