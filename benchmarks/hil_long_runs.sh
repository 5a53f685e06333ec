#!/usr/bin/env bash
# Issue 8 real-time figures (docs/benchmarks.md, "Long runs"): about 24 min; run on a quiet machine, in the venv. Outputs in $OUT.
set -u
cd "$(dirname "$0")/.."
mkdir -p "${OUT:-hil-long-runs}"
: "${NUMBA_CACHE_DIR:=.ci/numba-cache}"; export NUMBA_CACHE_DIR
gcc -O2 -std=c99 -D_GNU_SOURCE -o ${OUT:-hil-long-runs}/bare hil/bare_loop.c -lm
git rev-parse --short HEAD > ${OUT:-hil-long-runs}/commit.txt
uptime > ${OUT:-hil-long-runs}/uptime_start.txt
# 1. in-process HIL, 10 min at 1 kHz, SCHED_FIFO 80 + mlockall, bare C loop concurrently
python -m hil.bench_realtime --duration 600 --rate-khz 1 --priority 80 --concurrent --json > ${OUT:-hil-long-runs}/inproc_600s.json 2> ${OUT:-hil-long-runs}/inproc_600s.err
uptime >> ${OUT:-hil-long-runs}/uptime_start.txt
# 2. drives in their own process over udp_multicast, controller realtime SCHED_FIFO 80, 10 min; misses counted, not faulted
G=239.74.200.7
chrt -f 80 python -m drsc_rt.cli hil drive path1 -i udp_multicast -c $G --idle-timeout 120 --duration 600 > ${OUT:-hil-long-runs}/sep_drive.out 2> ${OUT:-hil-long-runs}/sep_drive.err &
DP=$!
${OUT:-hil-long-runs}/bare 1000 600 80 100 > ${OUT:-hil-long-runs}/sep_bare.json 2>&1 &
BP=$!
python -m drsc_rt.cli hil controller path1 -i udp_multicast -c $G --mode realtime --rt-priority 80 --duration 600 \
   --max-misses 1000000 --json --wait-nodes 60 > ${OUT:-hil-long-runs}/sep_600s.json 2> ${OUT:-hil-long-runs}/sep_600s.err
echo "controller rc=$?" >> ${OUT:-hil-long-runs}/sep_600s.err
kill -TERM $DP; wait $DP; echo "drive rc=$?" >> ${OUT:-hil-long-runs}/sep_drive.err  # the drive stays on the bus until signalled
wait $BP
uptime >> ${OUT:-hil-long-runs}/uptime_start.txt
# 3. highest rate without a miss: 60 s at 1, 2, 4 kHz, in-process, SCHED_FIFO 80, bare loop concurrently
python -m hil.bench_realtime --duration 60 --rate-khz 1,2,4 --priority 80 --concurrent --json > ${OUT:-hil-long-runs}/rates_60s.json 2> ${OUT:-hil-long-runs}/rates_60s.err
uptime >> ${OUT:-hil-long-runs}/uptime_start.txt
echo done > ${OUT:-hil-long-runs}/DONE
