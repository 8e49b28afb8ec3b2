/* SLCAN (Lawicel) framing of CAN frames on a byte stream (SPEC section 10:
 * how PIL runs carry the TCU's frames over a UART; python-can's `slcan`
 * interface speaks it).  Frames: "tIIIL<data hex>\r" (standard),
 * "TIIIIIIIIL...\r" (extended), "rIIIL\r" (remote).  Adapter commands the
 * host sends ("S6", "O", "C", "V", ...) are answered with "\r". */
#ifndef TCU_SLCAN_H
#define TCU_SLCAN_H

#include <stddef.h>

#include "tcu_hal.h"

enum { SLCAN_LINE_MAX = 32 };

typedef struct slcan_rx {
    char line[SLCAN_LINE_MAX];
    unsigned len;
    unsigned overflow;
} slcan_rx_t;

/** Feed one received byte.  Returns 1 and fills *f when it completed a frame
 *  line, 2 when it completed a command line (the caller answers with "\r"),
 *  0 otherwise (a malformed line is dropped). */
int slcan_feed(slcan_rx_t *rx, char c, tcu_frame_t *f);
/** Format `f` as one SLCAN line (with its "\r") into out (>= 28 bytes); its length. */
size_t slcan_format(const tcu_frame_t *f, char *out);

#endif
