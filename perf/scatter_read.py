#!/usr/bin/python3
"""perf/scatter_read.py MB FILE... - the disk's rate for what a disk-bound
frame reads: brick-sized (512 KiB) pieces at random places of each file,
hinted ahead the way owner readahead hints them (posix_fadvise WILLNEED,
kernel read-around off) and then read.  One thread per file, as the owners
do; each file's page cache is dropped first (DONTNEED on that file only).
Prints MB/s of the files together (MB = 10^6 bytes)."""
import os
import random
import sys
import threading
import time

PIECE = 512 * 1024


def one(path, nbytes, seed):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_RANDOM)
        size = os.fstat(fd).st_size
        rnd = random.Random(seed)
        n = min(nbytes, size) // PIECE
        offs = rnd.sample(range(size // PIECE), n)
        for o in offs:
            os.posix_fadvise(fd, o * PIECE, PIECE, os.POSIX_FADV_WILLNEED)
        for o in offs:
            os.pread(fd, PIECE, o * PIECE)
        return n * PIECE
    finally:
        os.close(fd)


def main():
    if len(sys.argv) < 3:
        sys.exit("usage: scatter_read.py MB FILE...")
    want = int(sys.argv[1]) << 20
    files = sys.argv[2:]
    got = [0] * len(files)

    def run(k):
        got[k] = one(files[k], want, k)
    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(files))]
    t0 = time.time()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    dt = time.time() - t0
    for f in files:   # leave the page cache as it was found: without them
        fd = os.open(f, os.O_RDONLY)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        os.close(fd)
    print("%.1f" % (sum(got) / dt / 1e6))


if __name__ == "__main__":
    main()
