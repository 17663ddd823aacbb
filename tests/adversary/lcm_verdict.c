/* lcm_verdict.c - the C clients' verdict on datagrams, for comparing other decoders with
 * it (clients/python/tests/test_check.py): reads records from stdin, each a type name
 * ("blobs_t"), a newline, a 4-byte big-endian length and that many bytes, and prints one
 * line for each: "ok", or "refused" and phc_lcm_decode's message. */
#include "phc.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int find_type(const char *name)
{
    for (int t = 0; t < PHC_NTYPES; t++)
        if (!strcmp(phc_lcm_type_name((phc_type)t), name))
            return t;
    return -1;
}

int main(void)
{
    char name[64];
    uint8_t hdr[4];
    while (fgets(name, sizeof name, stdin)) {
        name[strcspn(name, "\n")] = 0;
        if (fread(hdr, 1, 4, stdin) != 4)
            return 2;
        size_t len = (size_t)hdr[0] << 24 | (size_t)hdr[1] << 16 | (size_t)hdr[2] << 8 | hdr[3];
        uint8_t *data = malloc(len ? len : 1);
        int t = find_type(name);
        if (!data || fread(data, 1, len, stdin) != len || t < 0) {
            free(data);
            return 2;
        }
        phc_msg m;
        ph_msg why;
        if (phc_lcm_decode((phc_type)t, data, len, &m, &why) == PH_OK) {
            phc_lcm_release((phc_type)t, &m);
            printf("ok\n");
        } else {
            printf("refused %s\n", why.text);
        }
        free(data);
        fflush(stdout);
    }
    return 0;
}
