/* cbrc firmware for the prototype: ATmega328P (Arduino UNO) at 16 MHz, two steppers through
 * two L293D, UART at 250000 baud, the protocol of docs/protocol.md.
 *
 * Time: Timer2 at clk/8 = 2 MHz (0.5 us ticks), extended to 32 bits by its overflow interrupt.
 * Steps: one Timer1 one-shot interrupt runs the due steps of both axes and arms itself for the
 * next one; each axis executes its queue of (interval, count, add) segments. Pins: firmware/README.md.
 * Safety: a software watchdog stops and de-energizes the motors when no valid frame came for
 * WATCHDOG_MS while enabled; the AVR's hardware watchdog resets a hung firmware (the pins then
 * float low: coils off). */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <string.h>
#include "proto.h"

#ifndef BUILD_ID
#define BUILD_ID 0ul
#endif
#ifndef HALF_STEP
#define HALF_STEP 0
#endif

#define CLOCK_HZ 2000000ul
#define QUEUE_CAPACITY 16u
#define WATCHDOG_MS 250u
#define WATCHDOG_TICKS ((uint32_t)WATCHDOG_MS * (CLOCK_HZ / 1000ul))
#define STEP_TOLERANCE_TICKS 200u
/* The shortest step interval accepted (ticks): above this rate on both axes the step interrupt
 * would starve the main loop. */
#ifndef MIN_INTERVAL_TICKS
#define MIN_INTERVAL_TICKS 200u
#endif
/* A step due within this many ticks is waited for in the interrupt instead of rescheduled
 * (setting a compare just ahead of the counter could miss it). */
#define MARGIN_TICKS 24
/* A late segment on an idle axis starts this long after its command (docs/protocol.md). */
#define LATE_START_TICKS (2u * MARGIN_TICKS)

#define FLAG_ENABLED 1u
#define FLAG_AXIS0_MOVING 2u
#define FLAG_AXIS1_MOVING 4u
/* The step counters were set by SetPosition since boot (they count in the host's frame). */
#define FLAG_POSITION_SET 8u
#define FAULT_WATCHDOG 1u
#define FAULT_ESTOP 2u
#define FAULT_RX_OVERFLOW 4u
#define FAULT_STEP_LATE 8u
#define FAULT_OVERRUN 16u
/* Faults that stop the motors and refuse Enable and QueueStep until Reset. */
#define FAULT_BLOCKING (FAULT_WATCHDOG | FAULT_ESTOP | FAULT_OVERRUN)
/* A step this late means the step interrupt cannot keep up (the rate is above the maximum). */
#define OVERRUN_TICKS 2000u

#if HALF_STEP
#define PHASES 8u
#define STEP_MODE 2u
static const uint8_t phase_pattern[8] = {0x1, 0x5, 0x4, 0x6, 0x2, 0xA, 0x8, 0x9};
#else
#define PHASES 4u
#define STEP_MODE 1u
/* Coil inputs IN1..IN4 as bits 0..3: 1010, 0110, 0101, 1001 (IN1 IN2 IN3 IN4). */
static const uint8_t phase_pattern[4] = {0x5, 0x6, 0xA, 0x9};
#endif

typedef struct {
    uint32_t interval;
    uint16_t count;
    int16_t add;
    uint8_t dir;
} segment_t;

typedef struct {
    segment_t q[QUEUE_CAPACITY];
    uint8_t head, len;
    uint8_t running;
    uint16_t remaining;
    int32_t interval;
    int16_t add;
    int8_t dir;
    uint8_t phase;
    uint32_t next_time, last_time;
    int32_t position;
} axis_t;

static volatile axis_t axes[2];
static volatile uint16_t late_steps;
static volatile uint8_t faults;
static uint8_t enabled;
/* Set by SetPosition; zero at boot (as the counters): a host that connects later can tell
 * counters it may take as the motors' position from ones that count from a reset. */
static uint8_t position_set;

/* ---- time ----
 * The clock is Timer2 at clk/8 (2 MHz), its 8-bit counter extended by its overflow interrupt.
 * Timer1 (also clk/8) is only a one-shot for the next step (TCNT1 restarted from 0 each time):
 * a relative delay, not a compare against a free-running counter, because simavr 1.6 restarts
 * a normal-mode timer whenever OCR1x is written; relative one-shots behave the same there and
 * on the chip. */
static volatile uint32_t clock_ovf;

static uint32_t now_locked(void) {
    uint32_t hi = clock_ovf;
    uint8_t lo = TCNT2;
    if ((TIFR2 & _BV(TOV2)) && lo < 0x80u) hi++;
    return (hi << 8) | lo;
}

static uint32_t now_ticks(void) {
    uint8_t s = SREG;
    cli();
    uint32_t t = now_locked();
    SREG = s;
    return t;
}

ISR(TIMER2_OVF_vect) { clock_ovf++; }

/* ---- coils ---- */
static void write_coils(uint8_t axis, uint8_t pattern) {
    if (axis == 0) PORTD = (uint8_t)((PORTD & 0x0Fu) | (uint8_t)(pattern << 4));
    else PORTB = (uint8_t)((PORTB & 0xF0u) | (pattern & 0x0Fu));
}

static void coils_enable(uint8_t on) {
    uint8_t s = SREG;
    cli();
    if (on) {
        write_coils(0, phase_pattern[axes[0].phase]);
        write_coils(1, phase_pattern[axes[1].phase]);
        PORTC |= 0x03u;
    } else {
        PORTC &= (uint8_t)~0x03u;
        write_coils(0, 0);
        write_coils(1, 0);
    }
    SREG = s;
}

/* ---- stepping (interrupt context) ---- */
static uint8_t load_next(volatile axis_t *a) {
    if (a->len == 0) {
        a->running = 0;
        return 0;
    }
    volatile segment_t *s = &a->q[a->head];
    a->head = (uint8_t)((a->head + 1u) % QUEUE_CAPACITY);
    a->len--;
    a->remaining = s->count;
    a->interval = (int32_t)s->interval;
    a->add = s->add;
    a->dir = s->dir ? 1 : -1;
    a->next_time = a->last_time + (uint32_t)a->interval;
    a->running = 1;
    return 1;
}

/* Arms Timer1 to fire `ahead` ticks from now, a little early (the interrupt waits the rest). */
static void program_oneshot(int32_t ahead) {
    int32_t d = ahead - MARGIN_TICKS / 2;
    if (d < 1) d = 1;
    if (d > 0xFFF0) d = 0xFFF0;
    TCNT1 = 0;
    OCR1A = (uint16_t)d;
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);
}

static void overrun(void) {
    axes[0].len = axes[1].len = 0;
    axes[0].running = axes[1].running = 0;
    faults |= FAULT_OVERRUN;
}

static void step_axis(volatile axis_t *a, uint8_t axis) {
    uint32_t late = now_locked() - a->next_time;
    if (late > STEP_TOLERANCE_TICKS) {
        if (late_steps != 0xFFFFu) late_steps++;
        faults |= FAULT_STEP_LATE;
        if (late > OVERRUN_TICKS) {
            overrun();
            return;
        }
    }
    a->phase = (uint8_t)((a->phase + (uint8_t)a->dir) & (PHASES - 1u));
    write_coils(axis, phase_pattern[a->phase]);
    a->position += a->dir;
    a->last_time = a->next_time;
    if (--a->remaining == 0) {
        load_next(a);
    } else {
        a->interval += a->add;
        a->next_time += (uint32_t)a->interval;
    }
}

/* Runs the steps that are due (interrupts off) and arms the one-shot for the next one. At most
 * four steps per call, so the clock's overflow interrupt is never held off for long. */
static void run_steps(void) {
    for (uint8_t n = 0;; n++) {
        uint32_t now = now_locked();
        int8_t best = -1;
        int32_t best_ahead = 0;
        for (uint8_t i = 0; i < 2; i++) {
            if (!axes[i].running) continue;
            int32_t ahead = (int32_t)(axes[i].next_time - now);
            if (best < 0 || ahead < best_ahead) {
                best = (int8_t)i;
                best_ahead = ahead;
            }
        }
        if (best < 0) {
            TIMSK1 = 0;
            return;
        }
        if (best_ahead > MARGIN_TICKS || n >= 4) {
            program_oneshot(best_ahead);
            return;
        }
        volatile axis_t *a = &axes[(uint8_t)best];
        while ((int32_t)(a->next_time - now_locked()) > 0) {
        }
        step_axis(a, (uint8_t)best);
    }
}

ISR(TIMER1_COMPA_vect) { run_steps(); }

static void clear_queues(void) {
    uint8_t s = SREG;
    cli();
    for (uint8_t i = 0; i < 2; i++) {
        axes[i].len = 0;
        axes[i].running = 0;
    }
    TIMSK1 = 0;
    SREG = s;
}

static void motors_off(void) {
    clear_queues();
    coils_enable(0);
    enabled = 0;
}

/* ---- UART ---- */
static volatile uint8_t rx_ring[64];
static volatile uint8_t rx_head, rx_tail;

ISR(USART_RX_vect) {
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & 63u);
    if (next == rx_tail) {
        faults |= FAULT_RX_OVERFLOW;
        return;
    }
    rx_ring[rx_head] = b;
    rx_head = next;
}

static void uart_init(void) {
    UBRR0H = 0;
    UBRR0L = 3; /* 16 MHz / (16 * (3 + 1)) = 250000 baud exactly */
    UCSR0A = 0;
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
}

static void uart_send(const uint8_t *p, uint8_t n) {
    while (n--) {
        while (!(UCSR0A & _BV(UDRE0))) {
        }
        UDR0 = *p++;
    }
}

/* ---- commands ---- */
static proto_link_t link;
static proto_decoder_t decoder;
static uint32_t last_valid_ticks;

static uint8_t handle(const uint8_t *p, uint8_t *r) {
    uint32_t t = now_ticks();
    switch (p[0]) {
    case CMD_IDENTIFY:
        r[0] = RSP_IDENTIFY;
        proto_put_u16(r + 1, PROTO_VERSION);
        proto_put_u32(r + 3, (uint32_t)BUILD_ID);
        proto_put_u32(r + 7, CLOCK_HZ);
        r[11] = QUEUE_CAPACITY;
        proto_put_u16(r + 12, WATCHDOG_MS);
        r[14] = STEP_MODE;
        r[15] = 2;
        return 16;
    case CMD_GET_CLOCK:
        r[0] = RSP_CLOCK;
        proto_put_u32(r + 1, t);
        return 5;
    case CMD_GET_STATUS: {
        uint8_t s = SREG;
        cli();
        uint8_t flags = (uint8_t)((enabled ? FLAG_ENABLED : 0u) | (axes[0].running ? FLAG_AXIS0_MOVING : 0u) |
                                  (axes[1].running ? FLAG_AXIS1_MOVING : 0u) |
                                  (position_set ? FLAG_POSITION_SET : 0u));
        r[0] = RSP_STATUS;
        proto_put_u32(r + 1, now_locked());
        r[5] = flags;
        r[6] = faults;
        r[7] = (uint8_t)(QUEUE_CAPACITY - axes[0].len);
        r[8] = (uint8_t)(QUEUE_CAPACITY - axes[1].len);
        proto_put_u16(r + 9, decoder.errors);
        proto_put_u16(r + 11, late_steps);
        SREG = s;
        return 13;
    }
    case CMD_GET_POSITION: {
        uint8_t s = SREG;
        cli();
        r[0] = RSP_POSITION;
        proto_put_u32(r + 1, now_locked());
        proto_put_u32(r + 5, (uint32_t)axes[0].position);
        proto_put_u32(r + 9, (uint32_t)axes[1].position);
        SREG = s;
        return 13;
    }
    case CMD_ENABLE:
        if (faults & FAULT_BLOCKING) goto reject_fault;
        enabled = 1;
        coils_enable(1);
        goto done;
    case CMD_DISABLE:
        motors_off();
        goto done;
    case CMD_ESTOP:
        motors_off();
        faults |= FAULT_ESTOP;
        goto done;
    case CMD_RESET:
        motors_off();
        faults = 0;
        late_steps = 0;
        goto done;
    case CMD_SET_STEP_CLOCK: {
        uint8_t axis = p[1];
        if (axis > 1) { r[2] = REJ_BAD_AXIS; goto reject; }
        uint8_t s = SREG;
        cli();
        if (axes[axis].running || axes[axis].len) {
            SREG = s;
            r[2] = REJ_BUSY;
            goto reject;
        }
        axes[axis].last_time = proto_get_u32(p + 2);
        SREG = s;
        goto done;
    }
    case CMD_SET_POSITION: {
        uint8_t s = SREG;
        cli();
        if (axes[0].running || axes[0].len || axes[1].running || axes[1].len) {
            SREG = s;
            r[2] = REJ_BUSY;
            goto reject;
        }
        axes[0].position = (int32_t)proto_get_u32(p + 1);
        axes[1].position = (int32_t)proto_get_u32(p + 5);
        position_set = 1;
        SREG = s;
        goto done;
    }
    case CMD_QUEUE_STEP: {
        uint8_t axis = p[1];
        uint32_t interval = proto_get_u32(p + 3);
        uint16_t count = proto_get_u16(p + 7);
        int16_t add = (int16_t)proto_get_u16(p + 9);
        if (axis > 1) { r[2] = REJ_BAD_AXIS; goto reject; }
        int32_t last = (int32_t)interval + ((int32_t)count - 1) * add;
        if (interval < MIN_INTERVAL_TICKS || interval > 0x7FFFFFFFul || count == 0 || last < (int32_t)MIN_INTERVAL_TICKS) {
            r[2] = REJ_BAD_ARGUMENT;
            goto reject;
        }
        if (faults & FAULT_BLOCKING) goto reject_fault;
        if (!enabled) { r[2] = REJ_NOT_ENABLED; goto reject; }
        volatile axis_t *a = &axes[axis];
        uint8_t s = SREG;
        cli();
        if (a->len == QUEUE_CAPACITY) {
            SREG = s;
            r[2] = REJ_QUEUE_FULL;
            goto reject;
        }
        volatile segment_t *q = &a->q[(uint8_t)((a->head + a->len) % QUEUE_CAPACITY)];
        q->interval = interval;
        q->count = count;
        q->add = add;
        q->dir = p[2];
        a->len++;
        uint32_t start_delay = 0;
        if (!a->running) {
            load_next(a);
            /* A first step already past the tolerance (the host queued too late or never set
             * the step clock): start LATE_START_TICKS from now instead of a burst of catch-up
             * steps, count it, and tell the host by how much every later step moved. */
            uint32_t now = now_locked();
            if ((int32_t)(now - a->next_time) > (int32_t)STEP_TOLERANCE_TICKS) {
                if (late_steps != 0xFFFFu) late_steps++;
                faults |= FAULT_STEP_LATE;
                uint32_t at = now + LATE_START_TICKS;
                start_delay = at - a->next_time;
                a->next_time = at;
                a->last_time = a->next_time - (uint32_t)a->interval;
            }
            run_steps();
        }
        uint8_t free_slots = (uint8_t)(QUEUE_CAPACITY - a->len);
        SREG = s;
        r[0] = RSP_QUEUED;
        r[1] = axis;
        r[2] = free_slots;
        proto_put_u32(r + 3, start_delay);
        return 7;
    }
    default:
        r[2] = REJ_UNKNOWN_COMMAND;
        goto reject;
    }
done:
    r[0] = RSP_DONE;
    proto_put_u32(r + 1, t);
    return 5;
reject_fault:
    r[2] = REJ_FAULT_LATCHED;
reject:
    r[0] = RSP_REJECTED;
    r[1] = p[0];
    return 3;
}

static void on_frame(uint8_t seq, const uint8_t *payload, uint8_t len, void *ctx) {
    (void)ctx;
    const uint8_t *reply;
    uint8_t reply_len;
    uint8_t action = proto_link_on_frame(&link, seq, payload, len, &reply, &reply_len);
    if (link.synced) last_valid_ticks = now_ticks();
    if (action == LINK_EXECUTE) {
        uint8_t r[PROTO_MAX_PAYLOAD];
        uint8_t n = handle(payload, r);
        reply = proto_link_complete(&link, seq, r, n, &reply_len);
    }
    uart_send(reply, reply_len);
}

int main(void) {
    MCUSR = 0;
    wdt_disable();
    /* Coil pins and enables as outputs, low. */
    DDRD |= 0xF0u;
    DDRB |= 0x0Fu;
    DDRC |= 0x07u;
    PORTD &= 0x0Fu;
    PORTB &= 0xF0u;
    PORTC &= (uint8_t)~0x03u;
    uart_init();
    TCCR1A = 0;
    TCCR1B = _BV(CS11); /* normal mode, clk/8: the step one-shot (restarted from 0 each time) */
    TIMSK1 = 0;
    TCCR2A = 0;
    TCCR2B = _BV(CS21); /* clk/8: the clock */
    PORTC |= _BV(2);    /* clock-start marker on PC2 (A2): the simulator's time origin */
    TIMSK2 = _BV(TOIE2);
    proto_decoder_init(&decoder);
    proto_link_init(&link);
    wdt_enable(WDTO_250MS);
    sei();
    for (;;) {
        wdt_reset();
        /* One frame's worth of bytes at most, then the watchdogs again: a host that keeps the
         * receive ring busy must not starve them. */
        for (uint8_t n = 0; n < PROTO_MAX_FRAME && rx_tail != rx_head; n++) {
            uint8_t b = rx_ring[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1u) & 63u);
            proto_decoder_push(&decoder, b, on_frame, 0);
        }
        if (enabled && (uint32_t)(now_ticks() - last_valid_ticks) > WATCHDOG_TICKS) {
            motors_off();
            faults |= FAULT_WATCHDOG;
        }
    }
}
