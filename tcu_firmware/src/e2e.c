/* E2E protection and receive supervision (see e2e.h). */
#include "e2e.h"

#include "clutch.h"
#include "clutch_e2e.h"

uint8_t e2e_crc8(const uint8_t *data, unsigned n)
{
    /* bitwise CRC-8/AUTOSAR: 8 shifts per byte, no table (256 bytes of flash
     * saved; ~100 instructions per byte, 4 frames per tick) */
    uint8_t crc = 0xFFu;
    unsigned i, b;
    for (i = 0; i < n; i++) {
        crc ^= data[i];
        for (b = 0; b < 8; b++) crc = (uint8_t)((crc & 0x80u) ? (uint8_t)(crc << 1) ^ 0x2Fu : (uint8_t)(crc << 1));
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t e2e_crc(uint16_t data_id, const uint8_t *payload, unsigned len, unsigned crc_byte)
{
    uint8_t buf[10];
    unsigned i, n = 0;
    buf[n++] = (uint8_t)(data_id & 0xFFu);
    buf[n++] = (uint8_t)(data_id >> 8);
    for (i = 0; i < len && i < 8; i++)
        if (i != crc_byte) buf[n++] = payload[i];
    return e2e_crc8(buf, n);
}

void e2e_sup_init(e2e_sup_t *s, uint8_t max_counter_step, uint32_t timeout_us)
{
    s->max_counter_step = max_counter_step;
    s->invalid_after = 3;
    s->valid_after = 3;
    s->state = E2E_NO_DATA;
    s->bad_run = s->good_run = 0;
    s->has_ok = s->last_ok = s->has_rx = s->last_rx = 0;
    s->reason = E2E_OK;
    s->refused = 0;
    s->timeout_us = timeout_us;
    s->deadline_us = 0;
}

void e2e_sup_restart(e2e_sup_t *s, uint64_t now_us)
{
    s->state = E2E_NO_DATA;
    s->reason = E2E_OK;
    s->bad_run = s->good_run = 0;
    s->deadline_us = s->timeout_us ? now_us + s->timeout_us : 0;
}

int e2e_sup_check(e2e_sup_t *s, int v, int has_counter, uint8_t counter, uint64_t now_us)
{
    if (v == E2E_OK && has_counter && s->has_ok) {
        unsigned step = (unsigned)(counter - s->last_ok) & 15u;
        if (step < 1u || step > s->max_counter_step) {
            /* two in sequence after a jump: the sender restarted, follow it */
            if (!(s->has_rx && ((unsigned)(counter - s->last_rx) & 15u) == 1u && s->last_rx != s->last_ok))
                v = step == 0 ? E2E_COUNTER_REPEATED : E2E_COUNTER_JUMP;
        }
    }
    if (has_counter && (v == E2E_OK || v == E2E_COUNTER_REPEATED || v == E2E_COUNTER_JUMP)) {
        s->has_rx = 1;
        s->last_rx = counter;
        if (v == E2E_OK) {
            s->has_ok = 1;
            s->last_ok = counter;
        }
    }
    if (v != E2E_OK) {
        s->refused++;
        s->good_run = 0;
        if (s->bad_run < 255u) s->bad_run++;
        if (s->bad_run >= s->invalid_after) {
            s->state = E2E_INVALID;
            s->reason = (uint8_t)v;
        }
        return v;
    }
    s->bad_run = 0;
    if (s->good_run < 255u) s->good_run++;
    if (s->deadline_us) s->deadline_us = now_us + s->timeout_us;
    if (s->state == E2E_NO_DATA || (s->state == E2E_INVALID && s->good_run >= s->valid_after)) {
        s->state = E2E_VALID;
        s->reason = E2E_OK;
    }
    return E2E_OK;
}

int e2e_sup_poll(e2e_sup_t *s, uint64_t now_us)
{
    if (s->deadline_us && now_us > s->deadline_us && s->state != E2E_INVALID) {
        s->state = E2E_INVALID;
        s->reason = E2E_VERDICTS;
    }
    return s->state;
}

/* ---- frame-level checks, per message of the DBC ---------------------------------- */

static int crc_ok(const tcu_frame_t *f, uint16_t data_id)
{
    return e2e_crc(data_id, f->data, f->dlc, 0) == f->data[0];
}

int e2e_frame_verdict(const tcu_frame_t *f, uint8_t *counter)
{
    *counter = 0;
    if (f->flags & (TCU_FRAME_EXTENDED | TCU_FRAME_ERROR)) return E2E_NOT_OURS;
    switch (f->id) {
    case CLUTCH_ECU_CLUTCH_MEAS_FRAME_ID: {
        struct clutch_ecu_clutch_meas_t m;
        if (f->flags & TCU_FRAME_REMOTE) return E2E_REMOTE;
        if (f->dlc != CLUTCH_ECU_CLUTCH_MEAS_LENGTH) return E2E_BAD_DLC;
        if (!crc_ok(f, TCU_E2E_ID_MEAS)) return E2E_BAD_CRC;
        clutch_ecu_clutch_meas_unpack(&m, f->data, f->dlc);
        *counter = m.clutch_meas_counter;
        if (!clutch_ecu_clutch_meas_clutch_meas_torque_is_in_range(m.clutch_meas_torque)
            || !clutch_ecu_clutch_meas_clutch_meas_tick_is_in_range(m.clutch_meas_tick))
            return E2E_OUT_OF_RANGE;
        return E2E_OK;
    }
    case CLUTCH_ECU_STATUS_FRAME_ID: {
        struct clutch_ecu_status_t m;
        if (f->flags & TCU_FRAME_REMOTE) return E2E_REMOTE;
        if (f->dlc != CLUTCH_ECU_STATUS_LENGTH) return E2E_BAD_DLC;
        if (!crc_ok(f, TCU_E2E_ID_STATUS)) return E2E_BAD_CRC;
        clutch_ecu_status_unpack(&m, f->data, f->dlc);
        *counter = m.status_counter;
        if (!clutch_ecu_status_status_state_is_in_range(m.status_state)
            || !clutch_ecu_status_status_trial_is_in_range(m.status_trial)
            || !clutch_ecu_status_status_fault_is_in_range(m.status_fault)
            || !clutch_ecu_status_status_deadline_misses_is_in_range(m.status_deadline_misses)
            || !clutch_ecu_status_status_rejected_cmds_is_in_range(m.status_rejected_cmds))
            return E2E_OUT_OF_RANGE;
        return E2E_OK;
    }
    case CLUTCH_ECU_BENCH_TRUTH_FRAME_ID: {
        struct clutch_ecu_bench_truth_t m;
        if (f->flags & TCU_FRAME_REMOTE) return E2E_REMOTE;
        if (f->dlc != CLUTCH_ECU_BENCH_TRUTH_LENGTH) return E2E_BAD_DLC;
        clutch_ecu_bench_truth_unpack(&m, f->data, f->dlc);
        if (!clutch_ecu_bench_truth_bench_torque_true_is_in_range(m.bench_torque_true)
            || !clutch_ecu_bench_truth_bench_piston_pos_is_in_range(m.bench_piston_pos)
            || !clutch_ecu_bench_truth_bench_tick_is_in_range(m.bench_tick))
            return E2E_OUT_OF_RANGE;
        return E2E_OK;
    }
    case CLUTCH_TCU_CLUTCH_CMD_FRAME_ID: {
        struct clutch_tcu_clutch_cmd_t m;
        if (f->flags & TCU_FRAME_REMOTE) return E2E_REMOTE;
        if (f->dlc != CLUTCH_TCU_CLUTCH_CMD_LENGTH) return E2E_BAD_DLC;
        if (!crc_ok(f, TCU_E2E_ID_CMD)) return E2E_BAD_CRC;
        clutch_tcu_clutch_cmd_unpack(&m, f->data, f->dlc);
        *counter = m.clutch_cmd_counter;
        if (!clutch_tcu_clutch_cmd_clutch_cmd_current_is_in_range(m.clutch_cmd_current)
            || !clutch_tcu_clutch_cmd_clutch_cmd_tick_is_in_range(m.clutch_cmd_tick))
            return E2E_OUT_OF_RANGE;
        return E2E_OK;
    }
    case CLUTCH_TCU_TRIAL_CTRL_FRAME_ID: {
        struct clutch_tcu_trial_ctrl_t m;
        if (f->flags & TCU_FRAME_REMOTE) return E2E_REMOTE;
        if (f->dlc != CLUTCH_TCU_TRIAL_CTRL_LENGTH) return E2E_BAD_DLC;
        if (!crc_ok(f, TCU_E2E_ID_CTRL)) return E2E_BAD_CRC;
        clutch_tcu_trial_ctrl_unpack(&m, f->data, f->dlc);
        *counter = m.trial_ctrl_counter;
        if (!clutch_tcu_trial_ctrl_trial_ctrl_request_is_in_range(m.trial_ctrl_request)
            || !clutch_tcu_trial_ctrl_trial_ctrl_trial_is_in_range(m.trial_ctrl_trial)
            || !clutch_tcu_trial_ctrl_trial_ctrl_ticks_is_in_range(m.trial_ctrl_ticks))
            return E2E_OUT_OF_RANGE;
        return E2E_OK;
    }
    default:
        return E2E_NOT_OURS;
    }
}
