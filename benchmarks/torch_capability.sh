#!/usr/bin/env bash
# How far an OOSTraj fit (seed 0, the demo's epoch-bounded config) and one checkpoint's evaluation
# move with torch's CPU capability (issue 22, item 5): each capability this CPU has fits a
# checkpoint, and every checkpoint is evaluated under every capability; the test SUMs are printed.
# Usage: bash benchmarks/torch_capability.sh [WORKDIR] [CAPABILITIES]   (default: runs/torch_capability, "default avx2")
set -euo pipefail
cd "$(dirname "$0")/.."
W=${1:-runs/torch_capability}
CAPS=${2:-default avx2}
O=${OOSTRAJ:-.venv/bin/oostraj}
mkdir -p "$W"
[ -f "$W/data/dataset.json" ] || $O generate synth-urban-static-v2-mini --out "$W/data" --workers 2 --no-progress
for cap in $CAPS; do
  [ -f "$W/ck-$cap/checkpoint.json" ] || ATEN_CPU_CAPABILITY=$cap $O train baselines.learned:OOSTraj --data "$W/data" \
    --out "$W/ck-$cap" --config baselines/configs/oostraj_demo.toml --seed 0 --no-progress
done
for ck in $CAPS; do for cap in $CAPS; do
  ATEN_CPU_CAPABILITY=$cap $O evaluate --data "$W/data" --checkpoint "$W/ck-$ck" --results "$W/res-$ck-$cap" \
    --no-progress > /dev/null
  python3 -c "import json, glob, sys; r = json.load(open(glob.glob(sys.argv[1] + '/*.json')[0])); \
print(f'checkpoint fitted under {sys.argv[2]:8s} evaluated under {sys.argv[3]:8s} test SUM {r[\"score\"][\"metrics\"][\"sum\"][\"mean\"]!r}')" \
    "$W/res-$ck-$cap" "$ck" "$cap"
done; done
