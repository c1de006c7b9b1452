# The octree build (issue 4's build speed work): the tuned build against a plain reference
# build, node word for node word and entry for entry, with the AVX-512 pass (where the CPU has
# it), the AVX2 one and the scalar one.
insitu_test_program(octree_build octree/test_octree_build.c matches_reference avx2_matches_reference
                    scalar_matches_reference)
