# The example C driver for the Cortex-M3: compile and link (make; the ELF is build/qekf_step.elf).
# Only the generated hdl/qekf_regs.h (and, for the bridge, hdl/qekf_bridge.h) is shared with the
# rest of the project. QEKF_BASE=0x... sets the coprocessor's base address (default: the
# header's QEKF_BASE_PLACEHOLDER). BUS=bridge builds build-bridge/qekf_step.elf, whose bus is
# the cosimulation bridge over semihosting (qekf_bridge.c): run it under QEMU against the
# simulated coprocessor (tests/c_side.rs does).
HDL ?= ../../hdl
BUS ?= mmio
BUILD ?= $(if $(filter bridge,$(BUS)),build-bridge,build)
CC = arm-none-eabi-gcc
CFLAGS = -mcpu=cortex-m3 -mthumb -Os -std=c11 -Wall -Wextra -Werror -pedantic -ffreestanding \
	-ffunction-sections -fdata-sections -I$(HDL) $(if $(QEKF_BASE),-DQEKF_BASE=$(QEKF_BASE)) \
	$(if $(filter bridge,$(BUS)),-DQEKF_BRIDGE)
LDFLAGS = -nostdlib -nostartfiles -Wl,--gc-sections -Wl,--no-warn-rwx-segments -T link.ld
SRCS = qekf_step.c $(if $(filter bridge,$(BUS)),qekf_bridge.c,qekf_mmio.c) example.c startup.c
OBJS = $(SRCS:%.c=$(BUILD)/%.o)

$(BUILD)/qekf_step.elf: $(OBJS) link.ld
	$(CC) $(CFLAGS) $(LDFLAGS) $(OBJS) -lgcc -o $@
	arm-none-eabi-size $@

$(BUILD)/%.o: %.c qekf_step.h qekf_bus.h qekf_report.h $(HDL)/qekf_regs.h $(HDL)/qekf_bridge.h | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD):
	mkdir -p $@

clean:
	rm -rf build build-bridge

.PHONY: clean
