/* mps2-an386 (Cortex-M4): code in SSRAM1 at 0, data and stack in SSRAM2 at 0x20000000. */
MEMORY { CODE (rx) : ORIGIN = 0x00000000, LENGTH = 4M  RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M }
ENTRY(reset_handler)
SECTIONS {
  .text : { KEEP(*(.vectors)) *(.text*) *(.rodata*) . = ALIGN(4); } > CODE
  .ARM.exidx : { *(.ARM.exidx*) } > CODE
  _data_load = .;
  .data : AT(_data_load) { _data_start = .; *(.data*) . = ALIGN(4); _data_end = .; } > RAM
  .bss (NOLOAD) : { _bss_start = .; *(.bss*) *(COMMON) . = ALIGN(4); _bss_end = .; } > RAM
  .stack (NOLOAD) : { . = ALIGN(8); _stack_bottom = .; . += 0x10000; _stack_top = .; } > RAM
  end = .;
}
