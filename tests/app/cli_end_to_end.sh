#!/usr/bin/env bash
# The CLI as a user runs it: every command, its JSON, its exit codes and its one-line errors.
# Usage: cli_end_to_end.sh DATA_DIR WORK_DIR   (BILLETMARK = the executable)
set -u
data=$1
work=$2
bm=${BILLETMARK:?set BILLETMARK to the billetmark executable}
rm -rf "$work" && mkdir -p "$work"
failures=0
passes=0
check() {  # check NAME CONDITION...
  local name=$1
  shift
  if "$@"; then
    passes=$((passes + 1))
  else
    echo "FAIL: $name"
    failures=$((failures + 1))
  fi
}
json() { python3 -c "import json,sys; d=json.load(open('$1')); print($2)"; }
fails_with() {  # fails_with PATTERN CMD...: non-zero exit, exactly one stderr line matching
  local pattern=$1
  shift
  "$@" >"$work/out.txt" 2>"$work/err.txt"
  local rc=$?
  [ "$rc" -ne 0 ] || { echo "  expected failure, got exit 0: $*"; return 1; }
  [ "$(wc -l <"$work/err.txt")" -eq 1 ] || { echo "  stderr not one line:"; cat "$work/err.txt"; return 1; }
  grep -q -- "$pattern" "$work/err.txt" || { echo "  stderr lacks '$pattern':"; cat "$work/err.txt"; return 1; }
}

# --help and a subcommand per job
check "help lists subcommands" bash -c "'$bm' --help | grep -q calibrate && '$bm' --help | grep -q locate"

# calibrate: Table 3 as printed flags pair 6 and refuses to write without a decision
fails_with "pair 6 does not fit" "$bm" calibrate --pairs "$data/table3_printed.csv" --out "$work/c.yaml"
check "printed table refused" test $? -eq 0
check "no file written on refusal" test ! -e "$work/c.yaml"
"$bm" calibrate --pairs "$data/table3_printed.csv" --json >"$work/cal_printed.json" 2>/dev/null
check "json printed even when refused" test "$(json "$work/cal_printed.json" "d['outliers']")" = "[6]"
check "six residuals" test "$(json "$work/cal_printed.json" "len(d['residuals_mm'])")" = "6"
"$bm" calibrate --pairs "$data/table3_printed.csv" --drop-outliers --out "$work/calib.yaml" --json >"$work/cal.json"
check "drop-outliers exits 0" test $? -eq 0
check "drop-outliers rms < 11" python3 -c "import json; d=json.load(open('$work/cal.json')); assert d['rms_mm'] < 11 and d['fits']['all_pairs']['rms_mm'] > 40, d"
check "both fits reported" python3 -c "import json; d=json.load(open('$work/cal.json')); assert set(d['fits']) == {'all_pairs','without_outliers'}"
check "calibration file written" grep -q "kind: billetmark.calibration.cam3d_to_manip" "$work/calib.yaml"
# corrected pair 6
sed 's/^6,-118.263,-703.891,-568.578,67.579/6,-118.263,-703.891,-568.578,-67.579/' "$data/table3_printed.csv" >"$work/table3_corrected.csv"
"$bm" calibrate --pairs "$work/table3_corrected.csv" --json >"$work/cal_fixed.json"
check "corrected: no outliers, rms <= 11.11" python3 -c "import json; d=json.load(open('$work/cal_fixed.json')); assert d['outliers'] == [] and d['rms_mm'] <= 11.11, d"
# bad pairs files
printf 'k,p_x_mm,p_y_mm,p_z_mm,q_x_mm,q_y_mm,q_z_mm\n1,0,0,0,0,0,0\n2,1,x,0,1,0,0\n' >"$work/bad.csv"
fails_with "bad.csv:3: p_y: 'x' is not a number" "$bm" calibrate --pairs "$work/bad.csv"
check "bad number" test $? -eq 0
printf 'k,p_x_mm,p_y_mm,p_z_mm,q_x_mm,q_y_mm,q_z_mm\n1,0,0,0,0,0,0\n2,10,0,0,10,0,0\n3,20,0,0,20,0,0\n' >"$work/line.csv"
fails_with "collinear" "$bm" calibrate --pairs "$work/line.csv"
check "collinear refused" test $? -eq 0
printf 'k,p_x_mm,p_y_mm,p_z_mm,q_x_mm,q_y_mm,q_z_mm\n1,0,0,0,0,0,0\n2,10,0,0,10,0,0\n' >"$work/two.csv"
fails_with "3" "$bm" calibrate --pairs "$work/two.csv"
check "two pairs refused" test $? -eq 0

# synth-cloud + locate, organized PCD, both methods, with the calibration
"$bm" synth-cloud --out "$work/cloud.pcd" --truth "$work/truth.json" --width 800 --height 320 --roll-deg 6 --lateral-mm 12 --height-mm -8 --seed 4 >/dev/null
check "synth wrote" test -s "$work/cloud.pcd"
for m in fast paper; do
  "$bm" locate --cloud "$work/cloud.pcd" --face A --x2d 55 --calib "$work/calib.yaml" --method $m --json >"$work/loc_$m.json"
  check "locate $m exits 0" test $? -eq 0
  check "locate $m keys" python3 -c "
import json; d=json.load(open('$work/loc_$m.json'))
for k in ('point_cam_mm','point_manip_mm','faces','timings_ms'): assert k in d, k
for f in 'AB':
  for k in ('plane','inliers','x_min_mm','x_max_mm'): assert k in d['faces'][f], (f,k)
assert abs(d['pose']['roll_deg'] - 6) < 0.2, d['pose']"
  check "locate $m matches truth" python3 -c "
import json; d=json.load(open('$work/loc_$m.json')); t=json.load(open('$work/truth.json'))['faces']['A']
xmax, xmin = t['x_max_mm'], t['x_min_mm']; n=t['normal']; off=t['offset_mm']
x = xmax - 55*(xmax-xmin)/140; z = -(off + n[0]*x)/n[2]
p = d['point_cam_mm']; err = ((p[0]-x)**2 + p[1]**2 + (p[2]-z)**2)**0.5
assert err < 0.3, (p, x, z, err)"
done
# the same frame as PLY (unorganized) and as a depth PNG
"$bm" synth-cloud --out "$work/cloud.ply" --width 800 --height 320 --roll-deg 6 --seed 4 >/dev/null
"$bm" locate --cloud "$work/cloud.ply" --face B --x2d 30 --json >"$work/loc_ply.json"
check "locate ply" test $? -eq 0
"$bm" synth-cloud --out "$work/depth.png" --width 800 --height 320 --roll-deg 6 --seed 4 >/dev/null
check "png intrinsics written" test -s "$work/depth.yaml"
"$bm" locate --cloud "$work/depth.png" --face B --x2d 30 --json >"$work/loc_png.json"
check "locate png" test $? -eq 0

# bad input: one clear line, non-zero exit
fails_with "no such file" "$bm" locate --cloud "$work/missing.pcd" --face A --x2d 10
check "missing file" test $? -eq 0
head -c 3000 "$work/cloud.pcd" >"$work/truncated.pcd"
fails_with "truncated.pcd" "$bm" locate --cloud "$work/truncated.pcd" --face A --x2d 10
check "truncated pcd" test $? -eq 0
head -c 2000 /dev/urandom >"$work/garbage.ply"
fails_with "garbage.ply" "$bm" locate --cloud "$work/garbage.ply" --face A --x2d 10
check "garbage ply" test $? -eq 0
printf 'ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0.01 0.0 0.55\n0.02 0.01 0.56\n0.0 0.02 0.57\n' >"$work/metres.ply"
fails_with "metres" "$bm" locate --cloud "$work/metres.ply" --face A --x2d 10
check "metres refused" test $? -eq 0
printf 'ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\nnan nan nan\nnan nan nan\n' >"$work/nan.ply"
fails_with "no valid" "$bm" locate --cloud "$work/nan.ply" --face A --x2d 10
check "all-NaN refused" test $? -eq 0
"$bm" locate --cloud "$work/nan.ply" --face A --x2d 10 --json >"$work/nan.json" 2>/dev/null
check "json on an all-NaN cloud: no_cloud" test "$(json "$work/nan.json" "d['status']")" = "no_cloud"
# files that are not PCD at all (PCL's reader crashed on these): refused by their header
: >"$work/empty.pcd"
fails_with "empty.pcd: not a PCD file (the file is empty)" "$bm" locate --cloud "$work/empty.pcd" --face A --x2d 10
check "empty pcd refused" test $? -eq 0
echo hello >"$work/hello.pcd"
fails_with "hello.pcd: not a PCD file (line 1 starts with 'hello'" "$bm" locate --cloud "$work/hello.pcd" --face A --x2d 10
check "text pcd refused" test $? -eq 0
"$bm" locate --cloud "$work/hello.pcd" --face A --x2d 10 --json >"$work/hello.json" 2>/dev/null
check "json on a file that is not a cloud: unreadable_cloud" test "$(json "$work/hello.json" "d['status']")" = "unreadable_cloud"
printf 'VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA ascii\n' >"$work/none.pcd"
"$bm" locate --cloud "$work/none.pcd" --face A --x2d 10 --json >"$work/none.json" 2>/dev/null
check "json on a cloud of 0 points: no_cloud" test "$(json "$work/none.json" "d['status']")" = "no_cloud"
printf 'VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n' >"$work/noz.pcd"
fails_with "its FIELDS have no z" "$bm" locate --cloud "$work/noz.pcd" --face A --x2d 10
check "pcd without z refused" test $? -eq 0
fails_with "cannot write: the folder" "$bm" synth-cloud --out "$work/no_such_dir/x.pcd"
check "synth-cloud into a missing folder" test $? -eq 0
"$bm" synth-cloud --out "$work/narrow.pcd" --width 300 --height 320 --seed 4 >/dev/null
fails_with "face_occluded" "$bm" locate --cloud "$work/narrow.pcd" --face A --x2d 10
check "face not fully visible" test $? -eq 0
fails_with "outside face A" "$bm" locate --cloud "$work/cloud.pcd" --face A --x2d 200
check "x2d beyond the face" test $? -eq 0
"$bm" locate --cloud "$work/narrow.pcd" --face A --x2d 10 --json >"$work/fail.json" 2>/dev/null
check "json on failure names status" test "$(json "$work/fail.json" "d['status']")" = "face_occluded"
printf 'face_extraction:\n  ransac_distance_mm: -1\n' >"$work/bad_config.yaml"
fails_with "bad_config.yaml:2: face_extraction.ransac_distance_mm: ransac_distance_mm must be > 0" \
  "$bm" locate --cloud "$work/cloud.pcd" --face A --x2d 10 --config "$work/bad_config.yaml"
check "bad config: its line and key, in the file's units" test $? -eq 0
printf 'face_extraction:\n  ransac_iterations: 100\n  crop_z_max_mm: 100\nprojection:\n  edge_a: x_max\n  face_width_mm: -5\n' >"$work/bad_config2.yaml"
fails_with "bad_config2.yaml:3: face_extraction.crop_z_max_mm: crop_z_min_mm must be > 0 and below crop_z_max_mm" \
  "$bm" locate --cloud "$work/cloud.pcd" --face A --x2d 10 --config "$work/bad_config2.yaml"
check "a limit between two keys: at the one the file sets" test $? -eq 0
printf 'projection:\n  edge_a: x_max\n  face_width_mm: -5\n' >"$work/bad_config3.yaml"
fails_with "bad_config3.yaml:3: projection.face_width_mm: face_width_mm must be > 0" \
  "$bm" locate --cloud "$work/cloud.pcd" --face A --x2d 10 --config "$work/bad_config3.yaml"
check "a projection key at its line" test $? -eq 0

# detect: recorded MT frames, JSON and overlays
if [ -n "${MAKE_MT_FRAMES:-}" ]; then
  "$MAKE_MT_FRAMES" "$work/mt" 5 >"$work/mt_truth.json"
  "$bm" detect --images "$work/mt" --face A --mm-per-px 0.1 --step-mm 100 --face-range-mm 0,140 \
    --billet-length-mm 700 --json --overlay "$work/mt_overlay" >"$work/detect.json"
  check "detect runs" test $? -eq 0
  check "detect finds both flaws" test "$(json "$work/detect.json" "len(d['flaws'])")" = "2"
  check "detect geometry" python3 -c "
import json
d = json.load(open('$work/detect.json')); t = json.load(open('$work/mt_truth.json'))
for f, g in zip(sorted(d['flaws'], key=lambda f: f['x2d_mm']), t['flaws']):
    assert f['face'] == 'A'
    assert abs(f['x2d_mm'] - g['x2d_mm']) < 0.3, (f, g)
    assert abs(f['start_mm'] - g['start_mm']) < 1.0, (f, g)
    assert set(f) >= {'face', 'x2d_mm', 'start_mm', 'length_mm', 'width_mm', 'score'}"
  check "overlays written" test "$(ls "$work/mt_overlay" | wc -l)" = "$(ls "$work/mt" | wc -l)"
  "$bm" detect --images "$work/mt" --face A --mm-per-px 0.1 --step-mm 100 >"$work/detect.txt"
  check "detect text" grep -q "flaw(s) on face A" "$work/detect.txt"
  # bad input
  fails_with "no such image" "$bm" detect --images "$work/none" --mm-per-px 0.1 --step-mm 100
  check "detect missing dir" test $? -eq 0
  head -c 500 "$work/mt/frame_000.png" >"$work/trunc.png"
  fails_with "trunc.png" "$bm" detect --images "$work/trunc.png" --mm-per-px 0.1 --step-mm 100
  check "detect corrupt png" test $? -eq 0
  fails_with "mm-per-px" "$bm" detect --images "$work/mt" --mm-per-px 0 --step-mm 100
  check "detect bad scale" test $? -eq 0
  python3 -c "
import struct, zlib
w, h = 64, 32
raw = b''.join(b'\\x00' + bytes(w) for _ in range(h))
def chunk(t, d): return struct.pack('>I', len(d)) + t + d + struct.pack('>I', zlib.crc32(t + d))
open('$work/small.png', 'wb').write(b'\\x89PNG\\r\\n\\x1a\\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', w, h, 8, 0, 0, 0, 0)) + chunk(b'IDAT', zlib.compress(raw)) + chunk(b'IEND', b''))"
  "$bm" detect --images "$work/mt/frame_000.png" "$work/small.png" --mm-per-px 0.1 --step-mm 100 >/dev/null 2>"$work/small.err"
  check "wrong-size frame exits 2" test $? -eq 2
  check "wrong-size frame named" grep -q "small.png: wrong_size" "$work/small.err"
fi

# devices: the commissioning check of a site file's plant devices (Aravis' fake GigE camera; a
# Modbus encoder nobody answers for), and run refusing a site that is not the twin's
cat >"$work/plant.yaml" <<'YAML'
site: bench
clock: sim
devices:
  camera_a: {backend: aravis, id: Fake_1}
  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 256}
  e1: {backend: modbus, address: 127.0.0.1, port: 1, register: 0, counts_per_mm: 4.0}
YAML
"$bm" devices --site "$work/plant.yaml" --fake-camera --out "$work/devices" >"$work/devices.txt" 2>&1
check "devices exits 5 when one fails" test $? -eq 5
check "devices camera frame" grep -q "camera_a    aravis  ok  512 x 512 Mono8" "$work/devices.txt"
check "devices encoder refused" grep -q "e1          modbus  FAILED  open: device_error: cannot connect to 127.0.0.1:1" "$work/devices.txt"
check "devices 3D frame" grep -q "camera3d    aravis  ok  512 x 512 range, .*% with a return" "$work/devices.txt"
check "devices json" test "$(json "$work/devices/devices.json" "[x['ok'] for x in d['devices'] if x['probed']]")" = "[True, True, False]"
check "devices png" test -s "$work/devices/camera_a.png"
check "devices depth png" test -s "$work/devices/camera3d_depth.png"
sed -i '/e1:/d' "$work/plant.yaml"
"$bm" devices --site "$work/plant.yaml" --fake-camera >/dev/null 2>&1
check "devices exits 0 when all answer" test $? -eq 0
fails_with "run drives the twin" "$bm" run --scenario "$data/../../scenarios/nominal.yaml" --site "$work/plant.yaml" --out "$work/plant_run"
check "run refuses plant devices" test $? -eq 0
check "a refused run leaves no output folder" test ! -e "$work/plant_run"
printf 'devices:\n  e1: {backend: modbus, adress: plc}\n' >"$work/typo.yaml"
fails_with "unknown setting 'adress'" "$bm" devices --site "$work/typo.yaml"
check "devices misspelt setting" test $? -eq 0

# run --record and replay: the recorded trial played back does what it did; a changed
# setting is caught and named; what is not a session is refused
scn="$data/../../scenarios/nominal.yaml"
# (the accuracy of a 6 m billet calibrated at one placement is not what is checked here)
short=(--set billet.length_m=6 --set calibration.placements=1 --set latency.model=fixed_ms
       --set expect.mean_dev_mm_max=100 --set expect.p95_dev_mm_max=100 --set expect.fully_covered_min=0)
"$bm" run --scenario "$scn" "${short[@]}" --samples-every 0 --out "$work/rec_run" --record "$work/session" >"$work/rec.txt" 2>&1
check "run --record exits 0" test $? -eq 0
check "run --record says where" grep -q "session of trial 0 recorded: $work/session" "$work/rec.txt"
check "session json" test "$(json "$work/session/session.json" "d['format']")" = "billetmark-session-1"
"$bm" replay --session "$work/session" --out "$work/replay" >"$work/replay.txt" 2>&1
check "replay exits 0" test $? -eq 0
check "replay identical" test "$(json "$work/replay/replay.json" "d['summary']['identical']")" = "True"
check "replay flaws same" test "$(json "$work/replay/replay.json" "d['summary']['flaws_same'] == d['summary']['flaws_recorded'] > 0")" = "True"
# an expect: bound on the descriptor's matches is checked: mode projection never reaches Eq. 6
# (and every frame sampled, within a budget of 3 MB)
"$bm" run --scenario "$scn" "${short[@]}" --set mode=projection --set expect.descriptor_matched_min=0.5 \
  --samples-every 1 --samples-max-mb 3 --out "$work/dm_run" >"$work/dm.txt" 2>&1
check "a broken descriptor bound exits 3" test $? -eq 3
check "the broken descriptor bound is named" grep -q "expect broken: nominal: descriptor_matched: no flaw reached Eq. 6" "$work/dm.txt"
check "the report says the overrides" test "$(json "$work/rec_run/report.json" "d['sets'][0]")" = billet.length_m=6
check "no samples asked, none written" test "$(json "$work/rec_run/report.json" "(d['samples']['files'], d['samples']['frames_skipped'], d['samples']['note'])")" = "(0, 0, '')"
check "no samples asked, the folder empty" test -z "$(ls -A "$work/rec_run/samples")"
check "the samples stop at their budget, keep half of it for the 3D frames, and say so" python3 -c "
import json, os
d = json.load(open('$work/dm_run/report.json'))['samples']
names = [f for f in os.listdir('$work/dm_run/samples') if f.endswith('.png')]
sizes = [os.path.getsize(os.path.join('$work/dm_run/samples', f)) for f in names]
mb = sum(sizes) / 2**20
assert d['files'] == len(sizes) and abs(d['mb'] - mb) < 0.1 and d['frames_skipped'] > 0, (d, mb)
assert any(n.startswith('c3_') for n in names) and any(n.startswith('mt_') for n in names), names
# each kind stops after the frame that passes its half: one 2D file, or one 3D pair, beyond it
big2d = max(s for n, s in zip(names, sizes) if n.startswith('mt_'))
big3d = 2 * max(s for n, s in zip(names, sizes) if n.startswith('c3_'))
assert mb < 3 + (big2d + big3d) / 2**20, (d, mb)
assert \"2D frames stopped at 1.5 MB, half the samples' budget of 3 MB\" in d['note'], d"
check "the samples' budget is said on stderr" grep -q "billetmark: samples/: the 2D frames stopped at 1.5 MB" "$work/dm.txt"
# a sample that cannot be written (here its intensity file's name is taken by a folder): none of
# that frame's files stays, no sample after it is written, and the report names the file
mkdir -p "$work/bad_samples/samples/c3_flaw1_0_intensity.png"
"$bm" run --scenario "$scn" "${short[@]}" --set expect.descriptor_matched_min=0 --samples-every 50 \
  --out "$work/bad_samples" >/dev/null 2>"$work/bad_samples.txt"
check "a sample that cannot be written does not stop the run" test $? -eq 0
check "a sample that cannot be written leaves nothing of its frame, and is named" python3 -c "
import json, os
d = json.load(open('$work/bad_samples/report.json'))['samples']
names = os.listdir('$work/bad_samples/samples')
assert not any(n.startswith('c3_flaw1_0_z16') for n in names), names
assert not any(n.startswith('c3_') and os.path.isfile(os.path.join('$work/bad_samples/samples', n)) for n in names), names
assert 'c3_flaw1_0_intensity.png could not be written' in d['note'] and d['frames_skipped'] > 0, d
assert os.path.isdir('$work/bad_samples/samples/c3_flaw1_0_intensity.png'), 'the folder in the way is not removed'
assert any(n.startswith('mt_') for n in names) and d['files'] == sum(n.endswith('.png') and os.path.isfile(os.path.join('$work/bad_samples/samples', n)) for n in names), d"
check "a sample that cannot be written is said on stderr" grep -q "c3_flaw1_0_intensity.png could not be written" "$work/bad_samples.txt"
# flaws.at_ends: a billet's first flaw starts at the head margin, its second ends at the tail's
# (the head flaw has no 2D descriptor, its patch reaching past the head; the tail flaw's misses
# Eq. 3's threshold on this seed, 0.53 against 0.5)
"$bm" run --scenario "$scn" "${short[@]}" --set flaws.per_billet=2 --set flaws.at_ends=true --set expect.descriptor_matched_min=0 \
  --set flaws.head_margin_mm=5 --set flaws.tail_margin_mm=5 --samples-every 0 --out "$work/ends_run" >/dev/null 2>&1
check "flaws.at_ends runs" test $? -eq 0
check "flaws.at_ends puts them at the ends" python3 -c "
import json
t = sorted((f['truth'] for f in json.load(open('$work/ends_run/report.json'))['flaws']), key=lambda t: t['start_mm'])
assert len(t) == 2 and abs(t[0]['start_mm'] - 5) < 1e-3 and abs(t[1]['start_mm'] + t[1]['length_mm'] - 5995) < 1e-3, t"
fails_with "samples-max-mb" "$bm" run --scenario "$scn" --samples-max-mb -1 --out "$work/neg"
check "a negative samples budget is refused" test $? -eq 0
fails_with "the replay differs from the recording" "$bm" replay --session "$work/session" --set marking.overdraw_mm=9
check "changed setting diverges" test $? -eq 0
check "divergence named" grep -q "divergence: manipulator: call" "$work/out.txt"
fails_with "already holds a session" "$bm" run --scenario "$scn" "${short[@]}" --out "$work/rec_run2" --record "$work/session"
check "record refuses a used folder" test $? -eq 0
cp -r "$work/session" "$work/session_moved"
python3 -c "import json; p='$work/session_moved/session.json'; d=json.load(open(p)); d['scenario_file']='/nowhere/nominal.yaml'; json.dump(d, open(p, 'w'))"
fails_with "is not there any more (name it with --scenario)" "$bm" replay --session "$work/session_moved"
check "replay names a scenario that moved" test $? -eq 0
"$bm" replay --session "$work/session_moved" --scenario "$scn" >/dev/null 2>&1
check "replay --scenario for a moved session" test $? -eq 0
fails_with "not a recorded session\|cannot read .*session.json" "$bm" replay --session "$work/devices"
check "replay refuses a folder that is not a session" test $? -eq 0

# calibrate on what the twin's calibration measured (run writes it as the pairs files a
# commissioning engineer would fill in): the same 3D calibration, and the static 2D one
"$bm" calibrate --pairs "$work/rec_run/calibration_pairs.csv" --drop-outliers \
  --mt-pairs "$work/rec_run/calibration_mt_pairs.csv" --out "$work/calib_twin.yaml" --json >"$work/cal_twin.json"
check "calibrate --mt-pairs exits 0" test $? -eq 0
check "the twin's pairs give the twin's calibration" python3 -c "
import json
c = json.load(open('$work/cal_twin.json')); r = json.load(open('$work/rec_run/report.json'))['calibration']
assert max(abs(a - b) for ra, rb in zip(c['R'], r['R']) for a, b in zip(ra, rb)) < 1e-6, (c['R'], r['R'])
assert max(abs(a - b) for a, b in zip(c['t_mm'], r['t_mm'])) < 2e-3, (c['t_mm'], r['t_mm'])
for f in 'AB':
    s = c['static_2d'][f]
    assert abs(s['rms_mm'] - r['static_2d_rms_mm'][f]) < 1e-3, (s, r['static_2d_rms_mm'])
    assert abs(s['scale'] - 1) < 0.02 and s['rms_mm'] < 0.5 and len(s['pairs']) >= 2, s
"
check "the file holds the static calibration" grep -q "^static_2d:" "$work/calib_twin.yaml"
sed 's/^\([0-9]*\),A,/\1,C,/' "$work/rec_run/calibration_mt_pairs.csv" >"$work/mt_bad_face.csv"
fails_with "face: 'C' is not A or B" "$bm" calibrate --pairs "$work/rec_run/calibration_pairs.csv" --mt-pairs "$work/mt_bad_face.csv"
check "static pairs: a bad face named" test $? -eq 0
grep -v ',B,' "$work/rec_run/calibration_mt_pairs.csv" >"$work/mt_only_a.csv"
fails_with "face B: 0 pair(s): at least 2 are needed" "$bm" calibrate --pairs "$work/rec_run/calibration_pairs.csv" --mt-pairs "$work/mt_only_a.csv"
check "static pairs: a face without pairs refused" test $? -eq 0
python3 -c "
import sys
out = []
for l in open('$work/rec_run/calibration_mt_pairs.csv'):
    c = l.rstrip().split(',')
    if len(c) == 6 and c[0].isdigit(): c[2] = str(float(c[2]) * 2)  # x_2d in half-millimetre pixels
    out.append(','.join(c))
open('$work/mt_px.csv', 'w').write(chr(10).join(out) + chr(10))
"
fails_with "a rigid face gives 1" "$bm" calibrate --pairs "$work/rec_run/calibration_pairs.csv" --mt-pairs "$work/mt_px.csv" --out "$work/never.yaml"
check "static pairs in the wrong unit refused" test $? -eq 0
check "nothing written on a refused static fit" test ! -e "$work/never.yaml"

# marks: the static calibration's chalk marks in a 2D camera's frames, x_2d as the controller maps
# columns (frames as the scenario's camera gives them: 1936 x 1216)
python3 -c "
import math
w, h = 1936, 1216
def frame(path, marks):
    px = bytearray(w * h)
    for r in range(h):
        px[r * w:(r + 1) * w] = bytes(60 + (c % 29) for c in range(w))
    for (u, v) in marks:
        for r in range(int(v) - 12, int(v) + 13):
            for c in range(int(u) - 12, int(u) + 13):
                if math.hypot(c - u, r - v) <= 7: px[r * w + c] = 200
    open(path, 'wb').write(b'P5 %d %d 255\\n' % (w, h) + bytes(px))
frame('$work/mt_before.pgm', [])
frame('$work/mt_after.pgm', [(700.0, 400.0), (1300.0, 800.0)])
frame('$work/mt_small.pgm', [])
"
"$bm" marks --scenario "$scn" --face A --before "$work/mt_before.pgm" --after "$work/mt_after.pgm" --json >"$work/marks.json"
check "marks exits 0" test $? -eq 0
check "marks: both, x_2d through the camera's columns" python3 -c "
import json
d = json.load(open('$work/marks.json')); m = d['marks']
assert len(m) == 2, d
for mk, u in zip(m, (700.0, 1300.0)) if not d['flip_columns'] else zip(m, (1300.0, 700.0)):
    assert abs(mk['u_px'] - u) < 0.1, mk  # the background's ramp weighs the centroid a little
    x = (d['x_origin_px'] - u if d['flip_columns'] else u - d['x_origin_px']) * d['mm_per_px']
    assert abs(mk['x2d_mm'] - x) < 0.01, (mk, x)
"
fails_with "no mark found" "$bm" marks --scenario "$scn" --before "$work/mt_before.pgm" --after "$work/mt_small.pgm"
check "marks: none found is an error" test $? -eq 0
printf 'P5 10 10 255\n' >"$work/tiny.pgm" && head -c 100 /dev/zero >>"$work/tiny.pgm"
fails_with "10x10, but the scenario's camera of face B is 1936x1216" "$bm" marks --scenario "$scn" --face B --before "$work/tiny.pgm" --after "$work/tiny.pgm"
check "marks: a frame of another size refused" test $? -eq 0

# fig9: two short trials with and without the relocalization, on a 6 mm chalk: a row per trial,
# both panels drawn, the summary's keys, and each trial's coverage bound at the chalk's half
# less its own flaw's half width
"$bm" fig9 "${short[@]}" --set marking.chalk_width_mm=6 --trials 2 --out "$work/fig9" >"$work/fig9.txt" 2>&1
check "fig9 exits 0" test $? -eq 0
check "fig9.csv: a row per trial" test "$(($(wc -l <"$work/fig9/fig9.csv") - 1))" -eq 2
check "fig9 png and svg" test -s "$work/fig9/fig9.png" -a -s "$work/fig9/fig9.svg"
check "fig9 summary" test "$(json "$work/fig9/summary.json" "d['summary']['with_reloc']['trials'] + d['summary']['without_reloc']['trials']")" = 4
check "fig9 summary says the overrides" test "$(json "$work/fig9/summary.json" "d['sets'][-1]")" = marking.chalk_width_mm=6
check "fig9 says the chalk it was run with" grep -q "3 mm - flaw width/2 (6 mm chalk)" "$work/fig9/fig9_png.gp"
check "fig9 bound from each flaw's width" grep -q "(max0(3 - \$4 / 2))" "$work/fig9/fig9_png.gp"
check "fig9.csv has the flaw's width" test "$(head -1 "$work/fig9/fig9.csv" | cut -d, -f4)" = width_mm
fails_with "trials" "$bm" fig9 --trials 0 --out "$work/fig9_none"
check "fig9 refuses 0 trials" test $? -eq 0
fails_with "trials" "$bm" run --scenario "$scn" --trials -1 --out "$work/neg_trials"
check "run refuses a negative trial count" test $? -eq 0
fails_with "trials" "$bm" sweep --scenario "$scn" --param seed --values 1 --trials -1 --out "$work/neg_trials"
check "sweep refuses a negative trial count" test $? -eq 0
fails_with "billetmark: error: --param perturbations.roller_height_sigmaa_mm: unknown key" "$bm" sweep --scenario "$scn" \
  --param perturbations.roller_height_sigmaa_mm --values 0 --out "$work/bad_param"
check "sweep names --param for its unknown key" test $? -eq 0
fails_with "billetmark: error: --param perturbations.roller_height_sigma_mm, --values x: expected a number" "$bm" sweep \
  --scenario "$scn" --param perturbations.roller_height_sigma_mm --values 0,x --out "$work/bad_value"
check "sweep names --values for its bad value" test $? -eq 0
fails_with "billetmark: error: --set perturbations.roller_height_sigmaa_mm: unknown key" "$bm" run --scenario "$scn" \
  --set perturbations.roller_height_sigmaa_mm=1 --out "$work/bad_set"
check "an unknown --set key is named by --set, with no file line" test $? -eq 0
fails_with "billetmark: error: --at-m 1000: the roller table ends at y = " "$bm" sim --scenario "$scn" --at-m 1000 \
  --out "$work/sim_far"
check "sim refuses a travel past the roller table's end" test $? -eq 0
check "a refused sim leaves no output folder" test ! -e "$work/sim_far"

# line: the controller on plant devices; what it cannot run on is refused by name before it starts
cat >"$work/line_site.yaml" <<'YAML'
site: bench
clock: steady
devices:
  camera_a: {backend: aravis, id: Fake_1}
  camera_b: {backend: aravis, id: Fake_1}
  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 256}
  e1: {backend: modbus, address: 127.0.0.1, port: 1, register: 0, counts_per_mm: 4.0}
  e2: {backend: modbus, address: 127.0.0.1, port: 1, register: 2, counts_per_mm: 4.0}
  io: {backend: modbus, address: 127.0.0.1, port: 1}
  manipulator: {backend: modbus, address: 127.0.0.1, port: 1}
YAML
line=("$bm" line --scenario "$scn" --calibration "$work/calib.yaml" --out "$work/line" --duration-s 1 --fake-camera)
fails_with "could not be opened: device_error: cannot connect to 127.0.0.1:1" "${line[@]}" --site "$work/line_site.yaml"
check "line names the device that did not open" test $? -eq 0
fails_with "mode none needs the static 2D camera calibration" "${line[@]}" --site "$work/line_site.yaml" --mode none
check "line refuses mode none" test $? -eq 0
fails_with "could not be opened" "$bm" line --scenario "$scn" --calibration "$work/calib_twin.yaml" --out "$work/line" \
  --duration-s 1 --fake-camera --site "$work/line_site.yaml" --mode none
check "line takes mode none with the static 2D calibration" test $? -eq 0
sed 's/^clock: steady/clock: sim/' "$work/line_site.yaml" >"$work/line_sim_clock.yaml"
fails_with "the plant runs on wall time" "${line[@]}" --site "$work/line_sim_clock.yaml"
check "line refuses the twin's clock" test $? -eq 0
sed '/camera3d:/d' "$work/line_site.yaml" >"$work/line_sim_device.yaml"
fails_with "camera3d.*the sim backend needs the twin" "${line[@]}" --site "$work/line_sim_device.yaml"
check "line refuses a sim device" test $? -eq 0

echo "$passes passed, $failures failed"
[ "$failures" -eq 0 ]
