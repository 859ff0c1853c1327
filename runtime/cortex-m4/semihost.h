/* Arm semihosting, the two calls Petal's firmware needs (no newlib stdio, hence no heap):
 * SYS_WRITE0 (0x04) writes a NUL-terminated string to the host, SYS_EXIT (0x18) ends the run
 * with an exit code (QEMU's own exit code with -semihosting-config enable=on). */
#ifndef PETAL_SEMIHOST_H
#define PETAL_SEMIHOST_H

#include <stdint.h>

void petal_semihost_write0(const char *text);
void petal_semihost_exit(int code);

/* Small formatting helpers into a caller's buffer; each returns the new end. */
char *petal_put_text(char *at, const char *text);
char *petal_put_hex32(char *at, uint32_t value);
char *petal_put_uint(char *at, uint32_t value);

#endif /* PETAL_SEMIHOST_H */
