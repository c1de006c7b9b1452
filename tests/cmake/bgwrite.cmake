# [output] write = background (issue 26 item 5): the writer thread, its queue, errors at the
# next call, destroy, disk full and file size limit on the writer thread, a kill with frames
# queued, fork, signals, the memory budget, the params keys. The soak's background form is
# soak.background below.
insitu_test_program(bgwrite api/test_bgwrite.c frames_match_foreground queue_full_waits
  destroy_finishes_queue error_next_call error_disable file_size_limit disk_full killed_mid_queue
  fork_child thread_blocks_signals memory_budget_counts_queue params_checked)
