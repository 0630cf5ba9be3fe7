/* QEMU mps2-an386: 4 MiB SSRAM1 at 0x00000000 (the board's code memory, our "flash"),
   4 MiB SSRAM2/3 at 0x20000000 (RAM).
   The 4 MiB flash is split: code in the first 512 KiB (the linker errors if it grows past),
   a job / golden image at 0x00080000 and the two bundle slots at 0x00100000 (1.5 MiB each),
   both placed by QEMU's `-device loader` and read in place (weights never copied to RAM). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 512K
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
