/* Linker script for QEMU's mps2-an386 (Cortex-M4F, AN386 FPGA image).
 * QEMU memory map (hw/arm/mps2.c, AN385/AN386):
 *   0x00000000..0x003FFFFF  ZBT SSRAM1, 4 MB   -> code, vector table, .data load image
 *   0x20000000..0x203FFFFF  ZBT SSRAM2&3, 4 MB -> .data, .bss, stack (grows down from the top)
 * Both are plain RAM in QEMU; -kernel loads the ELF segments at their load addresses. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(Reset_Handler)

_estack = ORIGIN(RAM) + LENGTH(RAM);   /* initial SP: top of RAM, 8-byte aligned */
_min_stack = 64K;

SECTIONS
{
    .text :
    {
        KEEP(*(.isr_vector))           /* must be first: VTOR resets to 0 */
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx .ARM.exidx.* .gnu.linkonce.armexidx.*) } > FLASH

    .data : ALIGN(4)
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH
    _sidata = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM
    end = .;                           /* for newlib's sbrk, should anything pull it in */

    ASSERT(_ebss + _min_stack <= _estack, "RAM overflow: no room left for the stack")
}
