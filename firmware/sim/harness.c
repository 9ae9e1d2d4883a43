/* cbrc-sim: runs the cbrc firmware ELF in simavr (ATmega328P, 16 MHz) with UART0 on a
 * pseudo-terminal and watches the coil pins of both axes.
 *
 *   cbrc-sim FIRMWARE.elf [--log FILE] [--no-realtime]
 *
 * Prints "PTY <path>" on stdout (one line, flushed) once the UART is on the pty. Every step
 * seen on the coil pins (a change of an axis's 4-bit coil pattern to a neighbouring phase) is
 * logged to FILE as "<cycle> <axis> <position> <pattern>" (cycle: simulated CPU cycles at
 * 16 MHz; position: signed steps counted from the pins). The log is flushed every 10 ms of
 * simulated time and at exit. The first line "clock0 <cycle>" is the cycle at which the
 * firmware started its clock (its PC2 marker): MCU tick t is cycle clock0 + 8 t. On SIGTERM/SIGINT a summary goes to stderr:
 * "axis <n> steps <count> position <pos> transitions <pin changes>".
 * The pty bridge is the harness's own (not simavr's uart_pty thread): bytes are moved between
 * the pty and the simulated UART in the simulation loop every 0.1 ms of simulated time, so the
 * latency is that of a real UART plus at most 0.1 ms, and no thread touches the simulator.
 * By default the simulation is paced to the wall clock (it never runs ahead of real time), so
 * the firmware's watchdog and the host's timers agree; --no-realtime runs as fast as it can. */
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <termios.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "avr_ioport.h"
#include "avr_uart.h"

static volatile sig_atomic_t stop_requested;
static void on_signal(int sig) { (void)sig; stop_requested = 1; }

typedef struct {
    int axis;
    int shift;          /* bit of IN1 in the port */
    uint8_t last;       /* last coil pattern */
    uint8_t last_phase; /* index in the half-step table of the last non-zero pattern, 0xFF none */
    long steps, transitions, position, bad;
} axis_watch_t;

static avr_t *avr;
static FILE *logf;
static axis_watch_t watch[2] = {{0, 4, 0, 0xFF, 0, 0, 0, 0}, {1, 0, 0, 0xFF, 0, 0, 0, 0}};
/* Half-step sequence; the full-step patterns are its odd entries. */
static const uint8_t half_table[8] = {0x1, 0x5, 0x4, 0x6, 0x2, 0xA, 0x8, 0x9};

static uint64_t clock0_cycle;
static int clock0_seen;

/* PC2 rises right after the firmware starts Timer1: the origin of its clock. */
static void on_port_c(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (!clock0_seen && (value & 0x04u)) {
        clock0_seen = 1;
        clock0_cycle = avr->cycle;
        if (logf) fprintf(logf, "clock0 %llu\n", (unsigned long long)clock0_cycle);
    }
}

/* The pty bridge. */
static int pty_master = -1;
static avr_irq_t *uart_in;
static int uart_xon = 1;
static uint8_t rx_buf[4096];
static size_t rx_len, rx_done;
static long tx_dropped;

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    uint8_t b = (uint8_t)value;
    if (write(pty_master, &b, 1) != 1) tx_dropped++;
}
static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param;
    uart_xon = 1;
}
static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param;
    uart_xon = 0;
}

static int bridge_open(char *name) {
    int slave;
    if (openpty(&pty_master, &slave, name, NULL, NULL) < 0) return -1;
    struct termios t;
    tcgetattr(slave, &t);
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    close(slave); /* the host opens it by name */
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    uint32_t f = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &f);
    f &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &f);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
    return 0;
}

/* Host -> AVR: read what the pty has, feed the UART while its input fifo has room. */
static void bridge_poll(void) {
    if (rx_done == rx_len) {
        rx_done = rx_len = 0;
        ssize_t n = read(pty_master, rx_buf, sizeof rx_buf);
        if (n > 0) rx_len = (size_t)n;
    }
    while (uart_xon && rx_done < rx_len) avr_raise_irq(uart_in, rx_buf[rx_done++]);
}

static int phase_of(uint8_t pattern) {
    for (int i = 0; i < 8; i++)
        if (half_table[i] == pattern) return i;
    return -1;
}

static void on_port(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    axis_watch_t *w = param;
    uint8_t pattern = (uint8_t)((value >> w->shift) & 0x0F);
    if (pattern == w->last) return;
    uint8_t diff = pattern ^ w->last;
    while (diff) {
        w->transitions += diff & 1;
        diff >>= 1;
    }
    w->last = pattern;
    if (pattern == 0) return; /* coils off */
    int ph = phase_of(pattern);
    if (ph < 0) {
        w->bad++;
        return;
    }
    if (w->last_phase != 0xFF) {
        int d = (ph - w->last_phase + 8) % 8;
        int delta = (d == 1 || d == 2) ? 1 : (d == 7 || d == 6) ? -1 : 0;
        if (delta != 0) {
            w->steps++;
            w->position += delta;
            if (logf)
                fprintf(logf, "%llu %d %ld %x\n", (unsigned long long)avr->cycle, w->axis, w->position, pattern);
        } else if (d != 0) {
            w->bad++;
        }
    }
    w->last_phase = (uint8_t)ph;
}

static double wall_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
    const char *elf = NULL, *log_path = NULL;
    int realtime = 1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--log") && i + 1 < argc) log_path = argv[++i];
        else if (!strcmp(argv[i], "--no-realtime")) realtime = 0;
        else if (argv[i][0] != '-' && !elf) elf = argv[i];
        else {
            fprintf(stderr, "cbrc-sim: unknown argument %s (usage: cbrc-sim FIRMWARE.elf [--log FILE] [--no-realtime])\n",
                    argv[i]);
            return 2;
        }
    }
    if (!elf) {
        fprintf(stderr, "usage: cbrc-sim FIRMWARE.elf [--log FILE] [--no-realtime]\n");
        return 2;
    }
    /* simavr and uart_pty print progress on stdout: keep stdout for our one line. */
    fflush(stdout);
    int saved = dup(1);
    if (saved >= 0) dup2(2, 1);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "cbrc-sim: cannot read firmware %s\n", elf);
        return 1;
    }
    if (!fw.mmcu[0]) strcpy(fw.mmcu, "atmega328p");
    if (!fw.frequency) fw.frequency = 16000000;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "cbrc-sim: unknown part %s\n", fw.mmcu);
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->log = 0;
    if (log_path) {
        logf = fopen(log_path, "w");
        if (!logf) {
            fprintf(stderr, "cbrc-sim: cannot write %s\n", log_path);
            return 1;
        }
    }
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), IOPORT_IRQ_PIN_ALL), on_port, &watch[0]);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_PIN_ALL), on_port, &watch[1]);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), IOPORT_IRQ_PIN_ALL), on_port_c, NULL);

    char pty_name[256];
    if (bridge_open(pty_name) != 0) {
        fprintf(stderr, "cbrc-sim: cannot open a pseudo-terminal: %s\n", strerror(errno));
        return 1;
    }
    fflush(stdout);
    if (saved >= 0) {
        dup2(saved, 1);
        close(saved);
    }
    printf("PTY %s\n", pty_name);
    fflush(stdout);

    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);
    double t0 = wall_s();
    uint64_t next_check = 0, next_flush = 0;
    const uint64_t hz = fw.frequency;
    while (!stop_requested) {
        int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
            fprintf(stderr, "cbrc-sim: cpu stopped (state %d) at cycle %llu\n", st, (unsigned long long)avr->cycle);
            break;
        }
        if (avr->cycle >= next_check) {
            next_check = avr->cycle + hz / 10000; /* every 0.1 ms simulated */
            bridge_poll();
            if (realtime) {
                double ahead = (double)avr->cycle / (double)hz - (wall_s() - t0);
                if (ahead > 0.0002) usleep((useconds_t)(ahead * 1e6));
            }
            if (logf && avr->cycle >= next_flush) {
                next_flush = avr->cycle + hz / 100;
                fflush(logf);
            }
        }
    }
    if (logf) fclose(logf);
    double sim_s = (double)avr->cycle / (double)hz;
    for (int i = 0; i < 2; i++)
        fprintf(stderr, "axis %d steps %ld position %ld transitions %ld bad %ld\n", i, watch[i].steps, watch[i].position,
                watch[i].transitions, watch[i].bad);
    fprintf(stderr, "simulated %.3f s in %.3f s wall\n", sim_s, wall_s() - t0);
    if (tx_dropped) fprintf(stderr, "cbrc-sim: %ld bytes to the host dropped (pty full)\n", tx_dropped);
    return 0;
}
