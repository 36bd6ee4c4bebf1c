/* compose.h - segment compositing (declared in rctx.h). */
#ifndef CVR_COMPOSE_H
#define CVR_COMPOSE_H
#include "rctx.h"
#endif
