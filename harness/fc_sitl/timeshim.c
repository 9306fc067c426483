/* flyhil's time shim for Betaflight's SITL: an LD_PRELOAD library, our own code (no Betaflight source).
 *
 * Lockstep: with FLYHIL_TIMESHIM=<file> (a 4096-byte page the harness maps too, layout in timeshim.py),
 * the process's clocks (clock_gettime on the monotonic and real-time clocks, gettimeofday, time) read a
 * virtual time that only the process's main thread advances, by its own sleeps (nanosleep, clock_nanosleep,
 * usleep), and never past the harness's target: a sleep that would reach the target stops there, counts a
 * "park", and waits (on the wall clock) until the harness raises the target. Sleeps of other threads pass
 * through and do not move time. 3.5.7's SITL reads time only with clock_gettime(CLOCK_MONOTONIC) and sleeps
 * only in its main loop (delayMicroseconds_real(50) after each scheduler() call), so its scheduler sees
 * 50 us a loop and nothing else: the same inputs at the same virtual times give the same run.
 *
 * For the harness to deliver inputs at known virtual times the shim also counts, in the page: datagrams
 * received (recvfrom) and stream bytes received (recv) once the receiving thread has handled them (when it
 * enters select() again), and how often a thread that selects on write sets (dyad's TCP thread) entered
 * select(), so that the harness can wait until the firmware's queued TCP output has been flushed.
 * Select timeouts are capped (select_cap_us) so that the TCP thread flushes promptly.
 *
 * Ports: FLYHIL_SITL_PORTS="STATE,PWM,TCPBASE" moves the SITL's fixed ports (state in on UDP 9003, PWM out to
 * UDP 9002, UARTn on TCP 5760+n) to STATE, PWM and TCPBASE+n, so that several SITLs can run at once.
 * Without FLYHIL_TIMESHIM every clock and sleep is the system's (real-time pacing).
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#define MAGIC 0x53544c4948594c46ULL /* "FLYHILTS" little-endian */
enum { W_MAGIC, W_VERSION, W_NOW, W_TARGET, W_PARKS, W_UDP_DONE, W_TCP_DONE, W_TCP_SELECTS, W_SELECT_CAP_US,
       W_MAIN_SLEEPS, W_PID, W_EPOCH_NS, W_ATTACHED, W_COUNT };

static volatile uint64_t *page;
static pid_t main_pid;
static int port_state = 9003, port_pwm = 9002, port_tcp = 5760;
static __thread uint64_t pending_udp, pending_tcp;

static int (*real_clock_gettime)(clockid_t, struct timespec *);
static int (*real_gettimeofday)(struct timeval *, void *);
static int (*real_nanosleep)(const struct timespec *, struct timespec *);
static int (*real_clock_nanosleep)(clockid_t, int, const struct timespec *, struct timespec *);
static int (*real_select)(int, fd_set *, fd_set *, fd_set *, struct timeval *);
static ssize_t (*real_recv)(int, void *, size_t, int);
static ssize_t (*real_recvfrom)(int, void *, size_t, int, struct sockaddr *, socklen_t *);
static ssize_t (*real_sendto)(int, const void *, size_t, int, const struct sockaddr *, socklen_t);
static int (*real_bind)(int, const struct sockaddr *, socklen_t);

static uint64_t ld(int w) { return __atomic_load_n(&page[w], __ATOMIC_SEQ_CST); }
static void st(int w, uint64_t v) { __atomic_store_n(&page[w], v, __ATOMIC_SEQ_CST); }
static void add(int w, uint64_t v) { __atomic_add_fetch(&page[w], v, __ATOMIC_SEQ_CST); }

static void resolve(void) {
    if (real_clock_gettime) return;
    real_clock_gettime = dlsym(RTLD_NEXT, "clock_gettime");
    real_gettimeofday = dlsym(RTLD_NEXT, "gettimeofday");
    real_nanosleep = dlsym(RTLD_NEXT, "nanosleep");
    real_clock_nanosleep = dlsym(RTLD_NEXT, "clock_nanosleep");
    real_select = dlsym(RTLD_NEXT, "select");
    real_recv = dlsym(RTLD_NEXT, "recv");
    real_recvfrom = dlsym(RTLD_NEXT, "recvfrom");
    real_sendto = dlsym(RTLD_NEXT, "sendto");
    real_bind = dlsym(RTLD_NEXT, "bind");
}

__attribute__((constructor)) static void shim_init(void) {
    resolve();
    main_pid = getpid();
    const char *ports = getenv("FLYHIL_SITL_PORTS");
    if (ports) {
        int a, b, c;
        if (sscanf(ports, "%d,%d,%d", &a, &b, &c) == 3) port_state = a, port_pwm = b, port_tcp = c;
    }
    const char *path = getenv("FLYHIL_TIMESHIM");
    if (!path || !*path) return;
    int fd = open(path, O_RDWR);
    if (fd < 0) return;
    void *p = mmap(NULL, 4096, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    close(fd);
    if (p == MAP_FAILED) return;
    page = p;
    if (ld(W_MAGIC) != MAGIC) { page = NULL; return; }
    st(W_PID, (uint64_t)main_pid);
    st(W_ATTACHED, 1);
}

static int is_main(void) { return (pid_t)syscall(SYS_gettid) == main_pid; }

static int virtual_clock(clockid_t c) {
    return c == CLOCK_MONOTONIC || c == CLOCK_MONOTONIC_RAW || c == CLOCK_MONOTONIC_COARSE || c == CLOCK_BOOTTIME;
}
static int realtime_clock(clockid_t c) { return c == CLOCK_REALTIME || c == CLOCK_REALTIME_COARSE; }

int clock_gettime(clockid_t c, struct timespec *ts) {
    resolve();
    if (page && (virtual_clock(c) || realtime_clock(c))) {
        uint64_t t = ld(W_NOW) + (realtime_clock(c) ? ld(W_EPOCH_NS) : 0);
        ts->tv_sec = (time_t)(t / 1000000000ULL);
        ts->tv_nsec = (long)(t % 1000000000ULL);
        return 0;
    }
    return real_clock_gettime(c, ts);
}

int gettimeofday(struct timeval *tv, void *tz) {
    resolve();
    if (page) {
        uint64_t t = ld(W_NOW) + ld(W_EPOCH_NS);
        tv->tv_sec = (time_t)(t / 1000000000ULL);
        tv->tv_usec = (suseconds_t)(t % 1000000000ULL / 1000);
        return 0;
    }
    return real_gettimeofday(tv, tz);
}

time_t time(time_t *out) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    if (out) *out = ts.tv_sec;
    return ts.tv_sec;
}

static void wall_pause(unsigned spins) {
    if (spins < 2000) { sched_yield(); return; }
    struct timespec ts = {0, 20000};
    real_nanosleep(&ts, NULL);
}

/* The main thread sleeps `ns` of virtual time: up to the target, parking there until the harness raises it. */
static void virtual_sleep(uint64_t ns) {
    add(W_MAIN_SLEEPS, 1);
    uint64_t now = ld(W_NOW), want = now + ns, target = ld(W_TARGET);
    if (want < target) { st(W_NOW, want); return; }
    st(W_NOW, target);
    add(W_PARKS, 1);
    for (unsigned spins = 0; ld(W_TARGET) <= target; spins++) wall_pause(spins);
}

int nanosleep(const struct timespec *req, struct timespec *rem) {
    resolve();
    if (page && req && is_main()) {
        if (req->tv_nsec < 0 || req->tv_nsec > 999999999 || req->tv_sec < 0) { errno = EINVAL; return -1; }
        virtual_sleep((uint64_t)req->tv_sec * 1000000000ULL + (uint64_t)req->tv_nsec);
        if (rem) rem->tv_sec = 0, rem->tv_nsec = 0;
        return 0;
    }
    return real_nanosleep(req, rem);
}

int clock_nanosleep(clockid_t c, int flags, const struct timespec *req, struct timespec *rem) {
    resolve();
    if (page && req && is_main() && (virtual_clock(c) || realtime_clock(c))) {
        uint64_t ns = (uint64_t)req->tv_sec * 1000000000ULL + (uint64_t)req->tv_nsec;
        if (flags & TIMER_ABSTIME) {
            uint64_t now = ld(W_NOW) + (realtime_clock(c) ? ld(W_EPOCH_NS) : 0);
            ns = ns > now ? ns - now : 0;
        }
        virtual_sleep(ns);
        return 0;
    }
    return real_clock_nanosleep(c, flags, req, rem);
}

int usleep(useconds_t us) {
    struct timespec ts = {us / 1000000, (long)(us % 1000000) * 1000};
    return nanosleep(&ts, NULL);
}

int select(int n, fd_set *r, fd_set *w, fd_set *e, struct timeval *tv) {
    resolve();
    if (page) {
        if (pending_udp) add(W_UDP_DONE, pending_udp), pending_udp = 0;
        if (pending_tcp) add(W_TCP_DONE, pending_tcp), pending_tcp = 0;
        if (w) add(W_TCP_SELECTS, 1);
        uint64_t cap = ld(W_SELECT_CAP_US);
        if (tv && cap && (uint64_t)tv->tv_sec * 1000000ULL + (uint64_t)tv->tv_usec > cap) {
            struct timeval capped = {(time_t)(cap / 1000000), (suseconds_t)(cap % 1000000)};
            return real_select(n, r, w, e, &capped);
        }
    }
    return real_select(n, r, w, e, tv);
}

ssize_t recv(int fd, void *buf, size_t len, int flags) {
    resolve();
    ssize_t got = real_recv(fd, buf, len, flags);
    if (page && got > 0) pending_tcp += (uint64_t)got;
    return got;
}

ssize_t recvfrom(int fd, void *buf, size_t len, int flags, struct sockaddr *from, socklen_t *fromlen) {
    resolve();
    ssize_t got = real_recvfrom(fd, buf, len, flags, from, fromlen);
    if (page && got > 0) pending_udp += 1;
    return got;
}

static int remap(struct sockaddr_in *sin, int bind_side) {
    int port = ntohs(sin->sin_port);
    if (bind_side && port == 9003) port = port_state;
    else if (bind_side && port > 5760 && port <= 5768) port = port_tcp + (port - 5760);
    else if (!bind_side && port == 9002) port = port_pwm;
    else return 0;
    sin->sin_port = htons((uint16_t)port);
    return 1;
}

int bind(int fd, const struct sockaddr *addr, socklen_t len) {
    resolve();
    if (addr && addr->sa_family == AF_INET && len >= (socklen_t)sizeof(struct sockaddr_in)) {
        struct sockaddr_in sin;
        memcpy(&sin, addr, sizeof sin);
        if (remap(&sin, 1)) return real_bind(fd, (const struct sockaddr *)&sin, sizeof sin);
    }
    return real_bind(fd, addr, len);
}

ssize_t sendto(int fd, const void *buf, size_t len, int flags, const struct sockaddr *to, socklen_t tolen) {
    resolve();
    if (to && to->sa_family == AF_INET && tolen >= (socklen_t)sizeof(struct sockaddr_in)) {
        struct sockaddr_in sin;
        memcpy(&sin, to, sizeof sin);
        if (remap(&sin, 0)) return real_sendto(fd, buf, len, flags, (const struct sockaddr *)&sin, sizeof sin);
    }
    return real_sendto(fd, buf, len, flags, to, tolen);
}
