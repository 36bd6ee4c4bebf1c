/* project.c - in progress */
