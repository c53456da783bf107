/* crc32c.h - CRC32C (Castagnoli), hardware-accelerated where SSE4.2 exists. */
#ifndef CRC32C_H
#define CRC32C_H

#include <stddef.h>
#include <stdint.h>

/* Continues crc over n bytes; start with crc = 0.  crc32c(0, "123456789", 9)
 * is 0xE3069283. */
uint32_t crc32c(uint32_t crc, const void *data, size_t n);
/* The same by table alone (what crc32c uses without SSE4.2), for tests. */
uint32_t crc32c_portable(uint32_t crc, const void *data, size_t n);

#endif
