/* bucket.c - in progress */
typedef int cvr_bucket_placeholder_t;
