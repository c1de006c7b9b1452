# The Fortran example (swirl.f90, `use insitu`), built when a Fortran compiler was found.
if(TARGET insitu_fortran)
  add_executable(insitu_example_fortran swirl.f90)
  target_link_libraries(insitu_example_fortran PRIVATE insitu_fortran)
endif()
