/* runner_io.h for the host build: stdout. */
#include <stdio.h>

#include "runner_io.h"

void runner_write(const char *s)
{
    fputs(s, stdout);
    fflush(stdout);
}
