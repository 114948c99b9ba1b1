#!/usr/bin/env bash
# `billetmark sweep` on one machine and spread over two shards then merged give the same
# tables; bad shards, bad keys and incomplete merges are refused with one clear line.
# Usage: sweep_shards.sh SCENARIO_DIR WORK_DIR   (BILLETMARK = the executable)
set -u
scen=$1
work=$2
bm=${BILLETMARK:?set BILLETMARK to the billetmark executable}
rm -rf "$work" && mkdir -p "$work"
failures=0
check() {  # check NAME CONDITION...
  local name=$1
  shift
  if "$@"; then echo "ok: $name"; else echo "FAIL: $name"; failures=$((failures + 1)); fi
}
fails_with() {  # fails_with PATTERN CMD...: non-zero exit and a stderr line matching
  local pattern=$1
  shift
  "$@" >"$work/out.txt" 2>"$work/err.txt"
  local rc=$?
  [ "$rc" -ne 0 ] || { echo "  expected failure, got exit 0: $*"; return 1; }
  grep -q -- "$pattern" "$work/err.txt" || { echo "  stderr lacks '$pattern':"; cat "$work/err.txt"; return 1; }
}

# A short line (6 m billets, one flaw) so that the eight trials stay cheap.
args=(--scenario "$scen/nominal.yaml" --set billet.length_m=6 --set flaws.per_billet=1
      --param perturbations.roller_height_sigma_mm --values 0,1.0 --modes none,fused --trials 1)

"$bm" sweep "${args[@]}" --jobs 2 --out "$work/one" >"$work/one.log" 2>&1
check "sweep on one machine" test $? -eq 0
"$bm" sweep "${args[@]}" --jobs 1 --shard 1/2 --out "$work/s1" >"$work/s1.log" 2>&1
check "shard 1/2" test $? -eq 0
check "a shard writes no tables" test ! -e "$work/s1/sweep.csv"
fails_with "shard(s) 2 of 2 missing" "$bm" merge --out "$work/m" "$work/s1"
check "merge refuses a missing shard" test $? -eq 0
"$bm" sweep "${args[@]}" --jobs 1 --shard 2/2 --out "$work/s2" >"$work/s2.log" 2>&1
check "shard 2/2" test $? -eq 0
"$bm" merge --out "$work/m" "$work/s2" "$work/s1" >"$work/m.log" 2>&1
check "merge" test $? -eq 0
for f in sweep.csv sweep.json sweep_none.dat sweep_fused.dat; do
  check "merged $f is the one machine's" cmp "$work/one/$f" "$work/m/$f"
done
check "units identical but for wall time" \
  cmp <(cut -d, -f1-18,20- "$work/one/units.csv") <(cut -d, -f1-18,20- "$work/m/units.csv")
check "one row per value and mode" test "$(tail -n +2 "$work/one/sweep.csv" | wc -l)" -eq 4
check "sweep.json says the overrides" test "$(python3 -c "import json; print(json.load(open('$work/one/sweep.json'))['sets'])")" = "['billet.length_m=6', 'flaws.per_billet=1']"
check "every flaw counted" test "$(awk -F, 'NR > 1 { n += $6 } END { print n }' "$work/one/sweep.csv")" -eq 4
check "plots drawn" test -s "$work/one/sweep.png" -a -s "$work/one/sweep.svg"
# fused is no worse than none on the same seeds at both values (mean |d|, column 13)
check "fused beats none" python3 - "$work/one/sweep.csv" <<'EOF'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
by = {(r['value'], r['mode']): float(r['mean_dev_mm']) for r in rows if r['mean_dev_mm']}
ok = all(by[(v, 'fused')] <= by[(v, 'none')] + 1e-9 for v in ('0', '1.0'))
print(by)
sys.exit(0 if ok else 1)
EOF

# Refusals, before anything runs
fails_with "expected i/N" "$bm" sweep "${args[@]}" --shard 3/2 --out "$work/bad"
check "shard beyond N refused" test $? -eq 0
fails_with "expected i/N" "$bm" sweep "${args[@]}" --shard two --out "$work/bad"
check "malformed shard refused" test $? -eq 0
fails_with "perturbations.no_such_key" "$bm" sweep --scenario "$scen/nominal.yaml" \
  --param perturbations.no_such_key --values 1,2 --out "$work/bad"
check "unknown key refused" test $? -eq 0
fails_with "unknown mode 'fast'" "$bm" sweep "${args[@]:0:10}" --modes none,fast --out "$work/bad"
check "unknown mode refused" test $? -eq 0
fails_with "given twice" "$bm" sweep --scenario "$scen/nominal.yaml" \
  --param perturbations.roller_height_sigma_mm --values 1,1 --out "$work/bad"
check "repeated value refused" test $? -eq 0
"$bm" sweep "${args[@]:0:8}" --values 0,2.0 --modes none,fused --trials 1 --shard 2/2 --jobs 1 \
  --out "$work/other" >/dev/null 2>&1
fails_with "belongs to another sweep" "$bm" merge --out "$work/m2" "$work/s1" "$work/other"
check "merge refuses shards of another sweep" test $? -eq 0
fails_with "given twice" "$bm" merge --out "$work/m3" "$work/s1" "$work/s1" "$work/s2"
check "merge refuses a repeated shard" test $? -eq 0

if [ "$failures" -ne 0 ]; then
  echo "$failures check(s) failed"
  exit 1
fi
echo "all sweep checks passed"
