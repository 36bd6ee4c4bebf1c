/* compose.c - in progress */
typedef int cvr_compose_placeholder_t;
