/* fuzz_common.c - scratch files and checks for the fuzz harnesses; see
 * fuzz_common.h. */
#define _POSIX_C_SOURCE 200809L
#include "fuzz_common.h"

#include "bw.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define MAX_NAMES 32

static char dir[256];
static char path[512];
/* Everything created in the scratch directory, for the cleanup at exit. */
static char *names[MAX_NAMES];
static int is_dir[MAX_NAMES];
static int nnames;

void fuzz_fail(const char *file, int line, const char *msg)
{
    fprintf(stderr, "%s:%d: FUZZ CHECK FAILED: %s (last error: %s)\n", file,
            line, msg, bw_errmsg());
    abort();
}

static void cleanup(void)
{
    for (int i = nnames - 1; i >= 0; i--) {
        snprintf(path, sizeof path, "%s/%s", dir, names[i]);
        if (is_dir[i])
            rmdir(path);
        else
            unlink(path);
        free(names[i]);
    }
    rmdir(dir);
}

static void remember(const char *name, int folder)
{
    for (int i = 0; i < nnames; i++)
        if (strcmp(names[i], name) == 0)
            return;
    FUZZ_CHECK(nnames < MAX_NAMES, "too many scratch names");
    names[nnames] = strdup(name);
    FUZZ_CHECK(names[nnames] != NULL, "out of memory");
    is_dir[nnames++] = folder;
}

/* Removes path and, if it is a folder, what it holds (two levels: the
 * scratch layout). */
static void remove_tree(const char *p, int depth)
{
    DIR *d = depth < 2 ? opendir(p) : NULL;
    struct dirent *e;
    char sub[768];
    while (d && (e = readdir(d)) != NULL) {
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
            continue;
        snprintf(sub, sizeof sub, "%s/%s", p, e->d_name);
        remove_tree(sub, depth + 1);
    }
    if (d)
        closedir(d);
    if (rmdir(p) != 0)
        unlink(p);
}

/* Scratch directories of fuzzers that died (a crash skips the cleanup at
 * exit): bwfuzz.PID in base whose process is gone. */
static void remove_stale(const char *base)
{
    DIR *d = opendir(base);
    struct dirent *e;
    char p[512];
    while (d && (e = readdir(d)) != NULL) {
        long pid;
        char *end;
        if (strncmp(e->d_name, "bwfuzz.", 7) != 0)
            continue;
        pid = strtol(e->d_name + 7, &end, 10);
        if (*end != '\0' || pid <= 0 || kill((pid_t)pid, 0) == 0 || errno != ESRCH)
            continue;
        snprintf(p, sizeof p, "%s/%s", base, e->d_name);
        remove_tree(p, 0);
    }
    if (d)
        closedir(d);
}

const char *fuzz_path(const char *name)
{
    const char *slash = strchr(name, '/');
    if (dir[0] == '\0') {
        struct stat st;
        const char *base = stat("/dev/shm", &st) == 0 && S_ISDIR(st.st_mode)
                           ? "/dev/shm" : "/tmp";
        remove_stale(base);
        snprintf(dir, sizeof dir, "%s/bwfuzz.%ld", base, (long)getpid());
        FUZZ_CHECK(mkdir(dir, 0700) == 0 || errno == EEXIST,
                   "cannot create the scratch directory");
        atexit(cleanup);
    }
    if (slash) {
        char sub[256];
        snprintf(sub, sizeof sub, "%.*s", (int)(slash - name), name);
        snprintf(path, sizeof path, "%s/%s", dir, sub);
        FUZZ_CHECK(mkdir(path, 0700) == 0 || errno == EEXIST,
                   "cannot create a scratch folder");
        remember(sub, 1);
    }
    snprintf(path, sizeof path, "%s/%s", dir, name);
    return path;
}

const char *fuzz_write(const char *name, const void *data, size_t n)
{
    const char *p = fuzz_path(name);
    const char *b = data;
    int fd = open(p, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    FUZZ_CHECK(fd >= 0, "cannot create a scratch file");
    remember(name, 0);
    while (n > 0) {
        ssize_t w = write(fd, b, n);
        FUZZ_CHECK(w > 0, "cannot write a scratch file");
        b += w;
        n -= (size_t)w;
    }
    FUZZ_CHECK(close(fd) == 0, "cannot close a scratch file");
    return p;
}

void fuzz_remove(const char *name)
{
    unlink(fuzz_path(name));
}
