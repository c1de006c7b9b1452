# points/ on the CPU alone (no EGL): the plan the renderer uploads (slots, coincidence, the
# update-or-rebuild choice, point words).
insitu_test_program(points points/test_points.c
  policy_picks_by_estimate rebuild_reprobe slots_follow_ids coincident_merged point_words_layout)
