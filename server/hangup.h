/* hangup.h - notices clients that hang up while their request is being
 * processed, so a render can cancel its remaining tiles.
 *
 * libmicrohttpd does not read a connection's socket while our handler runs
 * (thread per connection), and its request-completed callback arrives only
 * after the handler returns - too late to stop a render.  So one watcher
 * thread poll()s the sockets of requests in progress for POLLRDHUP/POLLHUP
 * and sets the request's cancel flag.  Registrations are O(1); the watcher
 * is woken through a pipe when the set changes.
 */
#ifndef CVR_HANGUP_H
#define CVR_HANGUP_H

#include <stdatomic.h>

typedef struct cvr_hangup cvr_hangup_t;

int  cvr_hangup_create(cvr_hangup_t **out);      /* 0 or -1 */
void cvr_hangup_destroy(cvr_hangup_t *h);        /* NULL no-op; joins the watcher */

/* Watch socket fd; on hang-up *flag becomes 1.  Returns a handle >= 0 or -1
 * (table full: the request then simply is not cancellable). */
int  cvr_hangup_watch(cvr_hangup_t *h, int fd, atomic_int *flag);
/* Stop watching; after return the watcher never touches the flag again. */
void cvr_hangup_unwatch(cvr_hangup_t *h, int handle);

#endif
