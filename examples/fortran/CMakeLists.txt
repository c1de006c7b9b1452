# The Fortran example (swirl.f90, `use insitu`), built when a Fortran compiler was found.
if(TARGET insitu_fortran)
  add_executable(insitu_example_fortran swirl.f90)
  target_link_libraries(insitu_example_fortran PRIVATE insitu_fortran)
endif()
if(TARGET insitu_example_fortran AND CMAKE_Fortran_COMPILER_ID STREQUAL "GNU")
  target_compile_options(insitu_example_fortran PRIVATE -Wall -Wextra -std=f2008)
endif()
