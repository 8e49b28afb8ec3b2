/* Conversions between the frames' raw values and the kernels' Q-formats,
 * exactly as the host's codec and quantiser do them (see tcu_app.h). */
#include "tcu_app.h"

uint16_t tcu_current_raw(int32_t u)
{
    int64_t r;
    if (u <= 0) return 0;
    r = ((int64_t)u * 10 + 32768) >> 16;    /* floor(u / 2^16 / 0.1 + 0.5) */
    return (uint16_t)(r > 12000 ? 12000 : r);
}

static int64_t floor_div(int64_t a, int64_t b)
{
    int64_t q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

int32_t tcu_torque_q(int32_t raw, int q)
{
    /* floor(raw 0.05 2^q + 0.5) = floor((raw 2^q + 10) / 20), exactly */
    return (int32_t)floor_div((int64_t)raw * ((int64_t)1 << q) + 10, 20);
}

