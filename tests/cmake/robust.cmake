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
