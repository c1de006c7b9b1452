#include "insitu.h"
int header_cxx_compiles() { insitu_desc d = {}; return (int)INSITU_OK + (d.params_path ? 1 : 0); }
