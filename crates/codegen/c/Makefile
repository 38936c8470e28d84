# C side of levsim's controller harnesses, built from the generated
# levsim_controller.{h,c} next to this Makefile.
#   make host      -> levsim_udp_peer        hosted UDP "DSP board"
#   make pil       -> pil/pil.elf            mps2-an386 firmware, link = UART0 (QEMU -serial tcp:...)
#   make run-pil PORT=5555                   QEMU waits for the host adapter to connect to PORT
#   make test [FAKE_FLAGS=--stub]            fake_bridge.py round trips against both
#                                            (--stub: also check u = 1.77 + 0.1*zeta of the test stub)
CC      ?= cc
ARM_CC  ?= arm-none-eabi-gcc
QEMU    ?= qemu-system-arm
PYTHON  ?= python3
PORT    ?= 5555
FAKE_FLAGS ?=

# Flags of the generated code: identical on host and target.
GEN_CFLAGS  = -std=c99 -O2 -Wall -Wextra -Wpedantic -Werror -ffp-contract=off
HOST_CFLAGS = $(GEN_CFLAGS) -D_POSIX_C_SOURCE=200809L
HOST_LDLIBS = -lm
ARM_ARCH    = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
ARM_CFLAGS  = $(ARM_ARCH) $(GEN_CFLAGS) -ffreestanding -ffunction-sections -fdata-sections -I.
# newlib-nano supplies memcpy/memmove/memcmp/memset, libgcc the soft-float double helpers.
ARM_LDFLAGS = $(ARM_ARCH) -nostartfiles --specs=nano.specs -T pil/mps2_an386.ld -Wl,--gc-sections
ARM_LDLIBS  = -lc -lgcc
# -icount shift=0: 1 instruction = 1 ns of virtual time, so SysTick ticks count instructions
# (shift=6 for exact counts); sleep=on: QEMU sleeps while the firmware waits in WFI.
QEMU_FLAGS  = -M mps2-an386 -icount shift=0,align=off,sleep=on
PIL_SRCS    = pil/startup.c pil/levsim_pil.c levsim_controller.c
PIL_DEPS    = $(PIL_SRCS) pil/mps2_an386.ld levsim_controller.h

.PHONY: all host pil run-pil test clean
all: host pil
host: levsim_udp_peer
pil: pil/pil.elf

levsim_udp_peer: levsim_udp_peer.c levsim_controller.c levsim_controller.h
	$(CC) $(HOST_CFLAGS) -o $@ levsim_udp_peer.c levsim_controller.c $(HOST_LDLIBS)

pil/pil.elf: $(PIL_DEPS)
	$(ARM_CC) $(ARM_CFLAGS) $(ARM_LDFLAGS) -o $@ $(PIL_SRCS) $(ARM_LDLIBS)

run-pil: pil/pil.elf
	$(QEMU) $(QEMU_FLAGS) -nographic -monitor none -kernel pil/pil.elf \
	    -serial tcp:127.0.0.1:$(PORT),server=on,wait=on,nodelay=on

test: all
	$(PYTHON) pil/fake_bridge.py --spawn-uart pil/pil.elf --qemu $(QEMU) --port $(PORT) -n 500 --runs 2 $(FAKE_FLAGS)
	./levsim_udp_peer --bind 127.0.0.1:$(PORT) --json & sleep 0.2; \
	    $(PYTHON) pil/fake_bridge.py --udp --port $(PORT) -n 5000 $(FAKE_FLAGS); wait $$!

clean:
	rm -f levsim_udp_peer pil/pil.elf
