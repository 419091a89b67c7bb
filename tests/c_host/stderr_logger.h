/*
 * The FMI 2.0 logger of our C hosts (tests/c_host/fmi_host.c, benchmarks/fmi_call_timing.c): every message on
 * stderr as "log <instance> <status> <category>: <message>", formatted as FMI 2.0 asks (the message is a format
 * string). A NULL instance name or category is printed as "?" or nothing: a host must not crash on an FMU's bug.
 */
#ifndef COOPFMU_STDERR_LOGGER_H
#define COOPFMU_STDERR_LOGGER_H

#include <stdarg.h>
#include <stdio.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "log %s %d %s: ", name ? name : "?", (int)status, category ? category : "");
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

#endif
