# insitu_replay PARAMS INPUT...: saved data rendered through the public API. The readers are
# a small library of their own (insitu_replay_readers) so the benchmark can read the same
# snapshots. HDF5 (Enzo, Gadget HDF5) and VTK (.vti .vtp .vtk) inputs are built in when those
# libraries are found.
find_package(HDF5 QUIET COMPONENTS C)
add_library(insitu_replay_readers STATIC readers.c)
target_include_directories(insitu_replay_readers PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(insitu_replay_readers PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(insitu_replay_readers PUBLIC m)
if(HDF5_FOUND)
  target_compile_definitions(insitu_replay_readers PRIVATE INSITU_REPLAY_HAVE_HDF5)
  target_include_directories(insitu_replay_readers PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
  target_link_libraries(insitu_replay_readers PRIVATE ${HDF5_C_LIBRARIES})
else()
  message(STATUS "insitu: HDF5 not found; insitu_replay reads no Enzo or Gadget HDF5 files")
endif()

add_executable(insitu_replay replay.c)
target_link_libraries(insitu_replay PRIVATE insitu::insitu insitu_replay_readers m)
target_compile_options(insitu_replay PRIVATE -Wall -Wextra)
if(TARGET insitu_vtk)
  find_package(VTK 9 QUIET COMPONENTS IOXML IOLegacy)
  target_sources(insitu_replay PRIVATE vtk_input.cxx)
  target_compile_definitions(insitu_replay PRIVATE INSITU_REPLAY_HAVE_VTK)
  target_link_libraries(insitu_replay PRIVATE insitu_vtk VTK::IOXML VTK::IOLegacy)
endif()

# Installed beside the library (cmake --install: <prefix>/bin/insitu_replay), with an rpath to it.
set_target_properties(insitu_replay PROPERTIES INSTALL_RPATH "${INSITU_TOOL_RPATH}")
install(TARGETS insitu_replay RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
