/* Host-only entry points of the firmware's receive path, for the
 * comparisons with can_bridge (tests/tcu_firmware/test_e2e_c.py, via ctypes):
 * the same per-message supervisors the application keeps, fed a stream of
 * frames, one verdict per frame. */
#include <string.h>

#include "clutch.h"
#include "e2e.h"
#include "slcan.h"

int probe_e2e_crc(unsigned data_id, const uint8_t *payload, unsigned len, unsigned crc_byte);
int probe_crc8(const uint8_t *data, unsigned n);
void probe_run(const uint32_t *ids, const uint8_t *flags, const uint8_t *dlcs, const uint8_t *data, int n,
               int8_t *verdicts);
int probe_slcan(const char *text, unsigned len, uint32_t *ids, uint8_t *flags, uint8_t *dlcs, uint8_t *data,
                int max);
int probe_slcan_format(uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data, char *out);

int probe_e2e_crc(unsigned data_id, const uint8_t *payload, unsigned len, unsigned crc_byte)
{
    return e2e_crc((uint16_t)data_id, payload, len, crc_byte);
}

int probe_crc8(const uint8_t *data, unsigned n) { return e2e_crc8(data, n); }

void probe_run(const uint32_t *ids, const uint8_t *flags, const uint8_t *dlcs, const uint8_t *data, int n,
               int8_t *verdicts)
{
    e2e_sup_t meas, status, bench;
    int i;
    e2e_sup_init(&meas, 2, 0);
    e2e_sup_init(&status, 15, 0);
    e2e_sup_init(&bench, 15, 0);
    for (i = 0; i < n; i++) {
        tcu_frame_t f;
        uint8_t counter;
        int v;
        f.id = ids[i];
        f.flags = flags[i];
        f.dlc = dlcs[i];
        memcpy(f.data, data + 8 * i, 8);
        v = e2e_frame_verdict(&f, &counter);
        if (v != E2E_NOT_OURS) {
            if (f.id == CLUTCH_ECU_CLUTCH_MEAS_FRAME_ID) v = e2e_sup_check(&meas, v, 1, counter, 0);
            else if (f.id == CLUTCH_ECU_STATUS_FRAME_ID) v = e2e_sup_check(&status, v, 1, counter, 0);
            else if (f.id == CLUTCH_ECU_BENCH_TRUTH_FRAME_ID) v = e2e_sup_check(&bench, v, 0, 0, 0);
            else v = E2E_NOT_OURS;  /* the TCU's own messages: not received by it */
        }
        verdicts[i] = (int8_t)v;
    }
}

int probe_slcan(const char *text, unsigned len, uint32_t *ids, uint8_t *flags, uint8_t *dlcs, uint8_t *data,
                int max)
{
    slcan_rx_t rx;
    unsigned i;
    int n = 0;
    memset(&rx, 0, sizeof rx);
    for (i = 0; i < len && n < max; i++) {
        tcu_frame_t f;
        if (slcan_feed(&rx, text[i], &f) == 1) {
            ids[n] = f.id;
            flags[n] = f.flags;
            dlcs[n] = f.dlc;
            memcpy(data + 8 * n, f.data, 8);
            n++;
        }
    }
    return n;
}

int probe_slcan_format(uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data, char *out)
{
    tcu_frame_t f;
    f.id = id;
    f.flags = flags;
    f.dlc = dlc;
    memcpy(f.data, data, 8);
    return (int)slcan_format(&f, out);
}
