/* SLCAN framing (see slcan.h). */
#include "slcan.h"

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

static int parse_hex(const char *s, unsigned n, uint32_t *out)
{
    uint32_t v = 0;
    unsigned i;
    for (i = 0; i < n; i++) {
        int h = hexval(s[i]);
        if (h < 0) return -1;
        v = (v << 4) | (uint32_t)h;
    }
    *out = v;
    return 0;
}

static int parse_frame(const char *l, unsigned len, tcu_frame_t *f)
{
    unsigned idlen, i;
    uint32_t v;
    f->flags = 0;
    switch (l[0]) {
    case 't': idlen = 3; break;
    case 'r': idlen = 3; f->flags = TCU_FRAME_REMOTE; break;
    case 'T': idlen = 8; f->flags = TCU_FRAME_EXTENDED; break;
    case 'R': idlen = 8; f->flags = TCU_FRAME_EXTENDED | TCU_FRAME_REMOTE; break;
    default: return 0;
    }
    if (len < 2 + idlen || parse_hex(l + 1, idlen, &f->id) != 0) return 0;
    if (parse_hex(l + 1 + idlen, 1, &v) != 0 || v > 8) return 0;
    f->dlc = (uint8_t)v;
    if (f->flags & TCU_FRAME_REMOTE) return len == 2 + idlen;
    if (len != 2 + idlen + 2u * f->dlc) return 0;
    for (i = 0; i < f->dlc; i++) {
        if (parse_hex(l + 2 + idlen + 2 * i, 2, &v) != 0) return 0;
        f->data[i] = (uint8_t)v;
    }
    return 1;
}

int slcan_feed(slcan_rx_t *rx, char c, tcu_frame_t *f)
{
    if (c == '\r' || c == '\n') {
        int r = 0;
        if (!rx->overflow && rx->len > 0) {
            char k = rx->line[0];
            if (k == 't' || k == 'T' || k == 'r' || k == 'R')
                r = parse_frame(rx->line, rx->len, f);   /* 0: a malformed frame, dropped */
            else
                r = 2;
        }
        rx->len = 0;
        rx->overflow = 0;
        return r;
    }
    if (rx->len >= SLCAN_LINE_MAX) {
        rx->overflow = 1;
        return 0;
    }
    rx->line[rx->len++] = c;
    return 0;
}

size_t slcan_format(const tcu_frame_t *f, char *out)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t n = 0;
    unsigned idlen = (f->flags & TCU_FRAME_EXTENDED) ? 8u : 3u, i;
    out[n++] = (f->flags & TCU_FRAME_EXTENDED) ? 'T' : 't';
    for (i = idlen; i-- > 0;) out[n++] = hex[(f->id >> (4 * i)) & 15u];
    out[n++] = (char)('0' + (f->dlc > 8 ? 8 : f->dlc));
    for (i = 0; i < f->dlc && i < 8; i++) {
        out[n++] = hex[f->data[i] >> 4];
        out[n++] = hex[f->data[i] & 15u];
    }
    out[n++] = '\r';
    return n;
}
