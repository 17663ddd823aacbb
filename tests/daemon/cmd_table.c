/* cmd_table.c - prints the daemon's command table (cmd_info) as JSON, one command a line:
 * {"name": "attract", "fields": [{"name": "x", "type": "num", "required": true}, ...]}.
 * The Python package's tests compare its methods with it (clients/python/tests), so a
 * command or field added to server/daemon/cmd.c cannot be missed by a client. */
#include "cmd.h"

#include <stdio.h>

static const char *type_name(cmd_type t)
{
    static const char *const names[] = {"num", "int", "str", "bool", "points", "map", "any", "list"};
    return (unsigned)t < sizeof names / sizeof names[0] ? names[t] : "?";
}

int main(void)
{
    const cmd_field *f;
    size_t n;
    const char *name;
    for (size_t i = 0; (name = cmd_info(i, &f, &n)) != NULL; i++) {
        printf("{\"name\": \"%s\", \"fields\": [", name);
        for (size_t k = 0; k < n; k++)
            printf("%s{\"name\": \"%s\", \"type\": \"%s\", \"required\": %s, \"lo\": %.17g, "
                   "\"hi\": %.17g, \"open\": %s}",
                   k ? ", " : "", f[k].name, type_name(f[k].type), f[k].required ? "true" : "false",
                   f[k].lo, f[k].hi, f[k].open ? "true" : "false");
        printf("]}\n");
    }
    return 0;
}
