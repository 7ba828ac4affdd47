/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), for the link's mutual authentication
 * (docs/protocol.md, section 5). Plain C99, no dependencies. */
#ifndef PC_HMAC_SHA256_H
#define PC_HMAC_SHA256_H

#include <stddef.h>
#include <stdint.h>

#define SHA256_BYTES 32

typedef struct {
    uint32_t h[8];
    uint64_t length;          /* bytes hashed so far */
    unsigned char block[64];
    size_t used;              /* bytes waiting in block */
} sha256_ctx;

void sha256_init(sha256_ctx *c);
void sha256_update(sha256_ctx *c, const void *data, size_t n);
void sha256_final(sha256_ctx *c, unsigned char out[SHA256_BYTES]);

/* out = HMAC-SHA256(key, part1 || part2 || part3); parts may be empty (n = 0). */
void hmac_sha256(const unsigned char *key, size_t key_len,
                 const void *part1, size_t n1, const void *part2, size_t n2,
                 const void *part3, size_t n3, unsigned char out[SHA256_BYTES]);

/* 1 if a and b (n bytes) are equal; the time taken does not depend on where they differ. */
int equal_constant_time(const unsigned char *a, const unsigned char *b, size_t n);

#endif
