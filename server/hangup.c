/* hangup.c - the hang-up watcher of hangup.h.
 *
 * A fixed table of CAP slots under one mutex; slot i is (fd, flag, seq).
 * The watcher copies the live slots into a pollfd array, polls without the
 * lock, then re-takes it and sets flags only for slots whose seq is
 * unchanged - so an unwatch that raced with poll() is never written to.
 */
#include "hangup.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <unistd.h>

#define CAP 1024

typedef struct slot {
    int           fd;           /* -1: free */
    atomic_int   *flag;
    uint64_t      seq;
    int           fired;
} slot_t;

struct cvr_hangup {
    pthread_mutex_t mu;
    pthread_t       thread;
    int             pipe[2];
    int             stop;
    uint64_t        next_seq;
    slot_t          slots[CAP];
    struct pollfd   pfd[CAP + 1];   /* the watcher's own poll set (not shared) */
    int             idx[CAP + 1];
    uint64_t        seq[CAP + 1];
};

static void wake(cvr_hangup_t *h)
{
    char c = 1;
    ssize_t r = write(h->pipe[1], &c, 1);   /* non-blocking: a full pipe already wakes */
    (void)r;
}

static void *watcher(void *arg)
{
    cvr_hangup_t *h = arg;
    struct pollfd *pfd = h->pfd;
    int *idx = h->idx;
    uint64_t *seq = h->seq;
    for (;;) {
        int n = 1;
        pfd[0] = (struct pollfd){ .fd = h->pipe[0], .events = POLLIN };
        pthread_mutex_lock(&h->mu);
        if (h->stop) {
            pthread_mutex_unlock(&h->mu);
            return NULL;
        }
        for (int i = 0; i < CAP; i++)
            if (h->slots[i].fd >= 0 && !h->slots[i].fired) {
                pfd[n] = (struct pollfd){ .fd = h->slots[i].fd, .events = POLLRDHUP };
                idx[n] = i;
                seq[n] = h->slots[i].seq;
                n++;
            }
        pthread_mutex_unlock(&h->mu);
        int r = poll(pfd, (nfds_t)n, -1);
        if (r < 0 && errno != EINTR) continue;
        if (pfd[0].revents & POLLIN) {
            char buf[64];
            while (read(h->pipe[0], buf, sizeof buf) > 0) {
            }
        }
        pthread_mutex_lock(&h->mu);
        for (int k = 1; k < n; k++) {
            if (!(pfd[k].revents & (POLLRDHUP | POLLHUP | POLLERR))) continue;
            slot_t *s = &h->slots[idx[k]];
            if (s->fd >= 0 && s->seq == seq[k] && !s->fired) {
                s->fired = 1;
                atomic_store(s->flag, 1);
            }
        }
        pthread_mutex_unlock(&h->mu);
    }
}

int cvr_hangup_create(cvr_hangup_t **out)
{
    cvr_hangup_t *h = calloc(1, sizeof *h);
    if (!h) return -1;
    for (int i = 0; i < CAP; i++) h->slots[i].fd = -1;
    if (pipe2(h->pipe, O_NONBLOCK | O_CLOEXEC) != 0) {
        free(h);
        return -1;
    }
    pthread_mutex_init(&h->mu, NULL);
    if (pthread_create(&h->thread, NULL, watcher, h) != 0) {
        close(h->pipe[0]);
        close(h->pipe[1]);
        pthread_mutex_destroy(&h->mu);
        free(h);
        return -1;
    }
    *out = h;
    return 0;
}

void cvr_hangup_destroy(cvr_hangup_t *h)
{
    if (!h) return;
    pthread_mutex_lock(&h->mu);
    h->stop = 1;
    pthread_mutex_unlock(&h->mu);
    wake(h);
    pthread_join(h->thread, NULL);
    close(h->pipe[0]);
    close(h->pipe[1]);
    pthread_mutex_destroy(&h->mu);
    free(h);
}

int cvr_hangup_watch(cvr_hangup_t *h, int fd, atomic_int *flag)
{
    if (fd < 0) return -1;
    pthread_mutex_lock(&h->mu);
    int i;
    for (i = 0; i < CAP && h->slots[i].fd >= 0; i++) {
    }
    if (i == CAP) {
        pthread_mutex_unlock(&h->mu);
        return -1;
    }
    h->slots[i] = (slot_t){ .fd = fd, .flag = flag, .seq = ++h->next_seq, .fired = 0 };
    pthread_mutex_unlock(&h->mu);
    wake(h);
    return i;
}

void cvr_hangup_unwatch(cvr_hangup_t *h, int handle)
{
    if (handle < 0 || handle >= CAP) return;
    pthread_mutex_lock(&h->mu);
    h->slots[handle].fd = -1;
    h->slots[handle].flag = NULL;
    pthread_mutex_unlock(&h->mu);
    /* The seq check already keeps the watcher off the flag; the wake makes
     * it stop polling a socket that is about to be reused. */
    wake(h);
}
