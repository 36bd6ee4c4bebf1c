/* traverse.c - in progress */
typedef int cvr_traverse_placeholder_t;
