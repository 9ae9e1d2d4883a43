/* Property test of the firmware's frame decoder and link (the MCU side of docs/protocol.md),
 * built for the host with AddressSanitizer and UndefinedBehaviorSanitizer (make fuzz-test):
 *
 *  1. arbitrary bytes: no out-of-bounds access (the sanitizers abort), every delivered frame
 *     has a payload of at most PROTO_MAX_PAYLOAD bytes;
 *  2. valid frames between arbitrary garbage: every frame is delivered, in order, with its
 *     sequence number and payload (garbage may only add frames, and very rarely);
 *  3. every single-bit flip of a valid frame is refused, and the decoder resynchronizes on
 *     the next frame;
 *  4. the link side (sequence check, response cache) on arbitrary frames: replies fit a frame.
 *
 * Deterministic (xorshift64 with a fixed seed); exits non-zero on the first violation. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../src/proto.h"

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static uint64_t rnd(void) {
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

#define MAX_GOT 64
typedef struct {
    unsigned n;
    uint8_t seq[MAX_GOT], len[MAX_GOT], payload[MAX_GOT][PROTO_MAX_PAYLOAD];
    unsigned total, too_long;
} got_t;

static void on_frame(uint8_t seq, const uint8_t *payload, uint8_t len, void *ctx) {
    got_t *g = ctx;
    g->total++;
    if (len > PROTO_MAX_PAYLOAD) {
        g->too_long++;
        return;
    }
    if (g->n < MAX_GOT) {
        g->seq[g->n] = seq;
        g->len[g->n] = len;
        memcpy(g->payload[g->n], payload, len);
        g->n++;
    }
}

static int fail(const char *what, unsigned iter) {
    fprintf(stderr, "fuzz_decoder: %s (iteration %u)\n", what, iter);
    return 1;
}

int main(void) {
    proto_decoder_t d;
    got_t g;
    uint8_t frame[PROTO_MAX_FRAME], payload[PROTO_MAX_PAYLOAD];
    unsigned spurious = 0, frames = 0, swallowed = 0;

    /* 1. Arbitrary bytes. */
    proto_decoder_init(&d);
    memset(&g, 0, sizeof g);
    for (unsigned i = 0; i < 2000000u; i++) {
        /* Bias towards the sync byte so that frame starts are frequent. */
        uint8_t b = (rnd() % 8 == 0) ? PROTO_SYNC : (uint8_t)rnd();
        g.n = 0;
        proto_decoder_push(&d, b, on_frame, &g);
        if (g.too_long) return fail("a delivered payload is longer than PROTO_MAX_PAYLOAD", i);
    }

    /* 2. Valid frames between garbage. */
    for (unsigned iter = 0; iter < 200000u; iter++) {
        proto_decoder_init(&d);
        memset(&g, 0, sizeof g);
        uint8_t n_frames = (uint8_t)(1 + rnd() % 4);
        uint8_t seqs[4], lens[4], pls[4][PROTO_MAX_PAYLOAD];
        for (uint8_t k = 0; k < n_frames; k++) {
            unsigned garbage = (unsigned)(rnd() % 40);
            for (unsigned j = 0; j < garbage; j++) proto_decoder_push(&d, (uint8_t)rnd(), on_frame, &g);
            seqs[k] = (uint8_t)rnd();
            lens[k] = (uint8_t)(rnd() % (PROTO_MAX_PAYLOAD + 1));
            for (uint8_t j = 0; j < lens[k]; j++) pls[k][j] = (uint8_t)rnd();
            uint8_t fl = proto_encode(seqs[k], pls[k], lens[k], frame);
            if (fl == 0) return fail("proto_encode refused a payload within the limit", iter);
            for (uint8_t j = 0; j < fl; j++) proto_decoder_push(&d, frame[j], on_frame, &g);
        }
        /* A false start in the garbage just before the last frame may hold it in the buffer
         * until more bytes come (on a link: the next frame or the retransmission): idle bytes. */
        for (unsigned j = 0; j < PROTO_MAX_FRAME; j++) proto_decoder_push(&d, 0x00, on_frame, &g);
        /* The real frames appear in order within what was delivered. */
        unsigned k = 0;
        for (unsigned i = 0; i < g.n && k < n_frames; i++) {
            if (g.seq[i] == seqs[k] && g.len[i] == lens[k] && memcmp(g.payload[i], pls[k], lens[k]) == 0) k++;
            else spurious++;
        }
        if (k != n_frames) {
            /* Only a garbage frame that passed the CRC by chance (about 2^-17 per false start)
             * may have swallowed the start of a real one: then something else was delivered. */
            if (g.n < n_frames) {
                fprintf(stderr, "delivered %u of %u frames, none spurious\n", g.n, n_frames);
                return fail("a valid frame after garbage was not delivered", iter);
            }
            swallowed++;
        }
        frames += n_frames;
    }
    if (spurious * 1000u > frames) return fail("garbage delivered more than 1 spurious frame per 1000", 0);
    if (swallowed * 10000u > frames) return fail("more than 1 frame in 10000 lost to a spurious frame", 0);

    /* 3. Single-bit flips. */
    for (unsigned iter = 0; iter < 20000u; iter++) {
        uint8_t len = (uint8_t)(rnd() % (PROTO_MAX_PAYLOAD + 1));
        for (uint8_t j = 0; j < len; j++) payload[j] = (uint8_t)rnd();
        uint8_t seq = (uint8_t)rnd();
        uint8_t fl = proto_encode(seq, payload, len, frame);
        for (unsigned bit = 0; bit < fl * 8u; bit++) {
            uint8_t bad[PROTO_MAX_FRAME];
            memcpy(bad, frame, fl);
            bad[bit / 8] ^= (uint8_t)(1u << (bit % 8));
            proto_decoder_init(&d);
            memset(&g, 0, sizeof g);
            for (uint8_t j = 0; j < fl; j++) proto_decoder_push(&d, bad[j], on_frame, &g);
            /* A flipped sync byte or length may leave the decoder waiting: the next valid frame
             * must still come through, and nothing else may. */
            for (uint8_t j = 0; j < fl; j++) proto_decoder_push(&d, frame[j], on_frame, &g);
            for (unsigned j = 0; j < PROTO_MAX_FRAME && g.n == 0; j++) proto_decoder_push(&d, 0x00, on_frame, &g);
            int found = 0;
            for (unsigned i = 0; i < g.n; i++) {
                int same = g.seq[i] == seq && g.len[i] == len && memcmp(g.payload[i], payload, len) == 0;
                if (!same) return fail("a corrupted frame was delivered", iter);
                found++;
            }
            if (found != 1) return fail("the frame after a corrupted one was not delivered exactly once", iter);
        }
    }

    /* 4. The link on arbitrary frames. */
    proto_link_t link;
    proto_link_init(&link);
    for (unsigned iter = 0; iter < 500000u; iter++) {
        uint8_t len = (uint8_t)(rnd() % (PROTO_MAX_PAYLOAD + 1));
        for (uint8_t j = 0; j < len; j++) payload[j] = (uint8_t)rnd();
        /* Mostly in-window sequence numbers, sometimes anything. */
        uint8_t seq = (rnd() % 4) ? (uint8_t)(link.expected + rnd() % 3 - 1) : (uint8_t)rnd();
        const uint8_t *reply = 0;
        uint8_t reply_len = 0;
        uint8_t what = proto_link_on_frame(&link, seq, payload, len, &reply, &reply_len);
        if (what == LINK_REPLY) {
            if (reply == 0 || reply_len > PROTO_MAX_FRAME) return fail("a link reply does not fit a frame", iter);
        } else {
            uint8_t out_len = 0;
            uint8_t rsp[3] = {RSP_DONE, payload[0], 0};
            const uint8_t *out = proto_link_complete(&link, seq, rsp, (uint8_t)(rnd() % 4), &out_len);
            if (out == 0 || out_len > PROTO_MAX_FRAME) return fail("a completed response does not fit a frame", iter);
        }
    }
    printf("fuzz_decoder: ok (%u valid frames among garbage: %u spurious frames, %u lost to one; every single-bit "
           "flip refused)\n",
           frames, spurious, swallowed);
    return 0;
}
