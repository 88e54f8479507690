/* Native driver of the protocol codec for the host-side tests.
 *
 *   parser_driver < bytes     feed stdin byte by byte; one line per parser result:
 *       FRAME <type> <tag> <payload hex> REQ <err> <detail>   (err 0 = accepted request)
 *       ERR <code>
 *   parser_driver --encode <type> <tag> <payload hex>   print the encoded frame in hex
 *
 * Built with AddressSanitizer and UBSan (see the Makefile) so that any out-of-bounds access
 * during the fuzz tests aborts the program.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "protocol.h"

static int hexval(int c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

static int encode(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: %s --encode TYPE TAG PAYLOADHEX\n", argv[0]);
    return 2;
  }
  uint8_t payload[256];
  size_t n = strlen(argv[4]) / 2;
  if (n > sizeof payload) return 2;
  for (size_t i = 0; i < n; ++i) {
    int hi = hexval(argv[4][2 * i]);
    int lo = hexval(argv[4][2 * i + 1]);
    if (hi < 0 || lo < 0) return 2;
    payload[i] = (uint8_t)(hi * 16 + lo);
  }
  uint8_t out[MP_MAX_ENCODED + 1];
  size_t w = mp_encode_frame((uint8_t)atoi(argv[2]), (uint8_t)atoi(argv[3]), payload,
                             (uint8_t)(n > 255 ? 255 : n), out);
  if (w == 0) {
    printf("REFUSED\n");
    return 0;
  }
  for (size_t i = 0; i < w; ++i) printf("%02x", out[i]);
  printf("\n");
  return 0;
}

int main(int argc, char **argv) {
  if (argc > 1 && strcmp(argv[1], "--encode") == 0) return encode(argc, argv);
  mp_parser_t p;
  mp_parser_init(&p);
  int c;
  while ((c = getchar()) != EOF) {
    mp_frame_t f;
    uint8_t r = mp_parser_feed(&p, (uint8_t)c, &f);
    if (r == MP_PARSE_FRAME) {
      printf("FRAME %u %u ", f.type, f.tag);
      for (uint8_t i = 0; i < f.payload_len; ++i) printf("%02x", f.payload[i]);
      mp_request_t req;
      uint8_t detail;
      uint8_t err = mp_decode_request(&f, &req, &detail);
      printf(" REQ %u %u\n", err, detail);
    } else if (r != MP_PARSE_NONE) {
      printf("ERR %u\n", r);
    }
  }
  return 0;
}
