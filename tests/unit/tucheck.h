/* tucheck.h - the one check macro of the C tests (single-threaded): TU_CHECK
 * counts checks and failures and prints one line per failure.  testutil.h
 * includes it; tests that need nothing else of testutil.h (the HTTP-only
 * integration programs) include this alone.  Multi-threaded checkers keep
 * their own locked variant (tests/integration/concurrency.c). */
#ifndef CVR_TUCHECK_H
#define CVR_TUCHECK_H

#include <stdio.h>

static int tu_failures, tu_checks;

/* One check: counted; on failure one line "FAIL file:line: cond: message". */
#define TU_CHECK(cond, ...)                                                  \
    do {                                                                     \
        tu_checks++;                                                         \
        if (!(cond)) {                                                       \
            tu_failures++;                                                   \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);  \
            fprintf(stderr, __VA_ARGS__);                                    \
            fputc('\n', stderr);                                             \
        }                                                                    \
    } while (0)

#endif
