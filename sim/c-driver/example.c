/* One step through the coprocessor with made-up inputs in the plan's formats: P0, A~ = I,
 * Q~, H~'s structural non-zeros, R~ = diag(2^-4), nu~; a gated step; at the pause S's lower triangle is
 * read (this example accepts every row: the leave-one-out test is qekf_core::gate, in Rust);
 * resume; dx~ is read. Results are left in the globals below for a debugger. */
#include "qekf_step.h"
#ifdef QEKF_BRIDGE
#include "qekf_report.h"
#endif

int32_t qekf_s[QEKF_MEM_S_LEN];
int32_t qekf_dx[QEKF_MEM_DX_LEN];
struct qekf_done qekf_gate_done, qekf_end_done;
volatile enum qekf_status qekf_result;

static const uint8_t a_row[QEKF_MEM_A_LEN] = QEKF_MEM_A_ROW_INIT;
static const uint8_t a_col[QEKF_MEM_A_LEN] = QEKF_MEM_A_COL_INIT;
static const uint8_t h_row[QEKF_MEM_H_LEN] = QEKF_MEM_H_ROW_INIT;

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
        qekf_write_word(QEKF_MEM_H_BASE + i, pow2(-3, h_row[i] < QEKF_MEM_H_IMU_ROWS ? QEKF_MEM_H_FRAC_BITS : QEKF_MEM_H_CAM_FRAC_BITS));
    for (i = 0; i < QEKF_MEM_R_LEN; i++)
        qekf_write_word(QEKF_MEM_R_BASE + i, pow2(-4, QEKF_MEM_R_FRAC_BITS));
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

#ifdef QEKF_BRIDGE
/* "name,v0,v1,..." with decimal integers, one line. */
static char line[1600];

static char *put_int(char *p, int64_t v)
{
    char digits[24];
    int n = 0;
    uint64_t u = v < 0 ? (uint64_t)(-(v + 1)) + 1u : (uint64_t)v;
    if (v < 0)
        *p++ = '-';
    do {
        digits[n++] = (char)('0' + (int)(u % 10u));
        u /= 10u;
    } while (u != 0u);
    while (n > 0)
        *p++ = digits[--n];
    return p;
}

static void report(const char *name, const int32_t *v, uint32_t n)
{
    char *p = line;
    while (*name)
        *p++ = *name++;
    for (uint32_t i = 0; i < n; i++) {
        *p++ = ',';
        p = put_int(p, v[i]);
    }
    *p = 0;
    qekf_report(line);
}

/* Under QEMU with the bridge: run the step, print S, dx~, the CYCLES of both segments and the
 * status, and exit (status 0 only if the step succeeded). */
int main(void)
{
    int32_t done[4];
    if (!qekf_bridge_open())
        qekf_exit(0);
    qekf_result = run();
    report("s", qekf_s, QEKF_MEM_S_LEN);
    report("dx", qekf_dx, QEKF_MEM_DX_LEN);
    done[0] = (int32_t)qekf_gate_done.cycles;
    done[1] = (int32_t)qekf_end_done.cycles;
    done[2] = (int32_t)qekf_gate_done.paused;
    done[3] = (int32_t)qekf_result;
    report("done", done, 4);
    qekf_exit(qekf_result == QEKF_OK);
}
#else
int main(void)
{
    qekf_result = run();
    return (int)qekf_result;
}
#endif
