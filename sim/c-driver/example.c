/* One step through the coprocessor with made-up inputs in the plan's formats: P0, A~ = I,
 * Q~, H~'s structural non-zeros, R~ = I, nu~; a gated step; at the pause S's lower triangle is
 * read (this example accepts every row: the leave-one-out test is qekf_core::gate, in Rust);
 * resume; dx~ is read. Results are left in the globals below for a debugger. */
#include "qekf_step.h"

int32_t qekf_s[QEKF_MEM_S_LEN];
int32_t qekf_dx[QEKF_MEM_DX_LEN];
struct qekf_done qekf_gate_done, qekf_end_done;
volatile enum qekf_status qekf_result;

static const uint8_t a_row[QEKF_MEM_A_LEN] = QEKF_MEM_A_ROW_INIT;
static const uint8_t a_col[QEKF_MEM_A_LEN] = QEKF_MEM_A_COL_INIT;

/* 2^e in a format with `frac` fraction bits (e + frac within 0..30). */
static int32_t pow2(int e, int frac)
{
    return (int32_t)(1u << (unsigned)(e + frac));
}

static enum qekf_status run(void)
{
    enum qekf_status s;
    uint32_t i;
    if ((s = qekf_init()) != QEKF_OK)
        return s;
    /* P0 = diag(2^-2) (resident: written once). */
    for (i = 0; i < QEKF_N_STATE; i++)
        qekf_write_word(QEKF_MEM_P_BASE + QEKF_MEM_TRI(i, i), pow2(-2, QEKF_MEM_P_FRAC_BITS));
    /* The prediction's inputs. */
    for (i = 0; i < QEKF_MEM_A_LEN; i++)
        qekf_write_word(QEKF_MEM_A_BASE + i, a_row[i] == a_col[i] ? pow2(0, QEKF_MEM_A_FRAC_BITS) : 0);
    for (i = 0; i < QEKF_MEM_Q_LEN; i++)
        qekf_write_word(QEKF_MEM_Q_BASE + i, pow2(-10, QEKF_MEM_Q_FRAC_BITS));
    /* The update's inputs. */
    for (i = 0; i < QEKF_MEM_H_LEN; i++)
        qekf_write_word(QEKF_MEM_H_BASE + i, pow2(-3, QEKF_MEM_H_FRAC_BITS));
    for (i = 0; i < QEKF_MEM_R_LEN; i++)
        qekf_write_word(QEKF_MEM_R_BASE + i, pow2(0, QEKF_MEM_R_FRAC_BITS));
    for (i = 0; i < QEKF_MEM_NU_LEN; i++)
        qekf_write_word(QEKF_MEM_NU_BASE + i, pow2(-4, QEKF_MEM_NU_FRAC_BITS));
    /* Prediction and innovation phase as one segment, up to the gate's pause. */
    s = qekf_step_to_gate(QEKF_CTRL_ROWS_FULL, &qekf_gate_done);
    if (s != QEKF_OK && s != QEKF_E_SATURATED)
        return s;
    for (i = 0; i < QEKF_MEM_S_LEN; i++)
        qekf_s[i] = qekf_read_word(QEKF_MEM_S_BASE + i);
    /* Every row accepted: nothing to patch (an excluded row's M, S and nu words would be
     * written here, qekf_core::program::exclude). */
    s = qekf_resume(&qekf_end_done);
    if (s != QEKF_OK && s != QEKF_E_SATURATED)
        return s;
    for (i = 0; i < QEKF_MEM_DX_LEN; i++)
        qekf_dx[i] = qekf_read_word(QEKF_MEM_DX_BASE + i);
    return s;
}

int main(void)
{
    qekf_result = run();
    return (int)qekf_result;
}
