/* cbrc host<->MCU protocol, version 3 (docs/protocol.md): frame codec, CRC-16/CCITT-FALSE,
 * the MCU side of the link (sequence check, response cache) and message layouts.
 * Plain C99 with no AVR dependency, so the host test (firmware/test/host_test.c) checks the
 * same code against the shared vectors (mcu-proto/testdata/vectors.txt). */
#ifndef CBRC_PROTO_H
#define CBRC_PROTO_H
#include <stdint.h>

#define PROTO_VERSION 3u
#define PROTO_SYNC 0x7Eu
#define PROTO_MAX_PAYLOAD 24u
#define PROTO_OVERHEAD 5u
#define PROTO_MAX_FRAME (PROTO_MAX_PAYLOAD + PROTO_OVERHEAD)
#define PROTO_RESPONSE_CACHE 8u

/* Command ids (host -> MCU). */
enum {
    CMD_IDENTIFY = 0x01, CMD_GET_CLOCK = 0x02, CMD_GET_STATUS = 0x03, CMD_GET_POSITION = 0x04,
    CMD_ENABLE = 0x05, CMD_DISABLE = 0x06, CMD_ESTOP = 0x07, CMD_RESET = 0x08,
    CMD_SET_STEP_CLOCK = 0x09, CMD_QUEUE_STEP = 0x0A, CMD_SET_POSITION = 0x0B
};
/* Response ids (MCU -> host). */
enum {
    RSP_IDENTIFY = 0x81, RSP_DONE = 0x82, RSP_QUEUED = 0x83, RSP_CLOCK = 0x84, RSP_STATUS = 0x85,
    RSP_POSITION = 0x86, RSP_NAK = 0x87, RSP_UNSYNCED = 0x88, RSP_REJECTED = 0x89
};
/* Rejection reasons. */
enum {
    REJ_QUEUE_FULL = 1, REJ_BAD_AXIS = 2, REJ_NOT_ENABLED = 3, REJ_FAULT_LATCHED = 4,
    REJ_UNKNOWN_COMMAND = 5, REJ_BAD_LENGTH = 6, REJ_BAD_ARGUMENT = 7, REJ_BUSY = 8
};

uint16_t proto_crc16(uint16_t crc, const uint8_t *data, uint8_t len);
uint8_t proto_len_byte(uint8_t n);
/* Writes a frame into out (PROTO_MAX_FRAME bytes); returns its length, 0 if len is too long. */
uint8_t proto_encode(uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out);

/* Streaming decoder. */
typedef struct {
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t len;
    uint16_t errors; /* bad length or CRC, wrapping */
} proto_decoder_t;
/* Called for each good frame: seq, payload, payload length. */
typedef void (*proto_frame_cb)(uint8_t seq, const uint8_t *payload, uint8_t len, void *ctx);
void proto_decoder_init(proto_decoder_t *d);
void proto_decoder_push(proto_decoder_t *d, uint8_t byte, proto_frame_cb cb, void *ctx);

/* The MCU side of the link. */
typedef struct {
    uint8_t seq, valid, len;
    uint8_t bytes[PROTO_MAX_FRAME];
} proto_cached_t;
typedef struct {
    uint8_t synced, expected;
    proto_cached_t cache[PROTO_RESPONSE_CACHE];
} proto_link_t;

enum { LINK_EXECUTE = 0, LINK_REPLY = 1 };
void proto_link_init(proto_link_t *l);
/* Decides what to do with a good frame. LINK_EXECUTE: run the command and call
 * proto_link_complete(); LINK_REPLY: send *reply (len *reply_len) as is. */
uint8_t proto_link_on_frame(proto_link_t *l, uint8_t seq, const uint8_t *payload, uint8_t len,
                            const uint8_t **reply, uint8_t *reply_len);
/* Records the response of command seq; returns the frame to send (len in *out_len). */
const uint8_t *proto_link_complete(proto_link_t *l, uint8_t seq, const uint8_t *payload, uint8_t len,
                                   uint8_t *out_len);

/* Expected payload length of a command id, or 0 if unknown. */
uint8_t proto_command_len(uint8_t id);

/* Little-endian field access. */
static inline uint16_t proto_get_u16(const uint8_t *p) { return (uint16_t)p[0] | ((uint16_t)p[1] << 8); }
static inline uint32_t proto_get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline void proto_put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void proto_put_u32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
#endif
