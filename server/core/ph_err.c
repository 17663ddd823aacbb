/* ph_err.c - error strings and the message helper. */
#include "ph_err.h"

#include <stdarg.h>
#include <stdio.h>

const char *ph_strerror(ph_err err)
{
    switch (err) {
#define PH_ERR_TEXT(name, num, code, text)                                                         \
    case name:                                                                                     \
        return text;
        PH_ERR_MAP(PH_ERR_TEXT)
#undef PH_ERR_TEXT
    }
    return "unknown error";
}

const char *ph_errcode(ph_err err)
{
    switch (err) {
#define PH_ERR_CODE(name, num, code, text)                                                         \
    case name:                                                                                     \
        return code;
        PH_ERR_MAP(PH_ERR_CODE)
#undef PH_ERR_CODE
    }
    return "unknown";
}

ph_err ph_fail(ph_msg *msg, ph_err err, const char *fmt, ...)
{
    if (msg) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(msg->text, sizeof msg->text, fmt, ap);
        va_end(ap);
    }
    return err;
}
