/* The TCU firmware's hardware layer (SPEC section 10): three functions for
 * the bus and the clock, plus two for the non-volatile store that keeps the
 * learned input across a restart.  The application (tcu_app.c) calls
 * nothing else of its platform, so a port to a real MCU implements these
 * five functions on its CAN peripheral, a free-running timer and a flash
 * sector (platform/host: a TCP socket speaking SLCAN and a file;
 * platform/mps2_an386: a UART speaking SLCAN, the CMSDK timer and
 * semihosting files under QEMU). */
#ifndef TCU_HAL_H
#define TCU_HAL_H

#include <stddef.h>
#include <stdint.h>

enum { TCU_FRAME_EXTENDED = 1u, TCU_FRAME_REMOTE = 2u, TCU_FRAME_ERROR = 4u };

/** One classical CAN frame. */
typedef struct tcu_frame {
    uint32_t id;        /* 11-bit (or 29-bit with TCU_FRAME_EXTENDED) identifier */
    uint8_t dlc;        /* 0..8 */
    uint8_t flags;      /* TCU_FRAME_* */
    uint8_t data[8];
} tcu_frame_t;

/** Queue one frame for transmission; 0 on success, < 0 if it was not sent. */
int hal_can_send(const tcu_frame_t *frame);
/** 1 and the oldest received frame in *frame, or 0 when none is waiting (never blocks). */
int hal_can_poll(tcu_frame_t *frame);
/** Monotonic time since reset [us]; never goes back. */
uint64_t hal_time_us(void);

/** Read `n` bytes of non-volatile slot `slot` (0 or 1); 0 on success, < 0 if
 *  the slot is empty or unreadable (the caller checks the content's CRC). */
int nvm_read(unsigned slot, void *buf, size_t n);
/** Write `n` bytes to slot `slot`; 0 on success. */
int nvm_write(unsigned slot, const void *buf, size_t n);

#endif
