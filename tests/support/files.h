/* files.h -- small file helpers the robustness tests share: counting a folder's entries,
 * reading a whole file, comparing a file with bytes read before. */
#ifndef INSITU_TESTS_FILES_H
#define INSITU_TESTS_FILES_H

#include <dirent.h>
#include <errno.h>
#include <sched.h>
#include <sys/mount.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Entries in folder d whose name contains needle (NULL: every entry); -1 if d is unreadable. */
static inline int count_files(const char *d, const char *needle)
{
    DIR *dp = opendir(d);
    if (!dp)
        return -1;
    int n = 0;
    struct dirent *e;
    while ((e = readdir(dp)))
        if (e->d_name[0] != '.' && (!needle || strstr(e->d_name, needle)))
            n++;
    closedir(dp);
    return n;
}

/* The whole file (malloc'd) and its length, or NULL (*len 0). */
static inline unsigned char *slurp(const char *path, size_t *len)
{
    *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *b = malloc(n > 0 ? (size_t)n : 1);
    if (b && fread(b, 1, (size_t)n, f) != (size_t)n) {
        free(b);
        b = NULL;
    }
    fclose(f);
    *len = (size_t)n;
    return b;
}

/* Whether the file at path holds exactly the na bytes at a. */
static inline bool same_bytes(const unsigned char *a, size_t na, const char *path)
{
    size_t nb = 0;
    unsigned char *b = slurp(path, &nb);
    bool same = a && b && na == nb && memcmp(a, b, na) == 0;
    free(b);
    return same;
}

/* Mounts a 512 KiB tmpfs on mnt in a private mount namespace of the calling process (a test's
 * child, so that nothing outlives it); 0, or the errno of the step that failed (no
 * CAP_SYS_ADMIN, ...). */
static inline int mount_small_tmpfs(const char *mnt)
{
    if (unshare(CLONE_NEWNS) != 0 || mount("none", "/", NULL, MS_REC | MS_PRIVATE, NULL) != 0 ||
        mount("insitu_test", mnt, "tmpfs", 0, "size=512k") != 0)
        return errno ? errno : -1;
    return 0;
}

#endif /* INSITU_TESTS_FILES_H */
