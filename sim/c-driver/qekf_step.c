/* The example driver: the register sequence of driver/src/lib.rs, from hdl/qekf_regs.h only. */
#include "qekf_step.h"
#include "qekf_bus.h"

/* STATUS polls before a command counts as timed out, and the back-off between polls. */
#define QEKF_POLL_BUDGET 100000u
#define QEKF_BACKOFF_MIN 8u
#define QEKF_BACKOFF_MAX 1024u

/* CTRL's stored configuration (RW fields); the strobes read as 0. */
#define QEKF_CTRL_CONFIG_MASK \
    (QEKF_CTRL_ROWS_MASK | QEKF_CTRL_UPDATE_FORM_MASK | QEKF_CTRL_IRQ_EN_MASK | QEKF_CTRL_GATE_EN_MASK)

void qekf_write_word(uint32_t k, int32_t raw)
{
    qekf_bus_write(QEKF_MEM_WORD_OFFSET(k), (uint32_t)raw);
}

int32_t qekf_read_word(uint32_t k)
{
    return (int32_t)qekf_bus_read(QEKF_MEM_WORD_OFFSET(k));
}

enum qekf_status qekf_init(void)
{
    if (qekf_bus_read(QEKF_ID_OFFSET) != QEKF_ID_RESET)
        return QEKF_E_NO_DEVICE;
    if (qekf_bus_read(QEKF_CONFIG_OFFSET) != QEKF_CONFIG_RESET)
        return QEKF_E_CONFIG;
    qekf_bus_write(QEKF_CTRL_OFFSET, QEKF_CTRL_SOFT_RESET_MASK);
    qekf_bus_write(QEKF_ERROR_OFFSET, 0xFFFFFFFFu);
    qekf_bus_write(QEKF_STATUS_OFFSET, QEKF_STATUS_DONE_MASK);
    return QEKF_OK;
}

/* Waits without flooding the bus: between STATUS reads a delay that doubles up to
 * QEKF_BACKOFF_MAX iterations (no bus traffic), then turns the sticky flags into a status and
 * clears them, as Driver::wait does. */
static enum qekf_status qekf_wait(struct qekf_done *done)
{
    uint32_t polls = 0, delay = QEKF_BACKOFF_MIN, st, err;
    volatile uint32_t spin;
    for (;;) {
        st = qekf_bus_read(QEKF_STATUS_OFFSET);
        polls++;
        if ((st & QEKF_STATUS_DONE_MASK) && !(st & QEKF_STATUS_BUSY_MASK))
            break;
        if (polls >= QEKF_POLL_BUDGET)
            return QEKF_E_TIMEOUT;
        for (spin = 0; spin < delay; spin++)
            ;
        if (delay < QEKF_BACKOFF_MAX)
            delay *= 2u;
    }
    done->paused = (st & QEKF_STATUS_PAUSED_MASK) != 0;
    done->polls = polls;
    qekf_bus_write(QEKF_STATUS_OFFSET, QEKF_STATUS_DONE_MASK);
    done->cycles = qekf_bus_read(QEKF_CYCLES_OFFSET);
    err = qekf_bus_read(QEKF_ERROR_OFFSET);
    done->error = err;
    if (err != 0u)
        qekf_bus_write(QEKF_ERROR_OFFSET, err);
    if (err & QEKF_ERROR_BUS_MISUSE_MASK)
        return QEKF_E_BUS_MISUSE;
    if (err & QEKF_ERROR_NOT_PD_MASK)
        return QEKF_E_NOT_PD;
    if (err & QEKF_ERROR_ACC_OVERFLOW_MASK)
        return QEKF_E_ACC_OVERFLOW;
    if (err & QEKF_ERROR_SATURATED_MASK)
        return QEKF_E_SATURATED;
    return QEKF_OK;
}

enum qekf_status qekf_step_to_gate(uint32_t rows, struct qekf_done *done)
{
    enum qekf_status s;
    uint32_t cfg;
    if (rows != QEKF_CTRL_ROWS_IMU && rows != QEKF_CTRL_ROWS_FULL)
        return QEKF_E_BUS_MISUSE;
    cfg = (rows << QEKF_CTRL_ROWS_SHIFT) | (QEKF_CTRL_UPDATE_FORM_SYMMETRIC << QEKF_CTRL_UPDATE_FORM_SHIFT)
        | QEKF_CTRL_GATE_EN_MASK;
    /* The configuration first, then the same word with the start strobe. */
    qekf_bus_write(QEKF_CTRL_OFFSET, cfg);
    qekf_bus_write(QEKF_CTRL_OFFSET, cfg | QEKF_CTRL_START_STEP_MASK);
    s = qekf_wait(done);
    /* A saturation is reported, but the command is paused all the same. */
    if (s != QEKF_E_TIMEOUT && !done->paused)
        return QEKF_E_NOT_PAUSED;
    return s;
}

enum qekf_status qekf_resume(struct qekf_done *done)
{
    uint32_t cfg = qekf_bus_read(QEKF_CTRL_OFFSET) & QEKF_CTRL_CONFIG_MASK;
    qekf_bus_write(QEKF_CTRL_OFFSET, cfg | QEKF_CTRL_RESUME_MASK);
    return qekf_wait(done);
}
