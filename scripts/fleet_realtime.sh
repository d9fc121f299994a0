#!/usr/bin/env bash
# Realtime figures of `flotilla fleet` (docs/distributed.md, "Figures"): for a chain of N
# modules in coordinated DP at 100 Hz, one node process per module plus the world, all on this
# machine over loopback, the fraction of missed command deadlines and the latencies.
# Each size runs secured (mTLS and access control, the fleet's ephemeral keys) and `--insecure`
# (plain TCP), one after the other, so the two are measured in the same minutes.
# Usage: scripts/fleet_realtime.sh [SECONDS] [N...]   (needs `cargo build --release` first;
# FLOTILLA_BIN=PATH runs another build, e.g. the test profile's target/debug/flotilla)
# SECURITY=secured or SECURITY=insecure runs only that one.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-20}; shift || true
sizes=${*:-4 8 16 24 32}
bin=${FLOTILLA_BIN:-${CARGO_TARGET_DIR:-target}/release/flotilla}
modes=${SECURITY:-secured insecure}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%4s %9s %8s %8s %9s %9s %9s %9s %9s\n' N security ticks missed miss% cmd_p50us cmd_p99us rt_p99us peer_p99us
for n in $sizes; do
    cat > "$dir/chain_$n.ron" <<RON
(
    name: "rt_chain_$n",
    description: "$n modules in a chain, coordinated DP at 100 Hz (realtime capacity figure)",
    duration_s: $secs.0,
    dt_s: 0.01,
    seed: 1,
    fleet: Chain(count: $n, spacing_m: 2.1, origin: (x_m: 0.0, y_m: 0.0, yaw_deg: 0.0), start_offset: (x_m: 0.05, y_m: -0.05, yaw_deg: 1.0)),
    blend_s: 0.0,
    events: [(at_s: 0.0, action: Command((manoeuvre: "coordinated_dp")))],
    log: (every_n_steps: 100, max_modules: 3),
)
RON
    for mode in $modes; do
        flag=""
        if [ "$mode" = insecure ]; then flag=--insecure; fi
        "$bin" fleet "$dir/chain_$n.ron" --realtime $flag --out "$dir/out_${n}_$mode" > "$dir/log_${n}_$mode.txt" 2>&1 || true
        python3 - "$dir/out_${n}_$mode/summary.json" "$n" "$mode" <<'PY'
import json, sys
n, mode = int(sys.argv[2]), sys.argv[3]
try:
    s = json.load(open(sys.argv[1]))
    d = s["distributed"]
except Exception as e:
    print(f"{n:>4} {mode:>9} failed: {e}"); sys.exit(0)
ticks, missed = d["ticks"], d["missed_deadlines"]
peer = max((x["peer_latency"]["p99_us"] for x in d["nodes"]), default=0)
print(f"{n:>4} {mode:>9} {ticks:>8} {missed:>8} {100*missed/max(1,ticks*n):>8.3f}% {d['cmd_latency']['p50_us']:>9.0f} {d['cmd_latency']['p99_us']:>9.0f} {d['round_trip']['p99_us']:>9.0f} {peer:>9.0f}")
PY
    done
done
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
