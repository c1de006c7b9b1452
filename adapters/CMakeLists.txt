# Adapters: each is built when what it needs is found, and skipped (with a message) otherwise.
add_subdirectory(vtk)
add_subdirectory(fortran)
