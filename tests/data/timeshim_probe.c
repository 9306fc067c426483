/* A small program of our own for tests/test_sitl_timeshim.py: it reads the clocks and sleeps as Betaflight's
 * SITL does (clock_gettime(CLOCK_MONOTONIC), nanosleep in the main thread), plus usleep, gettimeofday, a
 * second thread that sleeps, and a UDP bind on 9003 (which the shim may move). One line per event on stdout. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

static uint64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

static void *other(void *arg) {
    (void)arg;
    struct timespec ts = {0, 30 * 1000 * 1000};
    nanosleep(&ts, NULL); /* a non-main thread's sleep: real, and it moves no virtual time */
    printf("other %llu\n", (unsigned long long)mono_ns());
    fflush(stdout);
    return NULL;
}

int main(int argc, char **argv) {
    int loops = argc > 1 ? atoi(argv[1]) : 10;
    setvbuf(stdout, NULL, _IOLBF, 0);
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons(9003);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof a;
    int bound = bind(fd, (struct sockaddr *)&a, sizeof a) == 0 && getsockname(fd, (struct sockaddr *)&a, &len) == 0;
    printf("port %d\n", bound ? ntohs(a.sin_port) : -1);
    pthread_t t;
    pthread_create(&t, NULL, other, NULL);
    pthread_join(t, NULL);
    printf("start %llu\n", (unsigned long long)mono_ns());
    for (int i = 0; i < loops; i++) {
        struct timespec ts = {0, 50 * 1000}; /* delayMicroseconds_real(50), as the SITL's main loop */
        nanosleep(&ts, NULL);
        printf("tick %llu\n", (unsigned long long)mono_ns());
    }
    usleep(1000);
    struct timeval tv;
    gettimeofday(&tv, NULL);
    printf("usleep %llu\n", (unsigned long long)mono_ns());
    printf("tod %lld %lld\n", (long long)tv.tv_sec, (long long)tv.tv_usec);
    printf("done\n");
    return 0;
}
