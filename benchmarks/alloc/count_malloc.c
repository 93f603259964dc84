/* malloc/realloc counter for benchmarks/alloc/core_allocations.py (LD_PRELOAD). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
static void* (*real_malloc)(size_t) = 0;
static void* (*real_calloc)(size_t, size_t) = 0;
static void* (*real_realloc)(void*, size_t) = 0;
long pa_count = 0; int pa_on = 0;
void* malloc(size_t n) { if (!real_malloc) real_malloc = dlsym(RTLD_NEXT, "malloc"); if (pa_on) pa_count++; return real_malloc(n); }
void* realloc(void* p, size_t n) { if (!real_realloc) real_realloc = dlsym(RTLD_NEXT, "realloc"); if (pa_on) pa_count++; return real_realloc(p, n); }
void pa_start(void) { pa_count = 0; pa_on = 1; }
long pa_stop(void) { pa_on = 0; return pa_count; }
