# Never hurt the host (issue 8): bad input, failed create, GL/EGL faults, output failures,
# on_error, dtype changes; separate contexts on separate threads.
set(INSITU_ROBUST_CASES after_failed_create particle_arguments dtype_changes folder_missing_at_step
  folder_not_creatable folder_not_writable file_size_limit
  file_size_limit_default_signal disk_full on_error_disable gl_faults render_once
  gl_objects_counted memory_budget_simulated memory_budget_cgroup work_bounds params_file_checks
  float_range small_items stale_temp_files readback_over_2gib)
if(NOT INSITU_SANITIZE)
  # caps the address space with RLIMIT_AS, which AddressSanitizer's shadow memory cannot live with
  list(APPEND INSITU_ROBUST_CASES huge_frame memory_budget_rlimit low_memory_egl_message)
else()
  insitu_left_out("robust.huge_frame robust.memory_budget_rlimit robust.low_memory_egl_message"
                  "their RLIMIT_AS caps leave no room for AddressSanitizer's shadow memory (INSITU_SANITIZE)")
endif()
insitu_test_program(robust gl/test_robust.c ${INSITU_ROBUST_CASES})
if(TARGET test_robust)
  target_link_libraries(test_robust PRIVATE OpenGL::OpenGL)
endif()
insitu_test_program(threads gl/test_threads.c separate_contexts context_moves host_context_kept)
if(TARGET test_threads)
  target_link_libraries(test_threads PRIVATE OpenGL::OpenGL OpenGL::EGL)
endif()

# Soak, reduced: 1000 steps of a small grid + particles scene with a changing particle count;
# RSS at the end within 5% of that at step 100, GL objects not growing (insitu_bench --check).
# The full run is `insitu_bench --scene soak --steps 10000 --csv FILE --check`.
set(INSITU_SOAK_ARGS --scene soak --steps 1000 --check --csv ${CMAKE_CURRENT_BINARY_DIR}/soak_reduced.csv)
if(INSITU_SANITIZE)
  list(APPEND INSITU_SOAK_ARGS --no-rss-check) # ASan's quarantine holds freed memory; LSan checks leaks
endif()
add_test(NAME soak.reduced COMMAND insitu_bench ${INSITU_SOAK_ARGS})
set_tests_properties(soak.reduced PROPERTIES TIMEOUT 600)

# Fuzzers (libFuzzer): only with -DINSITU_FUZZ=ON and clang; tools/ci_extra.sh runs them.
if(INSITU_FUZZ)
  add_subdirectory(fuzz)
endif()

# One valgrind memcheck run of a full grid + particles render (robust.render_once): any
# invalid read or write, use of uninitialised memory or definite/indirect leak fails it.
# tests/valgrind/mesa.supp hides only what happens inside Mesa, llvmpipe and LLVM's JIT
# (its own caches and per-display state, which live until the process ends); see that file.
# GL objects the library leaks are not Mesa's business: the soak counts them.
find_program(INSITU_VALGRIND valgrind)
if(INSITU_VALGRIND AND TARGET test_robust AND NOT INSITU_SANITIZE AND NOT INSITU_FUZZ)
  add_test(NAME valgrind.render
    COMMAND ${INSITU_VALGRIND} --tool=memcheck --error-exitcode=99 --leak-check=full
            --show-leak-kinds=definite,indirect --errors-for-leak-kinds=definite,indirect
            --num-callers=40 --suppressions=${CMAKE_CURRENT_SOURCE_DIR}/valgrind/mesa.supp
            $<TARGET_FILE:test_robust> render_once)
  set_tests_properties(valgrind.render PROPERTIES TIMEOUT 900)
elseif(INSITU_SANITIZE OR INSITU_FUZZ)
  insitu_left_out("valgrind.render" "not run under the sanitizers (INSITU_SANITIZE/INSITU_FUZZ: they check the same)")
elseif(NOT INSITU_VALGRIND)
  insitu_left_out("valgrind.render" "valgrind not found")
endif()
