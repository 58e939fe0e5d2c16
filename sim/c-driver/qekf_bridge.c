/* The bus under QEMU (make BUS=bridge): every qekf_bus_read/qekf_bus_write is a request of the
 * cosimulation bridge (hdl/qekf_bridge.h, generated from qekf_core::bridge) written by
 * semihosting to a host FIFO and answered on another by the host that owns the simulated
 * coprocessor (qekf::cosim, as for the Rust firmware). Each request carries SysTick stamps, so
 * the host clocks the coprocessor while the M3 computes or spins between polls.
 * Also the example's report: qekf_report (a line on the host's stdout) and qekf_exit. */
#include "qekf_bridge.h"
#include "qekf_bus.h"
#include "qekf_report.h"

#define SYS_OPEN 0x01u
#define SYS_WRITE 0x05u
#define SYS_READ 0x06u
#define SYS_EXIT 0x18u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define ADP_STOPPED_RUN_TIME_ERROR 0x20023u
#define OPEN_RB 1u
#define OPEN_WB 5u

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_RELOAD 0x00FFFFFFu

static uint32_t semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static int32_t req_fd = -1, rsp_fd = -1;
static uint64_t last_out;
static uint32_t wraps, last_cvr;

/* Ticks since start-up: SysTick counts down from its reload; a wrap is noticed when the
 * counter reads higher than last time (the example runs far less than a wrap between calls). */
static uint64_t ticks(void)
{
    uint32_t cvr = SYST_CVR;
    if (cvr > last_cvr)
        wraps++;
    last_cvr = cvr;
    return ((uint64_t)wraps << 24) | (uint64_t)(SYST_RELOAD - cvr);
}

static void put32(uint8_t *b, uint32_t v)
{
    b[0] = (uint8_t)v;
    b[1] = (uint8_t)(v >> 8);
    b[2] = (uint8_t)(v >> 16);
    b[3] = (uint8_t)(v >> 24);
}

static uint32_t get32(const uint8_t *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

static int32_t open_fifo(const char *name, uint32_t len, uint32_t mode)
{
    uint32_t args[3] = { (uint32_t)(uintptr_t)name, mode, len };
    return (int32_t)semihost(SYS_OPEN, args);
}

/* One request and its response; a failure ends the program (there is no bus without it). */
static uint32_t call(uint32_t kind, uint32_t offset, uint32_t value)
{
    uint8_t req[QEKF_BRIDGE_REQUEST_BYTES], rsp[QEKF_BRIDGE_RESPONSE_BYTES];
    uint32_t args[3], got = 0;
    uint64_t t_in = ticks();
    put32(req + QEKF_BRIDGE_REQ_KIND_AT, kind);
    put32(req + QEKF_BRIDGE_REQ_OFFSET_AT, offset);
    put32(req + QEKF_BRIDGE_REQ_VALUE_AT, value);
    put32(req + QEKF_BRIDGE_REQ_T_IN_AT, (uint32_t)t_in);
    put32(req + QEKF_BRIDGE_REQ_T_IN_AT + 4u, (uint32_t)(t_in >> 32));
    put32(req + QEKF_BRIDGE_REQ_T_PREV_OUT_AT, (uint32_t)last_out);
    put32(req + QEKF_BRIDGE_REQ_T_PREV_OUT_AT + 4u, (uint32_t)(last_out >> 32));
    args[0] = (uint32_t)req_fd;
    args[1] = (uint32_t)(uintptr_t)req;
    args[2] = QEKF_BRIDGE_REQUEST_BYTES;
    if (semihost(SYS_WRITE, args) != 0u)
        qekf_exit(0);
    while (got < QEKF_BRIDGE_RESPONSE_BYTES) {
        uint32_t want = QEKF_BRIDGE_RESPONSE_BYTES - got, left;
        args[0] = (uint32_t)rsp_fd;
        args[1] = (uint32_t)(uintptr_t)(rsp + got);
        args[2] = want;
        left = semihost(SYS_READ, args);
        if (left >= want)
            qekf_exit(0);
        got += want - left;
    }
    last_out = ticks();
    if (get32(rsp + QEKF_BRIDGE_RSP_STATUS_AT) != QEKF_BRIDGE_STATUS_OK) {
        qekf_report("error: the bridge answered with an error status");
        qekf_exit(0);
    }
    return get32(rsp + QEKF_BRIDGE_RSP_DATA_AT);
}

int qekf_bridge_open(void)
{
    SYST_RVR = SYST_RELOAD;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
    last_cvr = SYST_CVR;
    req_fd = open_fifo(QEKF_BRIDGE_REQUEST_FIFO, sizeof QEKF_BRIDGE_REQUEST_FIFO - 1u, OPEN_WB);
    rsp_fd = open_fifo(QEKF_BRIDGE_RESPONSE_FIFO, sizeof QEKF_BRIDGE_RESPONSE_FIFO - 1u, OPEN_RB);
    if (req_fd < 0 || rsp_fd < 0)
        return 0;
    last_out = ticks();
    /* The icount shift QEMU runs with (7: exact counts, as the Rust firmware checks). */
    if (call(QEKF_BRIDGE_KIND_HELLO, 7u, QEKF_BRIDGE_VERSION) != QEKF_BRIDGE_VERSION)
        return 0;
    (void)call(QEKF_BRIDGE_KIND_CALIBRATE, 0u, 0u);
    (void)call(QEKF_BRIDGE_KIND_CALIBRATE, 0u, 0u);
    return 1;
}

uint32_t qekf_bus_read(uint32_t offset)
{
    return call(QEKF_BRIDGE_KIND_READ, offset, 0u);
}

void qekf_bus_write(uint32_t offset, uint32_t value)
{
    (void)call(QEKF_BRIDGE_KIND_WRITE, offset, value);
}

/* The host's stdout: semihosting's ":tt" opened for writing (as the Rust firmware's hstdout). */
static int32_t tt_fd = -1;

static void write_tt(const char *s)
{
    uint32_t n = 0, args[3];
    while (s[n])
        n++;
    args[0] = (uint32_t)tt_fd;
    args[1] = (uint32_t)(uintptr_t)s;
    args[2] = n;
    (void)semihost(SYS_WRITE, args);
}

void qekf_report(const char *line)
{
    if (tt_fd < 0)
        tt_fd = open_fifo(":tt", 3u, 4u /* "w" */);
    if (tt_fd < 0)
        return;
    write_tt(line);
    write_tt("\n");
}

void qekf_exit(int ok)
{
    if (req_fd >= 0 && ok)
        (void)call(QEKF_BRIDGE_KIND_BYE, 0u, 0u);
    (void)semihost(SYS_EXIT, (const void *)(uintptr_t)(ok ? ADP_STOPPED_APPLICATION_EXIT : ADP_STOPPED_RUN_TIME_ERROR));
    for (;;)
        ;
}
