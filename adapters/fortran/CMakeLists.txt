# placeholder until the Fortran adapter lands
