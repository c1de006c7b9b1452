#include "insitu.h"
int header_c_compiles(void) { return (int)INSITU_OK; }
