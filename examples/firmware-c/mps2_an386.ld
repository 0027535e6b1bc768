/* Linker script of the C firmware for QEMU mps2-an386 (Cortex-M4F): ZBT SSRAM1 at 0x0
   (4 MiB, used as flash), ZBT SSRAM2/3 at 0x20000000 (4 MiB, RAM), the memory map of the Rust
   firmware (examples/firmware/memory.x). The stack is the top of RAM, growing down to the end
   of .bss: src/startup.c paints all of it for the peak-stack measurement. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(Reset_Handler)

SECTIONS
{
  .vector_table ORIGIN(FLASH) :
  {
    KEEP(*(.vector_table))
  } > FLASH

  .text :
  {
    *(.text .text.*)
  } > FLASH

  .rodata : ALIGN(4)
  {
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  .data : ALIGN(4)
  {
    __data_start = .;
    *(.data .data.*)
    . = ALIGN(4);
    __data_end = .;
  } > RAM AT > FLASH
  __data_load = LOADADDR(.data);

  .bss (NOLOAD) : ALIGN(4)
  {
    __bss_start = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(4);
    __bss_end = .;
  } > RAM

  __stack_limit = __bss_end;
  __stack_top = ORIGIN(RAM) + LENGTH(RAM);

  /* No unwinding (the library is built with panic = abort). */
  /DISCARD/ :
  {
    *(.ARM.exidx .ARM.exidx.* .ARM.extab .ARM.extab.*)
  }
}
