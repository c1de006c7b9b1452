# What a new user trips over (issue 26, items 1-4): ids kept inside the simulation's own
# particle structs (strided, 32- and 64-bit, signed and unsigned).
insitu_test_program(ids api/test_ids.c strided_matched duplicate_named bad_arguments)
