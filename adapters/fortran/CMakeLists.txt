# `use insitu`: the Fortran module over ISO_C_BINDING, built when the top level enabled Fortran.
# insitu.mod is compiler-specific, so it installs under the libdir (LIBDIR/insitu/fortran), not
# include/ (which holds insitu.h alone).
if(NOT CMAKE_Fortran_COMPILER_LOADED)
  return()
endif()
add_library(insitu_fortran STATIC insitu.f90)
add_library(insitu::insitu_fortran ALIAS insitu_fortran)
set(INSITU_FORTRAN_MODDIR ${CMAKE_CURRENT_BINARY_DIR}/mod)
set_target_properties(insitu_fortran PROPERTIES Fortran_MODULE_DIRECTORY ${INSITU_FORTRAN_MODDIR}
                                                POSITION_INDEPENDENT_CODE ON)
target_include_directories(insitu_fortran PUBLIC
  $<BUILD_INTERFACE:${INSITU_FORTRAN_MODDIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_LIBDIR}/insitu/fortran>)
if(CMAKE_Fortran_COMPILER_ID STREQUAL "GNU")
  target_compile_options(insitu_fortran PRIVATE -Wall -Wextra -std=f2008)
endif()
target_link_libraries(insitu_fortran PUBLIC insitu)
install(TARGETS insitu_fortran EXPORT insituTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(FILES ${INSITU_FORTRAN_MODDIR}/insitu.mod DESTINATION ${CMAKE_INSTALL_LIBDIR}/insitu/fortran)
