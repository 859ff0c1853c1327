/* Arm semihosting calls (see semihost.h): `bkpt 0xab` with the operation in r0 and its
 * argument block address in r1. */
#include "semihost.h"

static uint32_t petal_semihost(uint32_t op, const void *arg) {
  register uint32_t r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void petal_semihost_write0(const char *text) { (void)petal_semihost(0x04u, text); }

void petal_semihost_exit(int code) {
  /* AArch32: SYS_EXIT (0x18) takes the reason itself, ADP_Stopped_ApplicationExit (0x20026)
   * meaning success; a non-zero code needs SYS_EXIT_EXTENDED (0x20) with {reason, code}. */
  uint32_t block[2];
  block[0] = 0x20026u;
  block[1] = (uint32_t)code;
  if (code == 0) {
    (void)petal_semihost(0x18u, (const void *)(uintptr_t)0x20026u);
  } else {
    (void)petal_semihost(0x20u, block);
  }
  for (;;) {
  }
}

char *petal_put_text(char *at, const char *text) {
  while (*text) *at++ = *text++;
  *at = '\0';
  return at;
}

char *petal_put_hex32(char *at, uint32_t value) {
  static const char digits[] = "0123456789abcdef";
  int shift;
  for (shift = 28; shift >= 0; shift -= 4) *at++ = digits[(value >> shift) & 0xfu];
  *at = '\0';
  return at;
}

char *petal_put_uint(char *at, uint32_t value) {
  char tmp[10];
  int k = 0;
  do {
    tmp[k++] = (char)('0' + value % 10u);
    value /= 10u;
  } while (value);
  while (k) *at++ = tmp[--k];
  *at = '\0';
  return at;
}
