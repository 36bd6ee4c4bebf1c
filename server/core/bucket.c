/* bucket.c - in progress */
