/* The float32 model tables of the norm-optimal law, packed in flash and
 * unpacked into RAM once at start (bit for bit: the packing is lossless).
 *
 * Each table is a stream of codes, one per node j, of the residual
 * r = bits(t_j) - bits(p_j) (int32 bit patterns) against the third-order
 * extrapolation p_j = (3 t_{j-1} - 3 t_{j-2}) + t_{j-3} in float32
 * (p_j = 0 for j < 3):
 *   0xxxxxxx                  r in [-64, 63]           (1 byte)
 *   10xxxxxx x8               r in [-8192, 8191]        (2 bytes)
 *   110xxxxx x8 x8            r in [-2^20, 2^20 - 1]    (3 bytes)
 *   11100000 b8 b8 b8 b8      bits(t_j) itself, big-endian (5 bytes)
 * Written by clutch_ilc.tcu.calibration.pack_f32_table; the five smooth tables
 * of 1024 nodes take about 7.8 KiB instead of 20 KiB. */
#ifndef TCU_F32_PACK_H
#define TCU_F32_PACK_H

#include <stddef.h>
#include <stdint.h>

/** Unpack n floats from p (len bytes) into out; the bytes used, or 0 if the
 *  stream is malformed or shorter than n codes. */
size_t tcu_unpack_f32(const uint8_t *p, size_t len, float *out, size_t n);

#endif
