#!/bin/bash
# A benchmark, not a test (prints, asserts nothing): the release gateway on the embedded
# simulator tracking the spiral for 20 s beside three busy loops, with the control thread on
# normal scheduling or on SCHED_FIFO, and the tick jitter histogram from /metrics.
#   cargo build --release -p ugv-gateway && tests/bench/realtime_jitter.sh [PRIORITY|none]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cfg=$(mktemp --suffix=.toml)
sed -e 's/bind = "127.0.0.1:8080"/bind = "127.0.0.1:18080"/' \
    -e 's/^enabled = true/enabled = false/' "$root/configs/sim.toml" > "$cfg"
if [ "${1:-none}" != none ]; then
    sed -i "s/# realtime_priority = 50/realtime_priority = $1/" "$cfg"
fi
"$root/target/release/ugv-gateway" --config "$cfg" > /dev/null 2>&1 &
gw=$!
trap 'kill $gw 2>/dev/null; rm -f "$cfg"' EXIT
sleep 1.5
curl -sf -X POST localhost:18080/v1/trajectories -H 'content-type: application/json' \
    -d '{"kind":"primitive","shape":"spiral","reading":"S3","duration_s":60}' > /dev/null
curl -sf -X POST -H "X-UGV-Client: bench" localhost:18080/v1/arm > /dev/null
for _ in 1 2 3; do timeout 20 sh -c 'yes > /dev/null' & done
sleep 20
echo "control thread: ${1:-none}"
curl -sf localhost:18080/metrics | grep -E '^ugv_tick_(jitter|overruns|ticks)'
