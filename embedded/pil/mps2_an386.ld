/* Processor-in-the-loop board: QEMU's ARM MPS2 AN386 (Cortex-M4 with FPU). The memory is cut to the
 * STM32F427's sizes so the PIL build is held to the robot's budget: 2048 KB "flash" (ZBT SSRAM1 at 0, where
 * QEMU loads the image and the core fetches its vector table), 192 KB RAM (ZBT SSRAM2/3 at 0x20000000).
 * The top 8 KB of RAM are the stack, painted at reset (startup.c) for the high-water measurement. */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 2048K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 192K
}

_estack = ORIGIN(RAM) + LENGTH(RAM);
_min_stack = 8K;
_sstack = _estack - _min_stack;

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) . = ALIGN(4); } > FLASH
    .text :
    {
        *(.text*)
        *(.rodata*)
        KEEP(*(.init)) KEEP(*(.fini))
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    _sidata = LOADADDR(.data);
    .data :
    {
        _sdata = .;
        *(.data*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH
    .bss (NOLOAD) :
    {
        _sbss = .;
        *(.bss*) *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM
    ._stack _sstack (NOLOAD) : { . = . + _min_stack; } > RAM
    ASSERT(_ebss <= _sstack, "RAM overflow: .data + .bss run into the 8 KB stack")
    /DISCARD/ : { *(.ARM.attributes) }
}
