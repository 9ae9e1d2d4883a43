/* cbrc protocol codec and the MCU side of the link; see proto.h and docs/protocol.md. */
#include "proto.h"
#include <string.h>

uint16_t proto_crc16(uint16_t crc, const uint8_t *data, uint8_t len) {
    while (len--) {
        crc ^= (uint16_t)(*data++) << 8;
        for (uint8_t i = 0; i < 8; i++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

uint8_t proto_len_byte(uint8_t n) {
    uint8_t v = n & 0x7Fu, ones = 0;
    for (uint8_t b = v; b; b >>= 1) ones += b & 1u;
    return (uint8_t)(v | ((ones & 1u) << 7));
}

static int8_t parse_len_byte(uint8_t b) {
    uint8_t ones = 0;
    for (uint8_t v = b; v; v >>= 1) ones += v & 1u;
    if (ones & 1u) return -1;
    if ((b & 0x7Fu) > PROTO_MAX_PAYLOAD) return -1;
    return (int8_t)(b & 0x7Fu);
}

uint8_t proto_encode(uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out) {
    if (len > PROTO_MAX_PAYLOAD) return 0;
    out[0] = PROTO_SYNC;
    out[1] = proto_len_byte(len);
    out[2] = seq;
    memcpy(out + 3, payload, len);
    uint16_t crc = proto_crc16(0xFFFFu, out + 1, (uint8_t)(len + 2));
    out[3 + len] = (uint8_t)(crc >> 8);
    out[4 + len] = (uint8_t)crc;
    return (uint8_t)(len + PROTO_OVERHEAD);
}

void proto_decoder_init(proto_decoder_t *d) {
    d->len = 0;
    d->errors = 0;
}

/* One byte into the frame buffer: 0 nothing decided, 1 frame delivered, -1 rejected (the
 * buffer keeps the rejected bytes for the rescan). */
static int8_t step(proto_decoder_t *d, uint8_t b, proto_frame_cb cb, void *ctx) {
    if (d->len == 0) {
        if (b == PROTO_SYNC) d->buf[d->len++] = b;
        return 0;
    }
    d->buf[d->len++] = b;
    int8_t n = parse_len_byte(d->buf[1]);
    if (n < 0) return -1;
    if (d->len < (uint8_t)n + PROTO_OVERHEAD) return 0;
    uint16_t crc = proto_crc16(0xFFFFu, d->buf + 1, (uint8_t)(n + 2));
    uint16_t got = (uint16_t)((d->buf[3 + n] << 8) | d->buf[4 + n]);
    if (crc != got) return -1;
    d->len = 0;
    cb(d->buf[2], d->buf + 3, (uint8_t)n, ctx);
    return 1;
}

void proto_decoder_push(proto_decoder_t *d, uint8_t byte, proto_frame_cb cb, void *ctx) {
    /* Bytes to process in order: the new byte, then after a rejection the rejected frame's
     * bytes after its sync, ahead of what was still queued. */
    uint8_t queue[PROTO_MAX_FRAME + 1];
    uint8_t head = 0, tail = 1;
    queue[0] = byte;
    while (head < tail) {
        uint8_t b = queue[head++];
        if (step(d, b, cb, ctx) < 0) {
            if (d->errors != 0xFFFFu) d->errors++;
            uint8_t rescan[PROTO_MAX_FRAME + 1];
            uint8_t nt = (uint8_t)(d->len - 1), rest = (uint8_t)(tail - head);
            memcpy(rescan, d->buf + 1, nt);
            memcpy(rescan + nt, queue + head, rest);
            memcpy(queue, rescan, (size_t)nt + rest);
            head = 0;
            tail = (uint8_t)(nt + rest);
            d->len = 0;
        }
    }
}

void proto_link_init(proto_link_t *l) {
    memset(l, 0, sizeof *l);
}

static uint8_t scratch[PROTO_MAX_FRAME];

uint8_t proto_command_len(uint8_t id) {
    switch (id) {
    case CMD_IDENTIFY: return 2;
    case CMD_GET_CLOCK: case CMD_GET_STATUS: case CMD_GET_POSITION: case CMD_ENABLE:
    case CMD_DISABLE: case CMD_ESTOP: case CMD_RESET: return 1;
    case CMD_SET_STEP_CLOCK: return 6;
    case CMD_QUEUE_STEP: return 11;
    case CMD_SET_POSITION: return 9;
    default: return 0;
    }
}

uint8_t proto_link_on_frame(proto_link_t *l, uint8_t seq, const uint8_t *payload, uint8_t len,
                            const uint8_t **reply, uint8_t *reply_len) {
    uint8_t back = (uint8_t)(l->expected - seq);
    if (l->synced && back >= 1 && back <= PROTO_RESPONSE_CACHE) {
        proto_cached_t *c = &l->cache[seq % PROTO_RESPONSE_CACHE];
        if (c->valid && c->seq == seq) {
            *reply = c->bytes;
            *reply_len = c->len;
            return LINK_REPLY;
        }
    }
    if (len == 2 && payload[0] == CMD_IDENTIFY && payload[1] == 1) {
        l->synced = 1;
        l->expected = seq;
    }
    uint8_t p[3];
    if (!l->synced) {
        p[0] = RSP_UNSYNCED;
        *reply_len = proto_encode(seq, p, 1, scratch);
        *reply = scratch;
        return LINK_REPLY;
    }
    if (seq != l->expected) {
        p[0] = RSP_NAK;
        p[1] = l->expected;
        *reply_len = proto_encode(l->expected, p, 2, scratch);
        *reply = scratch;
        return LINK_REPLY;
    }
    uint8_t reason = 0;
    uint8_t want = len ? proto_command_len(payload[0]) : 0;
    if (want == 0) reason = REJ_UNKNOWN_COMMAND;
    else if (want != len) reason = REJ_BAD_LENGTH;
    else if (payload[0] == CMD_IDENTIFY && payload[1] > 1) reason = REJ_BAD_ARGUMENT;
    else if (payload[0] == CMD_QUEUE_STEP && payload[2] > 1) reason = REJ_BAD_ARGUMENT;
    if (reason) {
        p[0] = RSP_REJECTED;
        p[1] = len ? payload[0] : 0;
        p[2] = reason;
        *reply = proto_link_complete(l, seq, p, 3, reply_len);
        return LINK_REPLY;
    }
    return LINK_EXECUTE;
}

const uint8_t *proto_link_complete(proto_link_t *l, uint8_t seq, const uint8_t *payload, uint8_t len,
                                   uint8_t *out_len) {
    proto_cached_t *c = &l->cache[seq % PROTO_RESPONSE_CACHE];
    c->seq = seq;
    c->valid = 1;
    c->len = proto_encode(seq, payload, len, c->bytes);
    l->expected = (uint8_t)(seq + 1);
    *out_len = c->len;
    return c->bytes;
}
