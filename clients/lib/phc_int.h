/* phc_int.h - what the modules of the client library share with each other only. */
#ifndef PHC_INT_H
#define PHC_INT_H

#include "phc.h"

/* phc_req_bytes_id appends r with one more field, "id": id. */
void phc_req_bytes_id(const phc_req *r, uint64_t id, msgpack_sbuffer *out);

#endif
