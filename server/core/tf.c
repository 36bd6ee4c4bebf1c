/* tf.c - in progress */
