/* Unpacking of the float32 tables (format in f32_pack.h). */
#include "f32_pack.h"

#include <string.h>

size_t tcu_unpack_f32(const uint8_t *p, size_t len, float *out, size_t n)
{
    size_t i = 0, j;
    for (j = 0; j < n; j++) {
        uint32_t bits, pb;
        int32_t r;
        float pred = 0.0f;
        uint8_t c;
        if (i >= len) return 0;
        c = p[i];
        if (j >= 3) pred = (3.0f * out[j - 1] - 3.0f * out[j - 2]) + out[j - 3];
        memcpy(&pb, &pred, sizeof pb);
        if (c < 0x80u) {
            r = (int32_t)(c & 0x7Fu) - ((c & 0x40u) ? 0x80 : 0);
            i += 1;
        } else if (c < 0xC0u) {
            if (i + 2 > len) return 0;
            r = (int32_t)(((uint32_t)(c & 0x3Fu) << 8) | p[i + 1]);
            r -= (r & 0x2000) ? 0x4000 : 0;
            i += 2;
        } else if (c < 0xE0u) {
            if (i + 3 > len) return 0;
            r = (int32_t)(((uint32_t)(c & 0x1Fu) << 16) | ((uint32_t)p[i + 1] << 8) | p[i + 2]);
            r -= (r & 0x100000) ? 0x200000 : 0;
            i += 3;
        } else if (c == 0xE0u) {
            if (i + 5 > len) return 0;
            bits = ((uint32_t)p[i + 1] << 24) | ((uint32_t)p[i + 2] << 16) | ((uint32_t)p[i + 3] << 8) | p[i + 4];
            memcpy(&out[j], &bits, sizeof bits);
            i += 5;
            continue;
        } else {
            return 0;
        }
        if (j < 3) return 0;    /* the first three nodes are stored whole */
        bits = pb + (uint32_t)r;    /* mod 2^32: the int32 sum, which is bits(t_j) */
        memcpy(&out[j], &bits, sizeof bits);
    }
    return i;
}
