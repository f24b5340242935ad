#!/usr/bin/env bash
# `make demo`: the whole pipeline on the built-in line-drawing scenario; outputs under demo-out/.
set -euo pipefail
RIPCLI=${1:-ripcli}
OUT=${2:-demo-out}
SCENE=fixtures/scenes/line-drawing-new.json   # a scene none of the demonstrations used
rm -rf "$OUT"
mkdir -p "$OUT"
step() { printf '\n== %s\n$ %s\n' "$1" "${*:2}"; "${@:2}"; }

step "1. record: synthesise 4 line-drawing demonstrations through the simulated PD stylus" \
  "$RIPCLI" record synth --scenario line-drawing --demos 4 --seed 1 --rate 100 -o "$OUT/demos"
step "   and a wrong one: the ink dip skipped" \
  "$RIPCLI" record synth --scenario line-drawing --variant skip-dip --demos 1 --seed 99 --rate 100 -o "$OUT/wrong"
step "2. characterise demonstrations 0-2 (3 is held out): RIPs, segments, split/merge EM" \
  "$RIPCLI" characterise "$OUT"/demos/demo-00[0-2].mcap -o "$OUT/line-drawing.json" --seed 1 --report
step "3. inspect the model" \
  "$RIPCLI" inspect "$OUT/line-drawing.json"
step "4. reproduce it in a new scene and execute it on the simulated stylus" \
  "$RIPCLI" reproduce "$OUT/line-drawing.json" --fiducials "$SCENE" -o "$OUT/reproduction.mcap" --simulate
"$RIPCLI" -q reproduce "$OUT/line-drawing.json" --fiducials "$SCENE" -o "$OUT/reproduction.csv"
step "5. recognise: the held-out demonstration and the wrong one (exit 3: one is not recognised)" \
  "$RIPCLI" recognise "$OUT/demos/demo-003.mcap" "$OUT/wrong/demo-000.mcap" --model "$OUT/line-drawing.json" \
  || [ $? -eq 3 ]
if "$RIPCLI" plot --help >/dev/null 2>&1; then
  step "6. plot the paper's figures" true
  "$RIPCLI" plot "$OUT"/demos/demo-00[0-2].mcap --kind demos -o "$OUT/fig2-demos.png"
  "$RIPCLI" plot "$OUT/line-drawing.json" "$OUT/demos/demo-000.mcap" --kind rips -o "$OUT/fig3-rips.png"
  "$RIPCLI" plot "$OUT/line-drawing.json" "$OUT"/demos/demo-00[0-2].mcap --fiducials "$SCENE" --kind segments \
    --segment 1 -o "$OUT/fig5-segment.png"
  "$RIPCLI" plot "$OUT/line-drawing.json" --fiducials "$SCENE" --kind reproduction -o "$OUT/fig6-reproduction.png"
fi
printf '\nOutputs in %s/:\n' "$OUT"
ls "$OUT"
