/* The target's bus: volatile 32-bit accesses at QEKF_BASE (default: the generated header's
 * QEKF_BASE_PLACEHOLDER; build with -DQEKF_BASE=0x... for your interconnect). */
#include "qekf_bus.h"
#include "qekf_regs.h"

#ifndef QEKF_BASE
#define QEKF_BASE QEKF_BASE_PLACEHOLDER
#endif

uint32_t qekf_bus_read(uint32_t offset)
{
    return *(volatile const uint32_t *)(uintptr_t)(QEKF_BASE + offset);
}

void qekf_bus_write(uint32_t offset, uint32_t value)
{
    *(volatile uint32_t *)(uintptr_t)(QEKF_BASE + offset) = value;
}
