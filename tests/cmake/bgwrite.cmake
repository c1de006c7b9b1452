# [output] write = background (issue 26 item 5): the writer thread, its queue, errors at the
# next call, destroy, disk full and file size limit on the writer thread, a kill with frames
# queued, fork, signals, the memory budget, the params keys. The soak's background form is
# soak.background below.
insitu_test_program(bgwrite api/test_bgwrite.c frames_match_foreground queue_full_waits
  destroy_finishes_queue error_next_call error_disable file_size_limit disk_full killed_mid_queue
  fork_child thread_blocks_signals memory_budget_counts_queue params_checked)

# The soak, reduced, with write = background: the same checks (RSS, GL objects, every step
# succeeded) and every frame written by the writer thread.
set(INSITU_SOAK_BG_ARGS --scene soak --steps 1000 --check --csv ${CMAKE_CURRENT_BINARY_DIR}/soak_background.csv
  --write background)
if(INSITU_SANITIZE)
  list(APPEND INSITU_SOAK_BG_ARGS --no-rss-check)
endif()
add_test(NAME soak.background COMMAND insitu_bench ${INSITU_SOAK_BG_ARGS})
set_tests_properties(soak.background PROPERTIES TIMEOUT 600)

# The blast example with write = background: every frame there, no temporary file left, once
# the program has returned (insitu_destroy finished the queue).
if(TARGET insitu_example_blast)
  add_test(NAME example.blast_background COMMAND ${CMAKE_COMMAND}
    -DEXE=$<TARGET_FILE:insitu_example_blast> -DWORK=${CMAKE_CURRENT_BINARY_DIR}/example_blast_background
    -DPARAMS=${PROJECT_SOURCE_DIR}/examples/blast/blast_test_background.ini
    -P ${CMAKE_CURRENT_SOURCE_DIR}/api/run_example.cmake)
  set_tests_properties(example.blast_background PROPERTIES TIMEOUT 600)
endif()
