/* traverse.c - in progress */
