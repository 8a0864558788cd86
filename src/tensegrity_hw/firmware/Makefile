# The robot's STM32 firmware (docs/firmware.md).
#   make            ARM images (hardware board and QEMU emulator build) + their sizes
#   make host       the core as a shared library for the tests (system C compiler)
#   make tools      apt-get the ARM toolchain and QEMU when missing (as root), quietly
#   HSE_MHZ=8       the board's crystal [MHz] (hardware build)
#   FEEDBACK=none   actuators without a position feedback output: STATE reports the
#                   commanded positions and no stall can be detected (hardware build)
CC ?= cc
ARM_CC := arm-none-eabi-gcc
ARM_OBJCOPY := arm-none-eabi-objcopy
ARM_SIZE := arm-none-eabi-size
BUILD := build
HSE_MHZ ?= 8
FEEDBACK ?= adc
CORE := core/tfw.c core/tproto.c
CORE_H := $(wildcard core/*.h)
BOARD := board/startup.c board/board.c board/main.c
BOARD_H := $(wildcard board/*.h)
WARN := -std=c11 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -Os -g -ffunction-sections \
    -fdata-sections -ffreestanding
ARM_LD := -T board/stm32f405.ld -nostartfiles --specs=nano.specs -Wl,--gc-sections \
    -Wl,--no-warn-rwx-segments
FW := $(BUILD)/arm/tensegrity_fw
EMU := $(BUILD)/arm/tensegrity_fw_emu
HOSTLIB := $(BUILD)/host/libtfwcore.so

.PHONY: all firmware host tools size clean FORCE
all firmware: $(FW).elf $(FW).bin $(EMU).elf size

# the image is rebuilt when HSE_MHZ or FEEDBACK change
$(BUILD)/options: FORCE
	@mkdir -p $(@D)
	@echo "HSE_MHZ=$(HSE_MHZ) FEEDBACK=$(FEEDBACK)" | cmp -s - $@ || \
	    echo "HSE_MHZ=$(HSE_MHZ) FEEDBACK=$(FEEDBACK)" > $@

$(FW).elf: $(CORE) $(BOARD) $(CORE_H) $(BOARD_H) board/stm32f405.ld $(BUILD)/options
	@mkdir -p $(@D)
	$(ARM_CC) $(WARN) $(ARM_FLAGS) -DHSE_HZ=$(HSE_MHZ)000000u \
	    $(if $(filter none,$(FEEDBACK)),-DFEEDBACK_NONE) $(CORE) $(BOARD) $(ARM_LD) -o $@

$(EMU).elf: $(CORE) core/plant_sim.c $(BOARD) $(CORE_H) $(BOARD_H) board/stm32f405.ld
	@mkdir -p $(@D)
	$(ARM_CC) $(WARN) $(ARM_FLAGS) -DBOARD_EMU $(CORE) core/plant_sim.c $(BOARD) $(ARM_LD) -o $@

%.bin: %.elf
	$(ARM_OBJCOPY) -O binary $< $@

size: $(FW).elf $(EMU).elf
	$(ARM_SIZE) $^

host: $(HOSTLIB)
$(HOSTLIB): $(CORE) core/plant_sim.c host/tfw_host.c $(CORE_H)
	@mkdir -p $(@D)
	$(CC) $(WARN) -O2 -fPIC -shared $(CORE) core/plant_sim.c host/tfw_host.c -o $@

tools:
	@./install-tools.sh

clean:
	rm -rf $(BUILD)
