/* host.c -- what the host process allows: the memory a frame may still take (host.h). */
#define _GNU_SOURCE
#include "host.h"
#include "testing.h"

#include <errno.h>
#include <inttypes.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <unistd.h>

/* The first line of a small file, or false. */
static bool read_line(const char *path, char *buf, size_t n)
{
    FILE *f = fopen(path, "re");
    if (!f)
        return false;
    bool ok = fgets(buf, (int)n, f) != NULL;
    fclose(f);
    if (ok)
        buf[strcspn(buf, "\n")] = '\0';
    return ok;
}

static bool read_u64(const char *path, uint64_t *v)
{
    char buf[64], *end;
    if (!read_line(path, buf, sizeof buf))
        return false;
    errno = 0;
    unsigned long long x = strtoull(buf, &end, 10);
    if (end == buf || errno)
        return false;
    *v = x;
    return true;
}

/* The value of `key` (a line "key value") in a memory.stat or meminfo-like file. */
static bool stat_value(const char *path, const char *key, uint64_t *v)
{
    FILE *f = fopen(path, "re");
    if (!f)
        return false;
    char line[256];
    size_t kl = strlen(key);
    bool found = false;
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, key, kl) && (line[kl] == ' ' || line[kl] == ':')) {
            const char *s = line + kl + 1;
            while (*s == ' ')
                s++;
            *v = strtoull(s, NULL, 10);
            found = true;
            break;
        }
    }
    fclose(f);
    return found;
}

static void consider(insitu__memory_budget *b, uint64_t avail, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

static void consider(insitu__memory_budget *b, uint64_t avail, const char *fmt, ...)
{
    if (b->known && avail >= b->bytes)
        return;
    b->known = true;
    b->bytes = avail;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(b->source, sizeof b->source, fmt, ap);
    va_end(ap);
}

static uint64_t sub0(uint64_t a, uint64_t b)
{
    return a > b ? a - b : 0;
}

/* cgroup v2: every level from ours up to the mount's root can hold a memory.max. In use is
 * memory.current less the inactive file cache, which the kernel reclaims before it kills. */
static void cgroup_v2(insitu__memory_budget *b, const char *mnt, const char *rel)
{
    char dir[4096];
    snprintf(dir, sizeof dir, "%s%s", mnt, rel);
    for (;;) {
        char path[4200], line[64];
        snprintf(path, sizeof path, "%s/memory.max", dir);
        if (read_line(path, line, sizeof line) && strcmp(line, "max") != 0) {
            uint64_t max = strtoull(line, NULL, 10), cur = 0, inactive = 0;
            snprintf(path, sizeof path, "%s/memory.current", dir);
            if (read_u64(path, &cur)) {
                snprintf(path, sizeof path, "%s/memory.stat", dir);
                stat_value(path, "inactive_file", &inactive);
                uint64_t used = sub0(cur, inactive);
                consider(b, sub0(max, used), "cgroup v2 %s: memory.max %" PRIu64 ", %" PRIu64 " in use",
                         dir, max, used);
            }
        }
        char *slash = strrchr(dir, '/');
        if (!slash || (size_t)(slash - dir) < strlen(mnt))
            break;
        *slash = '\0';
    }
}

/* cgroup v1: memory.limit_in_bytes of our memory cgroup (hierarchical limits are in
 * memory.stat's hierarchical_memory_limit); in use is usage less total_inactive_file. */
static void cgroup_v1(insitu__memory_budget *b, const char *rel)
{
    char dir[4096], path[4200];
    snprintf(dir, sizeof dir, "/sys/fs/cgroup/memory%s", rel);
    snprintf(path, sizeof path, "%s/memory.usage_in_bytes", dir);
    if (access(path, R_OK) != 0)
        snprintf(dir, sizeof dir, "/sys/fs/cgroup/memory"); /* a cgroup namespace: we are its root */
    uint64_t limit = 0, hier = 0, usage = 0, inactive = 0;
    snprintf(path, sizeof path, "%s/memory.limit_in_bytes", dir);
    if (!read_u64(path, &limit))
        return;
    snprintf(path, sizeof path, "%s/memory.stat", dir);
    if (stat_value(path, "hierarchical_memory_limit", &hier) && hier < limit)
        limit = hier;
    if (limit >= ((uint64_t)1 << 62))
        return; /* unlimited */
    snprintf(path, sizeof path, "%s/memory.usage_in_bytes", dir);
    if (!read_u64(path, &usage))
        return;
    snprintf(path, sizeof path, "%s/memory.stat", dir);
    stat_value(path, "total_inactive_file", &inactive);
    uint64_t used = sub0(usage, inactive);
    consider(b, sub0(limit, used), "cgroup v1 %s: memory.limit_in_bytes %" PRIu64 ", %" PRIu64 " in use",
             dir, limit, used);
}

void insitu__memory_budget_get(insitu__memory_budget *b)
{
    memset(b, 0, sizeof *b);
    uint64_t hook = insitu__memory_budget_override();
    if (hook) {
        consider(b, hook, "the test hook's budget");
        return;
    }
    FILE *f = fopen("/proc/self/cgroup", "re");
    if (f) {
        char line[4096];
        while (fgets(line, sizeof line, f)) {
            line[strcspn(line, "\n")] = '\0';
            char *c1 = strchr(line, ':'), *c2 = c1 ? strchr(c1 + 1, ':') : NULL;
            if (!c2)
                continue;
            *c1 = *c2 = '\0';
            const char *ctrl = c1 + 1, *rel = c2 + 1;
            if (!strcmp(line, "0") && !ctrl[0]) {
                if (access("/sys/fs/cgroup/cgroup.controllers", R_OK) == 0)
                    cgroup_v2(b, "/sys/fs/cgroup", strcmp(rel, "/") ? rel : "");
                else if (access("/sys/fs/cgroup/unified/cgroup.controllers", R_OK) == 0)
                    cgroup_v2(b, "/sys/fs/cgroup/unified", strcmp(rel, "/") ? rel : "");
            } else {
                char list[512];
                snprintf(list, sizeof list, ",%s,", ctrl);
                if (strstr(list, ",memory,"))
                    cgroup_v1(b, strcmp(rel, "/") ? rel : "");
            }
        }
        fclose(f);
    }
    uint64_t kb = 0;
    if (stat_value("/proc/meminfo", "MemAvailable", &kb))
        consider(b, kb * 1024, "/proc/meminfo MemAvailable %" PRIu64 " kB", kb);
    struct rlimit rl;
    if (getrlimit(RLIMIT_AS, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY) {
        char line[128];
        unsigned long long pages = 0;
        long page = sysconf(_SC_PAGESIZE);
        if (read_line("/proc/self/statm", line, sizeof line) && sscanf(line, "%llu", &pages) == 1 && page > 0) {
            uint64_t vm = (uint64_t)pages * (uint64_t)page;
            consider(b, sub0((uint64_t)rl.rlim_cur, vm),
                     "RLIMIT_AS %" PRIu64 ", %" PRIu64 " of address space mapped", (uint64_t)rl.rlim_cur, vm);
        }
    }
}
