/* gen.c - in progress */
