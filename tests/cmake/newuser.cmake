# What a new user trips over (issue 26, items 1-4): ids kept inside the simulation's own
# particle structs (strided, 32- and 64-bit, signed and unsigned).
insitu_test_program(ids api/test_ids.c strided_matched duplicate_named bad_arguments)

# The gallery at the README's top (docs/gallery/, made by tools/gallery.sh): every picture the
# script makes is there and shown, and nothing else is.
add_test(NAME docs.gallery COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR}
         -P ${PROJECT_SOURCE_DIR}/tests/api/gallery_check.cmake)
set_tests_properties(docs.gallery PROPERTIES TIMEOUT 60)
