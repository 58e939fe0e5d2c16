/* The bus the example driver talks through: 32-bit accesses at byte offsets from the
 * coprocessor's base. qekf_mmio.c implements it with volatile loads and stores on the target;
 * a host bridge to the simulated coprocessor would implement the same two functions. */
#ifndef QEKF_BUS_H
#define QEKF_BUS_H
#include <stdint.h>

uint32_t qekf_bus_read(uint32_t offset);
void qekf_bus_write(uint32_t offset, uint32_t value);

#endif /* QEKF_BUS_H */
