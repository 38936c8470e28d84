# Builds the C side of levsim's controller harnesses from the generated
# levsim_controller.{h,c} sitting next to this Makefile.
#   make host   -> levsim_udp_peer      (hosted UDP "DSP board")
#   make pil    -> pil/pil.elf          (bare-metal firmware for qemu-system-arm -M mps2-an386)
#   make run-pil PORT=5555              (start QEMU; it waits for the host adapter on PORT)
CC      ?= cc
ARM_CC  ?= arm-none-eabi-gcc
QEMU    ?= qemu-system-arm
PORT    ?= 5555

# Flags of the generated code: identical on host and target.
GEN_CFLAGS  = -std=c99 -O2 -Wall -Wextra -Wpedantic -Werror -ffp-contract=off
HOST_CFLAGS = $(GEN_CFLAGS) -D_POSIX_C_SOURCE=200809L
HOST_LDLIBS = -lm
ARM_ARCH    = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
ARM_CFLAGS  = $(ARM_ARCH) $(GEN_CFLAGS) -ffreestanding -I.
# newlib-nano supplies memcpy/memset/memcmp, libgcc the soft double conversions/arithmetic.
ARM_LDFLAGS = $(ARM_ARCH) -nostartfiles -T pil/mps2_an386.ld --specs=nano.specs -Wl,--gc-sections
ARM_LDLIBS  = -lc -lgcc
QEMU_FLAGS  = -M mps2-an386 -nographic -monitor none -icount shift=0,align=off,sleep=off

.PHONY: all host pil run-pil clean
all: host pil
host: levsim_udp_peer
pil: pil/pil.elf

levsim_udp_peer: levsim_udp_peer.c levsim_controller.c levsim_controller.h
	$(CC) $(HOST_CFLAGS) -o $@ levsim_udp_peer.c levsim_controller.c $(HOST_LDLIBS)

pil/pil.elf: pil/startup.c pil/levsim_pil.c levsim_controller.c levsim_controller.h pil/mps2_an386.ld
	$(ARM_CC) $(ARM_CFLAGS) -ffunction-sections -fdata-sections $(ARM_LDFLAGS) -o $@ \
	    pil/startup.c pil/levsim_pil.c levsim_controller.c $(ARM_LDLIBS)

run-pil: pil/pil.elf
	$(QEMU) $(QEMU_FLAGS) -kernel pil/pil.elf -serial tcp:127.0.0.1:$(PORT),server=on,wait=on,nodelay=on

clean:
	rm -f levsim_udp_peer pil/pil.elf
