#!/usr/bin/env bash
# Cross-process HIL over python-can udp_multicast inside a private network namespace:
# `cableloop sim` and `cableloop run` as two processes; multicast never leaves the namespace.
# Usage: unshare -n bash scripts/netns_hil.sh OUTDIR CONFIG [kill|stall|burst|simstall]
#   kill: SIGKILL the controller mid-run; the simulator's summary then shows the nodes'
#   watchdog faults (COMMAND_TIMEOUT).
#   stall: SIGSTOP the controller for 0.2 s mid-run (a stall beyond the node watchdog), then
#   SIGCONT: the nodes fault (COMMAND_TIMEOUT) and the controller e-stops on seeing it.
#   burst: a normal run, but node 1 holds its answers back for 30 ms (30 SYNCs) 3.5 s after
#   the simulator started, then sends them in one burst (fault burst: a stalled node).
#   simstall: SIGSTOP the simulator process for 25 ms mid-run, then SIGCONT: it catches up
#   the SYNCs that arrived meanwhile and every node's answers come late, interleaved.
set -euo pipefail
out=$1; cfg=$2; mode=${3:-normal}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${CABLELOOP_BIN:-$here/.venv/bin/cableloop}
if [ "$(readlink /proc/self/ns/net)" = "$(readlink /proc/1/ns/net)" ]; then
  echo "refusing: not in a private network namespace (run under: unshare -n)" >&2; exit 2
fi
ip link set lo up
ip route add 224.0.0.0/4 dev lo
mkdir -p "$out"
faults=()
[ "$mode" = burst ] && faults=(--fault burst:node=1,at=3.5,duration=0.03)
"$bin" sim "$cfg" --interface udp_multicast --mode realtime --duration 60 --json "${faults[@]}" > "$out/sim.json" 2> "$out/sim.err" &
sim=$!
py="$(dirname "$bin")/python"
[ -x "$py" ] || py=python3
# Readiness from the bus itself, never a fixed sleep: the simulator's heartbeats (STATUS 0x701-2),
# then the controller's SYNCs (CMD 0x010) before a fault is injected into a running loop.
wait_for() { "$py" "$here/scripts/wait_frames.py" --interface udp_multicast "$@"; }
wait_for --ids 0x701,0x702 --timeout 120
if [ "$mode" = kill ]; then
  "$bin" run "$cfg" --can udp_multicast --periods 20 --json > "$out/run.json" 2> "$out/run.err" &
  run=$!
  wait_for --ids 0x010 --count 1000 --timeout 120 --while-pid $run || true   # a run that ended first: the test judges it
  kill -KILL $run 2>/dev/null || true
  wait $run || true
  sleep 0.5
elif [ "$mode" = stall ]; then
  "$bin" run "$cfg" --can udp_multicast --periods 20 --json > "$out/run.json" 2> "$out/run.err" &
  run=$!
  wait_for --ids 0x010 --count 1000 --timeout 120 --while-pid $run || true   # a run that ended first: the test judges it
  kill -STOP $run 2>/dev/null || true
  sleep 0.2
  kill -CONT $run 2>/dev/null || true
  set +e
  wait $run
  echo $? > "$out/run.rc"
  set -e
elif [ "$mode" = simstall ]; then
  "$bin" run "$cfg" --can udp_multicast --periods 2 --ramp-periods 1 --json --can-log "$out/run.log" \
      > "$out/run.json" 2> "$out/run.err" &
  run=$!
  wait_for --ids 0x010 --count 300 --timeout 120 --while-pid $run || true
  kill -STOP $sim
  sleep 0.025
  kill -CONT $sim
  set +e
  wait $run
  echo $? > "$out/run.rc"
  set -e
else
  set +e
  "$bin" run "$cfg" --can udp_multicast --periods 2 --ramp-periods 1 --json --can-log "$out/run.log" --timing-log "$out/timing.csv" \
      > "$out/run.json" 2> "$out/run.err"
  echo $? > "$out/run.rc"
  set -e
fi
kill -TERM $sim 2>/dev/null || true
wait $sim || true
