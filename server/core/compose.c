/* compose.c - in progress */
