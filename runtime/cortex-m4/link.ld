/* Petal firmware for the Arm MPS2-AN386 board (Cortex-M4F), as QEMU models it:
 * code in flash at 0x00000000 (4 MiB), RAM at 0x20000000 (4 MiB), the stack at the top of RAM
 * growing down. The vector table comes first in flash. No heap: nothing defines one. */
ENTRY(petal_reset_handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

PETAL_STACK_SIZE = 64K;

SECTIONS
{
  .text :
  {
    KEEP(*(.vectors))
    *(.text .text.*)
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  __data_load = LOADADDR(.data);
  .data : ALIGN(4)
  {
    __data_start = .;
    *(.data .data.*)
    . = ALIGN(4);
    __data_end = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) : ALIGN(4)
  {
    __bss_start = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(4);
    __bss_end = .;
  } > RAM

  __stack_top = ORIGIN(RAM) + LENGTH(RAM);
  __stack_limit = __stack_top - PETAL_STACK_SIZE;
  ASSERT(__bss_end <= __stack_limit, "RAM overflow: data + bss collide with the stack")
}
