/* A small C driver of the qekf coprocessor: the register sequence of driver/src/lib.rs
 * (init, write the inputs, a gated step, the pause, resume, read dx~), using only the
 * generated hdl/qekf_regs.h. */
#ifndef QEKF_STEP_H
#define QEKF_STEP_H
#include <stdint.h>
#include "qekf_regs.h"

enum qekf_status {
    QEKF_OK = 0,
    QEKF_E_NO_DEVICE,     /* ID is not "QEKF" */
    QEKF_E_CONFIG,        /* CONFIG differs from the build the header describes */
    QEKF_E_TIMEOUT,       /* no DONE within the poll budget */
    QEKF_E_NOT_PD,        /* S not positive definite: P is as before the update */
    QEKF_E_SATURATED,     /* results clamped: usable, but the plan does not fit the input */
    QEKF_E_ACC_OVERFLOW,  /* a MAC accumulator overflowed */
    QEKF_E_BUS_MISUSE,    /* the coprocessor flagged a bus misuse */
    QEKF_E_NOT_PAUSED     /* a gated step finished without pausing at the gate */
};

struct qekf_done {
    uint32_t cycles;   /* CYCLES: clocks of the segment */
    uint32_t polls;    /* STATUS reads until DONE */
    uint32_t error;    /* the ERROR word (cleared) */
    int paused;        /* STATUS.PAUSED: stopped at the innovation gate */
};

/* Matrix-memory words: the low W bits of raw are stored; reads are sign-extended. */
void qekf_write_word(uint32_t k, int32_t raw);
int32_t qekf_read_word(uint32_t k);

/* Checks ID and CONFIG, soft-resets the core and clears every flag. */
enum qekf_status qekf_init(void);
/* A whole step over `rows` (QEKF_CTRL_ROWS_IMU or _FULL) rows, symmetric form, with the gate:
 * returns at the pause (done->paused set) with S readable. */
enum qekf_status qekf_step_to_gate(uint32_t rows, struct qekf_done *done);
/* Continues the paused update to its end. */
enum qekf_status qekf_resume(struct qekf_done *done);

#endif /* QEKF_STEP_H */
