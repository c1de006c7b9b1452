# Speed against accuracy (issue 5): insitu_bench --scene tradeoff. The Enzo scene reads
# ../shared/data/enzo_moving7 with HDF5 (libhdf5-dev, in tools/install_deps.sh); without
# HDF5 the bench runs the paper scene alone.
find_package(HDF5 COMPONENTS C)
if(HDF5_FOUND)
  target_include_directories(insitu_bench PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
  target_link_libraries(insitu_bench PRIVATE ${HDF5_C_LIBRARIES})
  target_compile_definitions(insitu_bench PRIVATE INSITU_BENCH_HDF5=1 ${HDF5_DEFINITIONS}
    INSITU_DATA_DIR="${INSITU_DATA_DIR}")
endif()
# The reduced form (80x50, small scenes, 2 frames per setting): keeps the sweep, the Pareto
# check and the plot building and running. --check is left off: at this size and with 2
# frames on a shared machine the timings are too noisy to judge dominance.
add_test(NAME bench.tradeoff_quick COMMAND insitu_bench --scene tradeoff --quick --frames 2
         --csv ${CMAKE_CURRENT_BINARY_DIR}/bench_tradeoff_quick.csv
         --plot ${CMAKE_CURRENT_BINARY_DIR}/bench_tradeoff_quick.png)
set_tests_properties(bench.tradeoff_quick PROPERTIES TIMEOUT 300)
