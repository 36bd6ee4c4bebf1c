/* render.c - in progress */
