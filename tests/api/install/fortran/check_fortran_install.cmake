# check_fortran_install.cmake -- the test install.fortran_consumer: installs insitu into a fresh
# prefix and builds consumer.f90 (`use insitu`) against it twice, as the README says:
# find_package(insitu) + insitu::insitu_fortran, and gfortran with pkg-config's flags plus
# -I<libdir>/insitu/fortran -linsitu_fortran -Wl,-rpath,<libdir>. Each build runs without
# LD_LIBRARY_PATH, as a user would start it, and must write its 4 frames.
#   cmake -DSRC=<source root> -DBIN=<build dir> -DWORK=<scratch> -DFC=<gfortran> -P ...
set(here ${SRC}/tests/api/install/fortran)
set(prefix ${WORK}/prefix)
file(REMOVE_RECURSE ${WORK})
file(MAKE_DIRECTORY ${WORK})
function(checked what)
  execute_process(COMMAND ${ARGN} WORKING_DIRECTORY ${WORK} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc STREQUAL "0")
    message(FATAL_ERROR "install.fortran_consumer: ${what} failed (${rc}):\n${out}\n${err}")
  endif()
  set(checked_output "${out}" PARENT_SCOPE)
endfunction()
checked("install" ${CMAKE_COMMAND} --install ${BIN} --prefix ${prefix})
file(GLOB_RECURSE mods ${prefix}/*/insitu.mod)
list(LENGTH mods n)
if(NOT n EQUAL 1)
  message(FATAL_ERROR "install.fortran_consumer: want one installed insitu.mod, found '${mods}'")
endif()
get_filename_component(moddir ${mods} DIRECTORY)        # <libdir>/insitu/fortran
get_filename_component(libdir ${moddir} DIRECTORY)
get_filename_component(libdir ${libdir} DIRECTORY)
file(COPY ${here}/consumer.ini DESTINATION ${WORK})
file(RENAME ${WORK}/consumer.ini ${WORK}/sim.ini)

# find_package
checked("configure (find_package)" ${CMAKE_COMMAND} -S ${here} -B ${WORK}/fp -DCMAKE_PREFIX_PATH=${prefix}
        -DCMAKE_Fortran_COMPILER=${FC})
checked("build (find_package)" ${CMAKE_COMMAND} --build ${WORK}/fp)
# run as a user's shell would, without LD_LIBRARY_PATH: CMake's build RPATH finds the libraries
checked("run (find_package)" ${CMAKE_COMMAND} -E env --unset=LD_LIBRARY_PATH ${WORK}/fp/consumer)
message(STATUS "${checked_output}")
foreach(s 1 2 3 4)
  if(NOT EXISTS ${WORK}/frames/s_00000${s}.exr)
    message(FATAL_ERROR "install.fortran_consumer: find_package build wrote no frame for step ${s}")
  endif()
endforeach()
file(REMOVE_RECURSE ${WORK}/frames)

# pkg-config
find_program(PKG_CONFIG pkg-config REQUIRED)
execute_process(COMMAND ${CMAKE_COMMAND} -E env PKG_CONFIG_PATH=${libdir}/pkgconfig ${PKG_CONFIG} --libs insitu
  OUTPUT_VARIABLE libs OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE rc)
if(NOT rc STREQUAL "0")
  message(FATAL_ERROR "install.fortran_consumer: pkg-config --libs insitu failed")
endif()
separate_arguments(libs UNIX_COMMAND "${libs}")
# as the README: LIBDIR=$(pkg-config --variable=libdir insitu)
execute_process(COMMAND ${CMAKE_COMMAND} -E env PKG_CONFIG_PATH=${libdir}/pkgconfig ${PKG_CONFIG}
  --variable=libdir insitu OUTPUT_VARIABLE pc_libdir OUTPUT_STRIP_TRAILING_WHITESPACE)
# with the README's -Wl,-rpath, so that it starts without LD_LIBRARY_PATH
checked("build (pkg-config)" ${FC} -o ${WORK}/consumer_pc ${here}/consumer.f90 -I${pc_libdir}/insitu/fortran
        -L${pc_libdir} -linsitu_fortran ${libs} -Wl,-rpath,${pc_libdir})
checked("run (pkg-config)" ${CMAKE_COMMAND} -E env --unset=LD_LIBRARY_PATH ${WORK}/consumer_pc)
foreach(s 1 2 3 4)
  if(NOT EXISTS ${WORK}/frames/s_00000${s}.exr)
    message(FATAL_ERROR "install.fortran_consumer: pkg-config build wrote no frame for step ${s}")
  endif()
endforeach()
message(STATUS "install.fortran_consumer: both builds ran and wrote their frames")
