/* plot3d.c - in progress */
