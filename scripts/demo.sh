#!/usr/bin/env bash
# `make demo`: the whole pipeline on the built-in line-drawing scenario; outputs under demo-out/.
set -euo pipefail
RIPCLI=${1:-ripcli}
OUT=${2:-demo-out}
rm -rf "$OUT"
mkdir -p "$OUT"
step() { printf '\n\033[1m== %s\033[0m\n$ %s\n' "$1" "${*:2}"; "${@:2}"; }

step "1. record: synthesise 3 line-drawing demonstrations through the simulated stylus" \
  "$RIPCLI" record synth --scenario line-drawing --demos 3 --seed 1 --rate 100 -o "$OUT/demos"
step "2. characterise: RIPs, segments, split/merge EM -> model" \
  "$RIPCLI" characterise "$OUT"/demos/demo-*.mcap -o "$OUT/line-drawing.json" --seed 1 --report
step "3. inspect the model (the paper's ~100 doubles)" \
  "$RIPCLI" inspect "$OUT/line-drawing.json"
