/* fortran_layout.c -- sizes of insitu.h's structs, for test_fortran_api.f90 to compare its
 * bind(C) types against (a field missing or out of place changes the size or an offset). */
#include <insitu.h>

#include <stddef.h>

size_t insitu_test_sizeof(int which)
{
    switch (which) {
    case 0: return sizeof(insitu_desc);
    case 1: return sizeof(insitu_grid);
    case 2: return sizeof(insitu_attribute);
    case 3: return sizeof(insitu_particles);
    case 4: return sizeof(insitu_step_stats);
    case 5: return offsetof(insitu_particles, constant_radius);
    case 6: return offsetof(insitu_step_stats, render_ms);
    case 7: return offsetof(insitu_grid, values);
    case 8: return offsetof(insitu_particles, ids_dtype);
    default: return 0;
    }
}
