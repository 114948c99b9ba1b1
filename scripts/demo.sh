#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine: install the dependencies, build, calibrate on the
# paper's Table 3, relocalize a flaw in a generated 3D frame, then run the paper's Fig. 9
# experiment in the digital twin (10 trials with and without the 3D relocalization) and draw it.
# Outputs go to out/ (override with OUT=DIR; TRIALS=N for a shorter or longer Fig. 9).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-out}

bash scripts/install-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release --target billetmark
bm=build/release/app/billetmark
mkdir -p "$out"

echo
echo "== 1. Calibration (Section 6.1) on Table 3 as printed: pair 6 is caught and dropped"
"$bm" calibrate --pairs tests/data/table3_printed.csv --drop-outliers --out "$out/calib.yaml"

echo
echo "== 2. A 3D camera frame of a billet rolled 6 deg, 12 mm to the side, 8 mm low"
"$bm" synth-cloud --out "$out/frame.pcd" --truth "$out/frame_truth.json" \
  --roll-deg 6 --yaw-deg 1 --lateral-mm 12 --height-mm -8 --seed 1

echo
echo "== 3. Relocalize the flaw starts of Table 4's first two trials (Fig. 6, Eqs. 4-5, Eq. 7)"
"$bm" locate --cloud "$out/frame.pcd" --face A --x2d 55 --calib "$out/calib.yaml"
"$bm" locate --cloud "$out/frame.pcd" --face B --x2d 81 --calib "$out/calib.yaml" \
  --json >"$out/locate_B.json"
echo "face B result: $out/locate_B.json"

echo
echo "== 4. Fig. 9 in the twin: each trial with and without relocalization on the same seed"
"$bm" fig9 --out "$out/fig9" --trials "${TRIALS:-10}"
echo
echo "done: outputs in $out/"
