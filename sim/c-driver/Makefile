# The example C driver for the Cortex-M3: compile and link (make; the ELF is build/qekf_step.elf).
# Only hdl/qekf_regs.h is shared with the rest of the project. QEKF_BASE=0x... sets the
# coprocessor's base address (default: the header's QEKF_BASE_PLACEHOLDER).
HDL ?= ../../hdl
BUILD ?= build
CC = arm-none-eabi-gcc
CFLAGS = -mcpu=cortex-m3 -mthumb -Os -std=c11 -Wall -Wextra -Werror -pedantic -ffreestanding \
	-ffunction-sections -fdata-sections -I$(HDL) $(if $(QEKF_BASE),-DQEKF_BASE=$(QEKF_BASE))
LDFLAGS = -nostdlib -nostartfiles -Wl,--gc-sections -Wl,--no-warn-rwx-segments -T link.ld
SRCS = qekf_step.c qekf_mmio.c example.c startup.c
OBJS = $(SRCS:%.c=$(BUILD)/%.o)

$(BUILD)/qekf_step.elf: $(OBJS) link.ld
	$(CC) $(CFLAGS) $(LDFLAGS) $(OBJS) -lgcc -o $@
	arm-none-eabi-size $@

$(BUILD)/%.o: %.c qekf_step.h qekf_bus.h $(HDL)/qekf_regs.h | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: clean
