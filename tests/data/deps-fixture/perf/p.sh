#!/bin/sh
# Open MPI is in PERF_PACKAGES: fine here, not in tests/.
timeout 10 mpirun -np 2 true
