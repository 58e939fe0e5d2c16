/* QEMU mps2-an385 (hw/arm/mps2.c): ZBT SSRAM1 at 0x00000000 (4 MiB, the boot "flash": QEMU
   loads the ELF there), ZBT SSRAM2&3 at 0x20000000 (4 MiB). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
