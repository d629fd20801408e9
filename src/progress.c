/* Progress on a terminal. A helper thread wakes every 250 ms and redraws the
 * line once the phase is older than a second; builds run inside a backend
 * call, so the thread is the only way to show they are alive. */
#include "progress.h"

#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "cli.h"

static struct {
    pthread_mutex_t lock;
    pthread_cond_t wake;
    pthread_t thread;
    int running, drawn, active;
    char label[128];
    uint64_t i, n;
    double start;
} P = {.lock = PTHREAD_MUTEX_INITIALIZER, .wake = PTHREAD_COND_INITIALIZER};

static void draw_locked(void)
{
    double s = (ess_now_ms() - P.start) / 1000.0;
    if (P.n) fprintf(stderr, "\r%s %llu/%llu  %.1fs   ", P.label, (unsigned long long)P.i,
                     (unsigned long long)P.n, s);
    else fprintf(stderr, "\r%s  %.1fs   ", P.label, s);
    fflush(stderr);
    P.drawn = 1;
}

static void *loop(void *arg)
{
    (void)arg;
    pthread_mutex_lock(&P.lock);
    while (P.running) {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        ts.tv_nsec += 250000000L;
        if (ts.tv_nsec >= 1000000000L) { ts.tv_sec++; ts.tv_nsec -= 1000000000L; }
        pthread_cond_timedwait(&P.wake, &P.lock, &ts);
        if (P.running && P.active && ess_now_ms() - P.start > 1000.0) draw_locked();
    }
    pthread_mutex_unlock(&P.lock);
    return NULL;
}

void ess_progress_begin(const char *label)
{
    if (!isatty(STDERR_FILENO)) return;
    pthread_mutex_lock(&P.lock);
    snprintf(P.label, sizeof P.label, "%s", label);
    P.i = P.n = 0;
    P.start = ess_now_ms();
    P.active = 1;
    P.drawn = 0;
    if (!P.running) {
        P.running = 1;
        if (pthread_create(&P.thread, NULL, loop, NULL) != 0) P.running = 0;
    }
    pthread_mutex_unlock(&P.lock);
}

void ess_progress_step(uint64_t i, uint64_t n)
{
    if (!P.active) return;
    pthread_mutex_lock(&P.lock);
    P.i = i;
    P.n = n;
    pthread_mutex_unlock(&P.lock);
}

void ess_progress_end(void)
{
    if (!P.active) return;
    pthread_mutex_lock(&P.lock);
    P.active = 0;
    if (P.drawn) {
        fprintf(stderr, "\r%*s\r", (int)strlen(P.label) + 32, "");
        fflush(stderr);
    }
    P.drawn = 0;
    int was = P.running;
    P.running = 0;
    pthread_cond_signal(&P.wake);
    pthread_mutex_unlock(&P.lock);
    if (was) pthread_join(P.thread, NULL);
}
