/* levsim_udp_peer: the generated controller as a hosted "DSP board" on UDP.
 *
 *   levsim_udp_peer --bind HOST:PORT [--peer HOST:PORT] [--fifo PRIO | --no-fifo] [--json] [--quiet]
 *
 * Receives SensorDatagrams (72 bytes) from levsim-bridge, answers each with a
 * CommandDatagram (44 bytes) computed by levsim_controller_step, from the same
 * socket. Takes ζ only from --peer, else from the first valid sender ("foreign"
 * otherwise); wrong size/magic or non-finite ζ are "malformed". Exits 0 200 ms
 * after answering the end-of-run ζ (flags bit 5), meanwhile answering re-sends of
 * that seq (other ζ are then ignored), and on SIGINT/SIGTERM; 1 on bind failure or
 * no ζ within 30 s; 2 on bad arguments. --json: the counters as one JSON line on
 * stdout at exit; else a summary on stderr unless --quiet.
 * Real time as levsim's own processes: SCHED_FIFO 50 (--fifo PRIO) and mlockall, best
 * effort, said on stderr. Wire format: little-endian, packed. Build: see Makefile (make host).
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif
#include <errno.h>
#include <math.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "levsim_controller.h"

#define SENSOR_MAGIC 0x315A564Cu  /* "LVZ1" */
#define COMMAND_MAGIC 0x3155564Cu /* "LVU1" */
#define SENSOR_LEN 72
#define COMMAND_LEN 44
#define FLAG_END_OF_RUN (1u << 5)
#define FIRST_ZETA_TIMEOUT_MS 30000
#define LINGER_MS 200

/* ---- little-endian codec (byte by byte, host-endianness independent) ---- */
static uint64_t get_le(const unsigned char *p, int n)
{
    uint64_t v = 0;
    int i;
    for (i = n - 1; i >= 0; i--) v = (v << 8) | p[i];
    return v;
}
static void put_le(unsigned char *p, uint64_t v, int n)
{
    int i;
    for (i = 0; i < n; i++, v >>= 8) p[i] = (unsigned char)(v & 0xFFu);
}
static double get_f64(const unsigned char *p)
{
    uint64_t bits = get_le(p, 8);
    double d;
    memcpy(&d, &bits, sizeof d);
    return d;
}
static void put_f64(unsigned char *p, double d)
{
    uint64_t bits;
    memcpy(&bits, &d, sizeof bits);
    put_le(p, bits, 8);
}

/* ---- argument parsing: HOST:PORT, [v6addr]:PORT ---- */
static int resolve(const char *spec, int passive, struct sockaddr_storage *out, socklen_t *len)
{
    char host[256];
    const char *colon = strrchr(spec, ':');
    struct addrinfo hints, *res = NULL;
    size_t hl;
    if (!colon || colon == spec || colon[1] == '\0') return -1;
    hl = (size_t)(colon - spec);
    if (hl >= sizeof host) return -1;
    memcpy(host, spec, hl);
    host[hl] = '\0';
    if (hl >= 2 && host[0] == '[' && host[hl - 1] == ']') { /* strip IPv6 brackets */
        memmove(host, host + 1, hl - 2);
        host[hl - 2] = '\0';
    }
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_DGRAM;
    hints.ai_flags = passive ? AI_PASSIVE : 0;
    if (getaddrinfo(host, colon + 1, &hints, &res) != 0 || !res) return -1;
    memcpy(out, res->ai_addr, res->ai_addrlen);
    *len = res->ai_addrlen;
    freeaddrinfo(res);
    return 0;
}

/* Same IP address and port (ignores padding, flow info). */
static int same_addr(const struct sockaddr_storage *a, const struct sockaddr_storage *b)
{
    if (a->ss_family != b->ss_family) return 0;
    if (a->ss_family == AF_INET) {
        const struct sockaddr_in *x = (const void *)a, *y = (const void *)b;
        return x->sin_port == y->sin_port && x->sin_addr.s_addr == y->sin_addr.s_addr;
    }
    if (a->ss_family == AF_INET6) {
        const struct sockaddr_in6 *x = (const void *)a, *y = (const void *)b;
        return x->sin6_port == y->sin6_port &&
               !memcmp(&x->sin6_addr, &y->sin6_addr, sizeof x->sin6_addr);
    }
    return 0;
}

static long long now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* ---- counters and the exit summary ---- */
static struct { unsigned long long answered, repeated, restarts, malformed, foreign; } n;
static int opt_json, opt_quiet;
static volatile sig_atomic_t stop_requested;

static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static int finish(int code)
{
    const char *prec = LEVSIM_REAL_IS_FLOAT ? "f32" : "f64";
    if (opt_json)
        printf("{\"answered\":%llu,\"repeated\":%llu,\"restarts\":%llu,\"malformed\":%llu,"
               "\"foreign\":%llu,\"precision\":\"%s\"}\n",
               n.answered, n.repeated, n.restarts, n.malformed, n.foreign, prec);
    else if (!opt_quiet)
        fprintf(stderr, "levsim_udp_peer: answered %llu, repeated %llu, restarts %llu, "
                "malformed %llu, foreign %llu (%s)\n",
                n.answered, n.repeated, n.restarts, n.malformed, n.foreign, prec);
    fflush(stdout);
    return code;
}

static int usage(const char *why)
{
    fprintf(stderr, "levsim_udp_peer: %s (usage: levsim_udp_peer --bind HOST:PORT "
            "[--peer HOST:PORT] [--fifo PRIO | --no-fifo] [--json] [--quiet])\n", why);
    return 2;
}

/* SCHED_FIFO at prio and locked memory, best effort; what it got, for the log. */
static const char *realtime(int prio)
{
    struct sched_param sp;
    int fifo, locked;
    if (prio <= 0)
        return "SCHED_FIFO not asked";
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = prio;
    fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    if (fifo && locked)
        return "SCHED_FIFO yes, mlockall yes";
    if (fifo)
        return "SCHED_FIFO yes, mlockall no";
    return locked ? "SCHED_FIFO no (not permitted), mlockall yes"
                  : "SCHED_FIFO no (not permitted), mlockall no";
}

int main(int argc, char **argv)
{
    static levsim_controller ctl; /* a few KB: keep it off the stack */
    struct sockaddr_storage bind_a, peer_a, from;
    socklen_t bind_l = 0, peer_l = 0, from_l;
    const char *bind_s = NULL, *peer_s = NULL;
    int have_peer = 0, sock, i, fifo = 50;
    const char *rt;
    int got_first = 0;              /* a valid ζ arrived */
    int ended = 0;                  /* answered the end-of-run ζ */
    uint64_t end_seq = 0;
    long long deadline;             /* first-ζ timeout, then the linger end */
    struct sigaction sa;

    /* Arguments. */
    for (i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--bind") && i + 1 < argc) bind_s = argv[++i];
        else if (!strcmp(argv[i], "--peer") && i + 1 < argc) peer_s = argv[++i];
        else if (!strcmp(argv[i], "--fifo") && i + 1 < argc) {
            fifo = atoi(argv[++i]);
            if (fifo < 1 || fifo > 99) return usage("--fifo takes a priority in 1..99");
        }
        else if (!strcmp(argv[i], "--no-fifo")) fifo = 0;
        else if (!strcmp(argv[i], "--json")) opt_json = 1;
        else if (!strcmp(argv[i], "--quiet")) opt_quiet = 1;
        else return usage("bad argument");
    }
    if (!bind_s) return usage("--bind HOST:PORT is required");
    if (resolve(bind_s, 1, &bind_a, &bind_l) != 0) return usage("cannot resolve --bind address");
    if (peer_s) {
        if (resolve(peer_s, 0, &peer_a, &peer_l) != 0) return usage("cannot resolve --peer address");
        have_peer = 1;
    }

    /* Socket. */
    sock = socket(bind_a.ss_family, SOCK_DGRAM, 0);
    if (sock < 0 || bind(sock, (struct sockaddr *)&bind_a, bind_l) != 0) {
        fprintf(stderr, "levsim_udp_peer: cannot bind %s: %s\n", bind_s, strerror(errno));
        return 1;
    }

    /* SIGINT/SIGTERM end the loop (no SA_RESTART: poll returns EINTR). */
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    levsim_controller_init(&ctl);
    rt = realtime(fifo);
    if (!opt_quiet)
        fprintf(stderr, "levsim_udp_peer: listening on %s (%s; %s)\n", bind_s,
                LEVSIM_REAL_IS_FLOAT ? "f32" : "f64", rt);
    deadline = now_ms() + FIRST_ZETA_TIMEOUT_MS;

    /* Receive loop: one datagram per iteration. */
    while (!stop_requested) {
        unsigned char in[2048], out[COMMAND_LEN];
        levsim_real zeta[6], u[4];
        struct pollfd pfd;
        int timed = ended || !got_first; /* is a deadline running? */
        long long left = deadline - now_ms();
        uint64_t seq;
        uint32_t flags;
        ssize_t len;
        int rc, ok = 1;

        /* Timeouts: no ζ at all within 30 s, or the linger after the end of run is over. */
        if (timed && left <= 0) {
            if (ended) return finish(0);
            fprintf(stderr, "levsim_udp_peer: no \xCE\xB6 from the bridge within 30 s\n");
            return finish(1);
        }
        pfd.fd = sock;
        pfd.events = POLLIN;
        pfd.revents = 0;
        /* Poll in ≤ 250 ms slices so a signal between the checks is never missed for long. */
        rc = poll(&pfd, 1, timed && left < 250 ? (int)left : 250);
        if (rc <= 0) continue; /* timeout or EINTR: re-check flags and deadlines */

        from_l = sizeof from;
        len = recvfrom(sock, in, sizeof in, 0, (struct sockaddr *)&from, &from_l);
        if (len < 0) continue; /* transient (e.g. ICMP-induced) error: keep serving */

        /* Sender filter: --peer, else the first valid sender. */
        if (have_peer && !same_addr(&from, &peer_a)) { n.foreign++; continue; }

        /* Validate: size, magic, finite ζ. */
        if (len != SENSOR_LEN || get_le(in, 4) != SENSOR_MAGIC) ok = 0;
        for (i = 0; ok && i < 6; i++) {
            double z = get_f64(in + 20 + 8 * i);
            if (!isfinite(z)) ok = 0;
            zeta[i] = (levsim_real)z;
        }
        if (!ok) { n.malformed++; continue; }
        if (!have_peer) { /* lock onto the first valid sender */
            memcpy(&peer_a, &from, from_l);
            peer_l = from_l;
            have_peer = 1;
        }
        got_first = 1;
        seq = get_le(in + 4, 8);
        flags = (uint32_t)get_le(in + 68, 4);
        if (ended && seq != end_seq) continue; /* after the end of run: only its re-sends */

        /* Step the law and count. */
        rc = levsim_controller_step(&ctl, seq, zeta, u);
        if (rc == 0) n.repeated++;
        else n.answered++;
        if (rc == 2) n.restarts++;

        /* Answer from the same socket. */
        put_le(out, COMMAND_MAGIC, 4);
        put_le(out + 4, seq, 8);
        for (i = 0; i < 4; i++) put_f64(out + 12 + 8 * i, (double)u[i]);
        (void)sendto(sock, out, sizeof out, 0, (struct sockaddr *)&peer_a, peer_l);

        if (!ended && (flags & FLAG_END_OF_RUN)) { /* linger for re-sends, then exit 0 */
            ended = 1;
            end_seq = seq;
            deadline = now_ms() + LINGER_MS;
        }
    }
    return finish(0);
}
