# Never hurt the host (issue 8): bad input, failed create, GL/EGL faults, output failures,
# on_error, dtype changes; separate contexts on separate threads.
set(INSITU_ROBUST_CASES after_failed_create particle_arguments dtype_changes folder_missing_at_step
  folder_not_creatable folder_not_writable file_size_limit disk_full on_error_disable gl_faults)
if(NOT INSITU_SANITIZE)
  # caps the address space with RLIMIT_AS, which AddressSanitizer's shadow memory cannot live with
  list(APPEND INSITU_ROBUST_CASES huge_frame)
endif()
insitu_test_program(robust test_robust.c ${INSITU_ROBUST_CASES})
insitu_test_program(threads test_threads.c separate_contexts context_moves host_context_kept)
if(TARGET test_threads)
  target_link_libraries(test_threads PRIVATE OpenGL::OpenGL OpenGL::EGL)
endif()

# Soak, reduced: 1000 steps of a small grid + particles scene with a changing particle count;
# RSS at the end within 5% of that at step 100, GL objects not growing (insitu_bench --check).
# The full run is `insitu_bench --scene soak --steps 10000 --csv FILE --check`.
add_test(NAME soak.reduced COMMAND insitu_bench --scene soak --steps 1000 --check
         --csv ${CMAKE_CURRENT_BINARY_DIR}/soak_reduced.csv)
set_tests_properties(soak.reduced PROPERTIES TIMEOUT 600)
