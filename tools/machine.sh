#!/bin/sh
# tools/machine.sh - one line naming this machine for benchmark CSVs and
# texts: CPU count and model, and the first OpenCL device (clinfo -l) with
# its platform version.  No commas (it goes into a CSV column as is).
cpu=$(sed -n 's/^model name[[:space:]]*: *//p' /proc/cpuinfo | head -n 1)
dev=$(clinfo -l 2>/dev/null | sed -n 's/^ *`-- Device #0: *//p' | head -n 1)
ver=$(clinfo 2>/dev/null | sed -n 's/^ *Platform Version *//p' | head -n 1 | awk '{print $3, $4}')
printf '%s vCPU %s; OpenCL %s %s\n' "$(nproc)" "${cpu:-unknown CPU}" "${ver:-unknown}" "${dev:-no device}" | tr -d ','
