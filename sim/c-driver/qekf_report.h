/* The example's report under QEMU (make BUS=bridge, qekf_bridge.c): open the bridge, print a
 * line on the host's stdout by semihosting, exit QEMU with a status. */
#ifndef QEKF_REPORT_H
#define QEKF_REPORT_H

/* Opens the bridge's FIFOs and says hello: 1 on success. */
int qekf_bridge_open(void);
void qekf_report(const char *line);
/* Ends the program (ok: exit status 0; a bridge failure or error: 1). */
void qekf_exit(int ok) __attribute__((noreturn));

#endif /* QEKF_REPORT_H */
