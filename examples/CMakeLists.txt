# Each example is one folder with its source, its params file and a README.
# Examples are built against the shared library, as a simulation would link it.
add_executable(insitu_example_blast blast/blast.c)
target_link_libraries(insitu_example_blast PRIVATE insitu::insitu m)
target_compile_options(insitu_example_blast PRIVATE -Wall -Wextra)

# Further examples, the benchmark (insitu_bench) and the replay tool each live in a folder
# of their own with their own CMakeLists.txt; any such folder is picked up here.
file(GLOB insitu_example_dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
list(SORT insitu_example_dirs)
foreach(dir IN LISTS insitu_example_dirs)
  if(IS_DIRECTORY ${dir} AND EXISTS ${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
