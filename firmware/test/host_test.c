/* Host test of the firmware's codec (src/proto.c) against the shared vectors
 * (mcu-proto/testdata/vectors.txt), plus the MCU link rules. Prints "N passed, M failed". */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "../src/proto.h"

static int passed, failed;
#define CHECK(cond, ...)                                   \
    do {                                                   \
        if (cond) passed++;                                \
        else {                                             \
            failed++;                                      \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                  \
            fprintf(stderr, "\n");                         \
        }                                                  \
    } while (0)

typedef struct {
    int n;
    uint8_t seq, len;
    uint8_t payload[PROTO_MAX_PAYLOAD];
} got_t;

static void collect(uint8_t seq, const uint8_t *payload, uint8_t len, void *ctx) {
    got_t *g = ctx;
    g->n++;
    g->seq = seq;
    g->len = len;
    memcpy(g->payload, payload, len);
}

static got_t decode(const uint8_t *b, int n) {
    proto_decoder_t d;
    proto_decoder_init(&d);
    got_t g = {0};
    for (int i = 0; i < n; i++) proto_decoder_push(&d, b[i], collect, &g);
    return g;
}

int main(int argc, char **argv) {
    CHECK(proto_crc16(0xFFFF, (const uint8_t *)"123456789", 9) == 0x29B1, "CRC check value");
    FILE *f = fopen(argc > 1 ? argv[1] : "../mcu-proto/testdata/vectors.txt", "r");
    if (!f) {
        fprintf(stderr, "cannot open the vectors file\n");
        return 1;
    }
    char line[512];
    int vectors = 0;
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#' || line[0] == '\n') continue;
        uint8_t b[64];
        int n = 0;
        char *p = line;
        while (*p && *p != ';') {
            unsigned v;
            int used;
            if (sscanf(p, "%2x%n", &v, &used) == 1) {
                b[n++] = (uint8_t)v;
                p += used;
            } else p++;
        }
        char *s = strstr(line, "seq=");
        int seq = s ? atoi(s + 4) : -1;
        vectors++;
        got_t g = decode(b, n);
        CHECK(g.n == 1 && g.seq == seq, "vector %d decodes to one frame with seq %d: %s", vectors, seq, line);
        uint8_t out[PROTO_MAX_FRAME];
        uint8_t m = proto_encode(g.seq, g.payload, g.len, out);
        CHECK(m == n && memcmp(out, b, n) == 0, "vector %d re-encodes byte for byte: %s", vectors, line);
        int undetected = 0;
        for (int i = 0; i < n; i++)
            for (int bit = 0; bit < 8; bit++) {
                uint8_t c[96];
                memcpy(c, b, n);
                memset(c + n, 0, 32);
                c[i] ^= (uint8_t)(1u << bit);
                if (decode(c, n + 32).n) undetected++;
            }
        CHECK(undetected == 0, "vector %d: %d single-bit flips undetected", vectors, undetected);
        /* Garbage with syncs in front. */
        uint8_t gb[128] = {0x7E, 0x7E, 0x03, 0x11, 0x7E};
        memcpy(gb + 5, b, n);
        memset(gb + 5 + n, 0, 32);
        got_t gg = decode(gb, 5 + n + 32);
        CHECK(gg.n == 1 && gg.seq == seq, "vector %d found after garbage", vectors);
    }
    fclose(f);
    CHECK(vectors >= 20, "read %d vectors", vectors);

    /* Link rules. */
    proto_link_t l;
    proto_link_init(&l);
    const uint8_t *r;
    uint8_t rl;
    uint8_t status[1] = {CMD_GET_STATUS}, ident[2] = {CMD_IDENTIFY, 1};
    CHECK(proto_link_on_frame(&l, 3, status, 1, &r, &rl) == LINK_REPLY && r[3] == RSP_UNSYNCED, "unsynced");
    CHECK(proto_link_on_frame(&l, 40, ident, 2, &r, &rl) == LINK_EXECUTE, "resync identify executes");
    uint8_t done[5] = {RSP_DONE, 1, 2, 3, 4};
    proto_link_complete(&l, 40, done, 5, &rl);
    CHECK(proto_link_on_frame(&l, 41, status, 1, &r, &rl) == LINK_EXECUTE, "next in order executes");
    uint8_t st[2] = {RSP_CLOCK, 9};
    const uint8_t *sent = proto_link_complete(&l, 41, st, 2, &rl);
    uint8_t first[PROTO_MAX_FRAME];
    memcpy(first, sent, rl);
    CHECK(proto_link_on_frame(&l, 41, status, 1, &r, &rl) == LINK_REPLY && memcmp(r, first, rl) == 0,
          "a duplicate gets the cached answer");
    CHECK(proto_link_on_frame(&l, 44, status, 1, &r, &rl) == LINK_REPLY && r[3] == RSP_NAK && r[4] == 42,
          "a gap gets a Nak with the expected sequence");
    uint8_t bad[1] = {0x55};
    CHECK(proto_link_on_frame(&l, 42, bad, 1, &r, &rl) == LINK_REPLY && r[3] == RSP_REJECTED &&
              r[5] == REJ_UNKNOWN_COMMAND && l.expected == 43,
          "an unknown command is rejected and consumes its sequence");
    /* SetPosition (protocol 3): two i32 counters after the id. */
    CHECK(proto_command_len(CMD_SET_POSITION) == 9, "SetPosition is 9 bytes");
    uint8_t setpos[9] = {CMD_SET_POSITION, 0x71, 0x05, 0, 0, 0x90, 0xEE, 0xFE, 0xFF};
    CHECK(proto_link_on_frame(&l, 43, setpos, 9, &r, &rl) == LINK_EXECUTE, "SetPosition executes");
    proto_link_complete(&l, 43, done, 5, &rl);
    CHECK(proto_link_on_frame(&l, 44, setpos, 8, &r, &rl) == LINK_REPLY && r[3] == RSP_REJECTED &&
              r[5] == REJ_BAD_LENGTH,
          "a short SetPosition is rejected");
    printf("host-test: %d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
