/* One text line with the application's state and counters, for the
 * platform's console (host: stderr; target: semihosting). */
#ifndef TCU_REPORT_H
#define TCU_REPORT_H

#include <stddef.h>

#include "tcu_app.h"

/** Write "tcu state=... trial=... " into out (>= 512 bytes); returns its length. */
size_t tcu_report(const tcu_app_t *app, char *out);

#endif
