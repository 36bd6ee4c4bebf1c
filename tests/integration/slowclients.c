/* slowclients.c - cvrd against slow clients, on 127.0.0.1 (bounded: ~10 s).
 *
 * 8 connections send a head announcing a body and then trickle the body,
 * 100 more trickle a request head, one header line a second (which
 * restarts libmicrohttpd's idle timeout every time).  Meanwhile /healthz
 * and a render must still be answered promptly, and every slow connection
 * must be closed within --header-timeout / --body-timeout (plus the
 * watcher's tick and some slack for a loaded machine).
 *
 *   slowclients CVRD WORKDIR
 */
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include "httpc.h"

#define N_HEAD        100   /* connections trickling a head */
#define N_BODY        8     /* connections trickling a body */
#define HEADER_TO_S   3
#define BODY_TO_S     3
#define RUN_S         9.0
#define SLACK_MS      2500  /* tick (100 ms), scheduling on a busy 2-core box, sanitizers */

static int pass, fails;
#define CHECK(c, ...)                                                  \
    do {                                                               \
        if (c) {                                                       \
            pass++;                                                    \
            printf("ok   ");                                           \
        } else {                                                       \
            fails++;                                                   \
            printf("FAIL ");                                           \
        }                                                              \
        printf(__VA_ARGS__);                                           \
        printf("\n");                                                  \
    } while (0)

typedef struct slow {
    int    fd;
    int    body;        /* trickles a body (after a whole head) */
    double opened_ms, closed_ms, head_done_ms;
    int    lines;
} slow_t;

static int connect_to(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0) return -1;
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port) };
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd, (struct sockaddr *)&a, sizeof a) != 0) {
        close(fd);
        return -1;
    }
    fcntl(fd, F_SETFL, O_NONBLOCK);
    return fd;
}

/* Send s; 0, or -1 when the daemon closed the connection. */
static int send_str(int fd, const char *s)
{
    ssize_t n = send(fd, s, strlen(s), MSG_NOSIGNAL);
    return n < 0 && errno != EAGAIN ? -1 : 0;
}

/* 1 if the peer closed (EOF or reset), reading whatever arrived. */
static int peer_closed(int fd)
{
    char buf[4096];
    for (;;) {
        ssize_t n = recv(fd, buf, sizeof buf, 0);
        if (n == 0) return 1;
        if (n < 0) return errno != EAGAIN && errno != EWOULDBLOCK;
    }
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: slowclients CVRD WORKDIR\n");
        return 2;
    }
    signal(SIGPIPE, SIG_IGN);
    mkdir(argv[2], 0755);
    char log[512], prefix[64];
    snprintf(log, sizeof log, "%s/cvrd.log", argv[2]);
    snprintf(prefix, sizeof prefix, "/cvrd-slow-%d-", (int)getpid());
    const char *args[] = { "--header-timeout", "3", "--body-timeout", "3", "--threads", "2", NULL };
    httpc_daemon_t d;
    if (httpc_daemon_start(&d, argv[1], prefix, args, log, 30) != 0) {
        printf("FAIL cvrd did not start (see %s)\n0 passed, 1 failed\n", log);
        return 1;
    }
    int port = atoi(strrchr(d.url, ':') + 1);
    httpc_t *hc = httpc_create(d.url, 20);
    httpc_reply_t r = { 0 };
    const char *grid = "{\"id\":\"box\",\"generator\":{\"name\":\"box\"}}";
    CHECK(httpc_request(hc, "POST", "/v1/grids", "application/json", grid, strlen(grid), &r) == 0 && r.status == 201,
          "a grid to render (%ld)", r.status);

    static slow_t s[N_HEAD + N_BODY];
    double t0 = cvr_now_ms();
    int refused = 0;
    for (int i = 0; i < N_HEAD + N_BODY; i++) {
        s[i].body = i < N_BODY;   /* first, so that they are within the limits */
        s[i].fd = connect_to(port);
        s[i].opened_ms = cvr_now_ms();
        if (s[i].fd < 0) {
            s[i].closed_ms = s[i].opened_ms;
            refused++;
            continue;
        }
        const char *start = s[i].body ? "PUT /v1/grids/box/vertices HTTP/1.1\r\nHost: x\r\n"
                                        "Content-Type: application/octet-stream\r\nContent-Length: 1000000\r\n\r\n"
                                      : "GET /healthz HTTP/1.1\r\nHost: x\r\n";
        if (send_str(s[i].fd, start) != 0) s[i].closed_ms = cvr_now_ms();
        if (s[i].body) s[i].head_done_ms = cvr_now_ms();
    }
    double healthz_worst = 0, render_ms = -1;
    int healthz_ok = 0, healthz_n = 0;
    double next_line = t0 + 1000, next_probe = t0 + 1500;
    int render_done = 0;
    while (cvr_now_ms() - t0 < RUN_S * 1000) {
        struct pollfd pf[N_HEAD + N_BODY];
        int idx[N_HEAD + N_BODY], n = 0;
        for (int i = 0; i < N_HEAD + N_BODY; i++)
            if (s[i].fd >= 0 && !s[i].closed_ms) {
                pf[n] = (struct pollfd){ .fd = s[i].fd, .events = POLLIN | POLLRDHUP };
                idx[n++] = i;
            }
        poll(pf, (nfds_t)n, 50);
        double now = cvr_now_ms();
        for (int k = 0; k < n; k++)
            if (pf[k].revents && peer_closed(pf[k].fd)) s[idx[k]].closed_ms = now;
        if (now >= next_line) {   /* one more line (or 10 body bytes) from every slow client */
            next_line += 1000;
            for (int i = 0; i < N_HEAD + N_BODY; i++) {
                if (s[i].fd < 0 || s[i].closed_ms) continue;
                char line[64];
                if (s[i].body) snprintf(line, sizeof line, "0123456789");
                else snprintf(line, sizeof line, "X-Trickle-%d: %d\r\n", s[i].lines, i);
                s[i].lines++;
                if (send_str(s[i].fd, line) != 0) s[i].closed_ms = now;
            }
        }
        if (now >= next_probe && healthz_n < 4) {
            next_probe += 1500;
            /* a new client each time: a fresh connection must get through */
            httpc_t *fresh = httpc_create(d.url, 10);
            double a = cvr_now_ms();
            int rc = httpc_request(fresh, "GET", "/healthz", NULL, NULL, 0, &r);
            double ms = cvr_now_ms() - a;
            healthz_n++;
            if (rc == 0 && r.status == 200 && ms < 3000) healthz_ok++;
            if (ms > healthz_worst) healthz_worst = ms;
            printf("  t=%.1f s: /healthz -> %ld in %.0f ms\n", (a - t0) / 1000, rc ? 0 : r.status, ms);
            httpc_destroy(fresh);
            if (!render_done) {
                render_done = 1;
                fresh = httpc_create(d.url, 20);
                const char *rq = "{\"grid\":\"box\",\"width\":64,\"height\":64}";
                a = cvr_now_ms();
                rc = httpc_request(fresh, "POST", "/v1/render", "application/json", rq, strlen(rq), &r);
                render_ms = rc == 0 && r.status == 200 ? cvr_now_ms() - a : -1;
                printf("  t=%.1f s: render -> %ld in %.0f ms\n", (a - t0) / 1000, rc ? 0 : r.status,
                       cvr_now_ms() - a);
                httpc_destroy(fresh);
            }
        }
    }
    CHECK(healthz_ok == healthz_n && healthz_n >= 4,
          "/healthz answered 200 to a new client every time while the slow clients trickle (%d of %d, worst %.0f ms)",
          healthz_ok, healthz_n, healthz_worst);
    CHECK(render_ms >= 0 && render_ms < 10000, "a render answered 200 meanwhile (%.0f ms)", render_ms);
    int head_open = 0, body_open = 0, head_late = 0, body_late = 0;
    double head_worst = 0, body_worst = 0;
    int early = 0;   /* closed within 1.5 s: over a limit, or refused by libmicrohttpd */
    for (int i = 0; i < N_HEAD + N_BODY; i++) {
        if (!s[i].closed_ms) {
            if (s[i].body) body_open++;
            else head_open++;
            continue;
        }
        double held = s[i].closed_ms - (s[i].body ? s[i].head_done_ms : s[i].opened_ms);
        early += held < 1500;
        if (s[i].body) {
            if (held > BODY_TO_S * 1000 + SLACK_MS) body_late++;
            if (held > body_worst) body_worst = held;
        } else {
            if (held > HEADER_TO_S * 1000 + SLACK_MS) head_late++;
            if (held > head_worst) head_worst = held;
        }
    }
    printf("  %d refused at connect, %d closed within 1.5 s (over a limit); head tricklers held at most %.0f ms, "
           "body tricklers at most %.0f ms\n",
           refused, early, head_worst, body_worst);
    CHECK(head_open == 0 && head_late == 0,
          "every connection trickling its head was closed within header_timeout=%d s (+%d ms): %d still open, %d late",
          HEADER_TO_S, SLACK_MS, head_open, head_late);
    CHECK(body_open == 0 && body_late == 0,
          "every connection trickling its body was closed within body_timeout=%d s (+%d ms): %d still open, %d late",
          BODY_TO_S, SLACK_MS, body_open, body_late);
    for (int i = 0; i < N_HEAD + N_BODY; i++)
        if (s[i].fd >= 0) close(s[i].fd);
    CHECK(httpc_request(hc, "GET", "/healthz", NULL, NULL, 0, &r) == 0 && r.status == 200, "healthy afterwards");
    httpc_reply_free(&r);
    httpc_destroy(hc);
    int st = httpc_daemon_stop(&d);
    CHECK(st == 0, "clean exit (%d)", st);
    printf("%d passed, %d failed\n", pass, fails);
    return fails ? 1 : 0;
}
