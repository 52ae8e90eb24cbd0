/*
 * smric_serial_bridge: the C reference device behind a pty, for the plant emulator.
 *
 *   smric_serial_bridge [-d device_id] [-c counts_per_rev] [-r sample_rate_hz]
 *                       [-D drop] [-C corrupt] [-U duplicate] [-L delay] [-T delay_s] [-s seed] PATH
 *
 * PATH: if it is an existing terminal device it is opened as the port; otherwise the bridge
 * creates a pty (posix_openpt), puts it in raw mode and makes PATH a symlink to its slave, which
 * the host opens (like socat's PTY,link=PATH).  The protocol runs on that port through
 * smric_proto.c; the parent process runs the plant and talks to the bridge in fixed records:
 *
 *   stdout, bridge -> parent, 16 bytes little-endian: kind:u8 flags:u8 seq:u16 f0 f1 f2:float32
 *     kind 0 READY   (port open, PATH usable)
 *     kind 1 OUTPUT  f0..f2 = u1..u3 [MU] to apply, seq = command seq, flags = device state
 *     kind 2 CONFIG  f0 = period [s], f1 = watchdog [s], flags = device state
 *   stdin, parent -> bridge, 12 bytes little-endian: kind:u8 status:u8 pad:u16 theta:i32 psi:i32
 *     kind 1 SAMPLE  send a SAMPLE with these encoder counts and status byte
 *     kind 2 CLOSE   close the port and exit (a pulled cable); EOF on stdin does the same
 *
 * Faults (-D, -C, -U, -L: probabilities per SAMPLE frame; -s seed): drop, flip one bit, send
 * twice, hold back by -T seconds (default 0.005; it then arrives late and out of order).
 * POSIX calls live here only; smric_proto.c has none.
 */
#define _XOPEN_SOURCE 600
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "smric_proto.h"

static uint32_t rng_state = 1u;
static double rnd(void) /* xorshift32, uniform in [0, 1) */
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return (double)rng_state / 4294967296.0;
}

/* Held-back frames for the delay fault (a full ring drops the frame instead). */
#define DELAY_SLOTS 64
static uint8_t delayed[DELAY_SLOTS][SMRIC_MAX_WIRE];
static size_t delayed_len[DELAY_SLOTS];
static uint32_t delayed_due[DELAY_SLOTS];

static uint32_t now_us(const struct timespec *t0)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint32_t)((t.tv_sec - t0->tv_sec) * 1000000L + (t.tv_nsec - t0->tv_nsec) / 1000L);
}

static void port_write(int fd, const uint8_t *p, size_t n)
{
    while (n > 0) {
        ssize_t k = write(fd, p, n);
        if (k < 0) {
            if (errno == EINTR) continue;
            return; /* host not reading (EAGAIN) or gone: the frame is lost, as on a real wire */
        }
        p += k;
        n -= (size_t)k;
    }
}

static void hold(const uint8_t *p, size_t n, uint32_t due)
{
    int i;
    for (i = 0; i < DELAY_SLOTS; i++)
        if (delayed_len[i] == 0) {
            memcpy(delayed[i], p, n);
            delayed_len[i] = n;
            delayed_due[i] = due;
            return;
        }
}

static void release_due(int fd, uint32_t t)
{
    int i;
    for (i = 0; i < DELAY_SLOTS; i++)
        if (delayed_len[i] && (int32_t)(t - delayed_due[i]) >= 0) {
            port_write(fd, delayed[i], delayed_len[i]);
            delayed_len[i] = 0;
        }
}

static int write_all(int fd, const uint8_t *p, size_t n)
{
    while (n > 0) {
        ssize_t k = write(fd, p, n);
        if (k < 0) {
            if (errno == EINTR) continue;
            return -1;
        }
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

static void put_f32(uint8_t *p, float f)
{
    uint32_t u;
    memcpy(&u, &f, 4);
    p[0] = (uint8_t)u; p[1] = (uint8_t)(u >> 8); p[2] = (uint8_t)(u >> 16); p[3] = (uint8_t)(u >> 24);
}

static int record(uint8_t kind, uint8_t flags, uint16_t seq, float f0, float f1, float f2)
{
    uint8_t r[16];
    r[0] = kind; r[1] = flags; r[2] = (uint8_t)seq; r[3] = (uint8_t)(seq >> 8);
    put_f32(r + 4, f0); put_f32(r + 8, f1); put_f32(r + 12, f2);
    return write_all(STDOUT_FILENO, r, sizeof r);
}

static void make_raw(int fd)
{
    struct termios t;
    if (tcgetattr(fd, &t) != 0) return;
    t.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON);
    t.c_oflag &= ~(tcflag_t)OPOST;
    t.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= ~(tcflag_t)(CSIZE | PARENB);
    t.c_cflag |= CS8;
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    tcsetattr(fd, TCSANOW, &t);
}

int main(int argc, char **argv)
{
    static smric_device_t dev;
    static uint8_t out[2048], in[256];
    uint8_t rec[12];
    size_t rec_n = 0;
    double p_drop = 0, p_corrupt = 0, p_dup = 0, p_delay = 0, delay_s = 0.005;
    unsigned long device_id = 1, cpr = 4096, rate = 1000;
    const char *path;
    int opt, fd, slave = -1, linked = 0;
    struct timespec t0;
    struct stat st;
    uint32_t next_hb = 0, last_period = 0;
    uint16_t last_wd = 0, last_seq = 0;
    int16_t last_q[3] = {0, 0, 0};
    uint8_t last_state = 0xFF;

    while ((opt = getopt(argc, argv, "d:c:r:D:C:U:L:T:s:")) != -1) {
        switch (opt) {
        case 'd': device_id = strtoul(optarg, NULL, 0); break;
        case 'c': cpr = strtoul(optarg, NULL, 0); break;
        case 'r': rate = strtoul(optarg, NULL, 0); break;
        case 'D': p_drop = atof(optarg); break;
        case 'C': p_corrupt = atof(optarg); break;
        case 'U': p_dup = atof(optarg); break;
        case 'L': p_delay = atof(optarg); break;
        case 'T': delay_s = atof(optarg); break;
        case 's': rng_state = (uint32_t)strtoul(optarg, NULL, 0) | 1u; break;
        default:
            fprintf(stderr, "usage: %s [-d id] [-c counts_per_rev] [-r rate_hz] [-D p] [-C p] [-U p] [-L p] [-T s] [-s seed] PATH\n",
                    argv[0]);
            return 2;
        }
    }
    if (optind != argc - 1 || rate == 0 || rate > 0xFFFFu) {
        fprintf(stderr, "smric_serial_bridge: give one PATH (and a sample rate in 1..65535 Hz)\n");
        return 2;
    }
    path = argv[optind];
    signal(SIGPIPE, SIG_IGN);
    if (stat(path, &st) == 0 && S_ISCHR(st.st_mode)) {
        fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK);
        if (fd < 0) {
            fprintf(stderr, "smric_serial_bridge: cannot open %s: %s\n", path, strerror(errno));
            return 1;
        }
        make_raw(fd);
    } else {
        const char *name;
        fd = posix_openpt(O_RDWR | O_NOCTTY);
        if (fd < 0 || grantpt(fd) != 0 || unlockpt(fd) != 0 || (name = ptsname(fd)) == NULL) {
            fprintf(stderr, "smric_serial_bridge: cannot create a pty: %s\n", strerror(errno));
            return 1;
        }
        slave = open(name, O_RDWR | O_NOCTTY); /* kept open: raw mode sticks, no EIO while the host is away */
        if (slave >= 0) make_raw(slave);
        fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
        if (lstat(path, &st) == 0 && S_ISLNK(st.st_mode)) unlink(path);
        if (symlink(name, path) != 0) {
            fprintf(stderr, "smric_serial_bridge: cannot link %s -> %s: %s\n", path, name, strerror(errno));
            return 1;
        }
        linked = 1;
    }
    smric_device_init(&dev, (uint32_t)device_id, (uint32_t)cpr, (uint16_t)rate);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    if (record(0, 0, 0, 0.0f, 0.0f, 0.0f) != 0) return 1;

    for (;;) {
        struct pollfd pf[2];
        uint32_t t;
        size_t n;
        int16_t q[3];
        pf[0].fd = fd; pf[0].events = POLLIN; pf[0].revents = 0;
        pf[1].fd = STDIN_FILENO; pf[1].events = POLLIN; pf[1].revents = 0;
        if (poll(pf, 2, 1) < 0 && errno != EINTR) break;
        t = now_us(&t0);
        n = 0;
        if (pf[0].revents & POLLIN) {
            ssize_t k = read(fd, in, sizeof in); /* <= 256 bytes -> <= 30 replies: fits in out */
            if (k > 0) n = smric_device_receive(&dev, in, (size_t)k, t, out, sizeof out);
        }
        if (n == 0) n = smric_device_tick(&dev, t, out, sizeof out);
        if ((int32_t)(t - next_hb) >= 0) {
            n += smric_device_heartbeat(&dev, t, out + n, sizeof out - n);
            next_hb = t + SMRIC_HEARTBEAT_INTERVAL_US;
        }
        if (n) port_write(fd, out, n);
        release_due(fd, t);

        if (dev.period_us != last_period || dev.watchdog_ms != last_wd) {
            last_period = dev.period_us;
            last_wd = dev.watchdog_ms;
            if (record(2, dev.state, 0, (float)dev.period_us * 1e-6f, (float)dev.watchdog_ms * 1e-3f, 0.0f)) break;
        }
        smric_device_output(&dev, q);
        if (dev.state != last_state || dev.cmd_seq != last_seq || memcmp(q, last_q, sizeof q) != 0) {
            last_state = dev.state;
            last_seq = dev.cmd_seq;
            memcpy(last_q, q, sizeof q);
            if (record(1, dev.state, dev.cmd_seq, smric_q_to_mu(q[0]), smric_q_to_mu(q[1]), smric_q_to_mu(q[2])))
                break;
        }

        if (pf[1].revents & (POLLIN | POLLHUP)) {
            ssize_t k = read(STDIN_FILENO, rec + rec_n, sizeof rec - rec_n);
            if (k <= 0) break; /* parent gone */
            rec_n += (size_t)k;
            if (rec_n == sizeof rec) {
                rec_n = 0;
                if (rec[0] == 2) break;
                if (rec[0] == 1) {
                    int32_t th = (int32_t)((uint32_t)rec[4] | ((uint32_t)rec[5] << 8) | ((uint32_t)rec[6] << 16)
                                           | ((uint32_t)rec[7] << 24));
                    int32_t ps = (int32_t)((uint32_t)rec[8] | ((uint32_t)rec[9] << 8) | ((uint32_t)rec[10] << 16)
                                           | ((uint32_t)rec[11] << 24));
                    n = smric_device_sample(&dev, th, ps, rec[1], now_us(&t0), out, sizeof out);
                    if (n && !(p_drop > 0 && rnd() < p_drop)) {
                        if (p_corrupt > 0 && rnd() < p_corrupt)
                            out[(size_t)(rnd() * (double)(n - 1))] ^= (uint8_t)(1u << (unsigned)(rnd() * 8.0));
                        if (p_delay > 0 && rnd() < p_delay) {
                            hold(out, n, now_us(&t0) + (uint32_t)(delay_s * 1e6));
                        } else {
                            port_write(fd, out, n);
                            if (p_dup > 0 && rnd() < p_dup) port_write(fd, out, n);
                        }
                    }
                }
            }
        }
    }
    close(fd);
    if (slave >= 0) close(slave);
    if (linked) unlink(path);
    return 0;
}
