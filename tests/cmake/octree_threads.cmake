# The threaded octree build (issue 4): the same tree for 1, 2 and 3 threads as the reference
# build and the 1-thread build; threads that cannot start; `auto` and the affinity mask;
# bad particles found by the threads' checks; the [render] build_threads key.
insitu_test_program(octree_threads octree/test_octree_build.c
  threads_match_reference thread_start_fails threads_bad_particle auto_threads_affinity build_threads_param
  build_reuse)
