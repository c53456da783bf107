# The fixture of tests/deps.sh: lists without gcc, clinfo or xxd; one
# package that does not exist; Open MPI for perf/ only.
PACKAGES := coreutils
TEST_PACKAGES := python3 time no-such-package-depcheck
PERF_PACKAGES := openmpi-bin

all:
	$(CC) -c x.c -o x.o
