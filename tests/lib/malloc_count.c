/*
 * malloc_count.c - an LD_PRELOAD library that counts allocations (for
 * tests/steady_alloc.sh's check that a steady-state frame allocates no
 * brick memory).
 *
 * malloc, calloc, realloc and aligned allocations are counted and passed
 * on to glibc's own (__libc_*).  A call is "ours" when its return address
 * lies in the executable's code (the program, not a shared library), and
 * each such call site is counted on its own.  Calls made inside libraries
 * on our behalf (libpng, PoCL, Open MPI) are counted in the total only.
 * Allocations of MALLOC_COUNT_BIG (64 KiB) or more are counted apart,
 * wherever they come from: those are the ones that fragment the heap.
 *
 * At exit, with MALLOC_COUNT_OUT=PREFIX set, writes PREFIX.PID:
 *   exe PATH
 *   total N       every counted call
 *   ours N        calls from the executable
 *   ours_big N    of those, calls of 64 KiB or more
 *   big N         calls of 64 KiB or more, anywhere
 *   big_log2 K N  of those, N of 2^K to 2^(K+1) - 1 bytes
 *   site 0xOFF N  per call site in the executable (OFF from its load
 *                 address: addr2line -e PATH -f OFF names it)
 * Comparing two runs that differ only in the frame count gives what the
 * extra frames allocated.  Lock-free (atomics), so threads may allocate.
 */
#define _GNU_SOURCE
#include <link.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define MALLOC_COUNT_BIG (64 * 1024)
#define NSITES 4096

void *__libc_malloc(size_t n);
void *__libc_calloc(size_t k, size_t n);
void *__libc_realloc(void *p, size_t n);
void *__libc_memalign(size_t a, size_t n);

static atomic_ulong total, ours, big, ours_big, big_log2[48];
static uintptr_t exe_lo, exe_hi, exe_base;
static char exe_path[4096];
static _Atomic uintptr_t site_addr[NSITES];
static atomic_ulong site_n[NSITES];

static int find_exe(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size;
    (void)data;
    /* the first object is the program itself */
    uintptr_t lo = UINTPTR_MAX, hi = 0;
    for (int i = 0; i < info->dlpi_phnum; i++) {
        const ElfW(Phdr) *ph = &info->dlpi_phdr[i];
        if (ph->p_type != PT_LOAD || !(ph->p_flags & PF_X))
            continue;
        uintptr_t a = info->dlpi_addr + ph->p_vaddr;
        if (a < lo)
            lo = a;
        if (a + ph->p_memsz > hi)
            hi = a + ph->p_memsz;
    }
    exe_base = info->dlpi_addr;
    exe_lo = lo;
    exe_hi = hi;
    return 1;
}

__attribute__((constructor)) static void start(void)
{
    ssize_t n = readlink("/proc/self/exe", exe_path, sizeof exe_path - 1);
    exe_path[n > 0 ? n : 0] = '\0';
    dl_iterate_phdr(find_exe, NULL);
}

static void count(uintptr_t caller, size_t n)
{
    atomic_fetch_add(&total, 1);
    if (n >= MALLOC_COUNT_BIG) {
        atomic_fetch_add(&big, 1);
        int k = 0;
        while (k < 47 && ((size_t)2 << k) <= n)
            k++;
        atomic_fetch_add(&big_log2[k], 1);
    }
    if (caller < exe_lo || caller >= exe_hi)
        return;
    atomic_fetch_add(&ours, 1);
    if (n >= MALLOC_COUNT_BIG)
        atomic_fetch_add(&ours_big, 1);
    size_t h = (size_t)((caller * 0x9e3779b97f4a7c15u) >> 52) % NSITES;
    for (size_t k = 0; k < NSITES; k++, h = (h + 1) % NSITES) {
        uintptr_t cur = atomic_load(&site_addr[h]);
        if (cur == 0) {
            uintptr_t zero = 0;
            if (!atomic_compare_exchange_strong(&site_addr[h], &zero, caller) && zero != caller)
                continue;
            cur = caller;
        }
        if (cur == caller) {
            atomic_fetch_add(&site_n[h], 1);
            return;
        }
    }
}

#define CALLER ((uintptr_t)__builtin_extract_return_addr(__builtin_return_address(0)))

void *malloc(size_t n)
{
    count(CALLER, n);
    return __libc_malloc(n);
}

void *calloc(size_t k, size_t n)
{
    count(CALLER, k * n);
    return __libc_calloc(k, n);
}

void *realloc(void *p, size_t n)
{
    count(CALLER, n);
    return __libc_realloc(p, n);
}

int posix_memalign(void **out, size_t a, size_t n)
{
    count(CALLER, n);
    void *p = __libc_memalign(a, n);
    if (!p)
        return 12; /* ENOMEM */
    *out = p;
    return 0;
}

void *aligned_alloc(size_t a, size_t n)
{
    count(CALLER, n);
    return __libc_memalign(a, n);
}

__attribute__((destructor)) static void report(void)
{
    const char *prefix = getenv("MALLOC_COUNT_OUT");
    if (!prefix)
        return;
    char path[4200];
    snprintf(path, sizeof path, "%s.%ld", prefix, (long)getpid());
    FILE *f = fopen(path, "w");
    if (!f)
        return;
    fprintf(f, "exe %s\ntotal %lu\nours %lu\nours_big %lu\nbig %lu\n", exe_path,
            atomic_load(&total), atomic_load(&ours), atomic_load(&ours_big), atomic_load(&big));
    for (int k = 0; k < 48; k++)
        if (atomic_load(&big_log2[k]))
            fprintf(f, "big_log2 %d %lu\n", k, atomic_load(&big_log2[k]));
    for (size_t i = 0; i < NSITES; i++)
        if (atomic_load(&site_addr[i]))
            fprintf(f, "site 0x%lx %lu\n", (unsigned long)(site_addr[i] - exe_base),
                    atomic_load(&site_n[i]));
    fclose(f);
}
