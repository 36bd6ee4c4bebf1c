/* project.c - in progress */
typedef int cvr_project_placeholder_t;
