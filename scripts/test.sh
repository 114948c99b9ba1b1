#!/usr/bin/env bash
# Installs the dependencies, builds and runs every test on a fresh Debian 12 machine:
# the release build (all suites, through ctest), then the address and undefined-behaviour
# sanitizer build on the unit, failure and command-line suites.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh
jobs=$(nproc)

# ctest starts the costliest tests first when it knows their cost, so that a long one does not
# start last and run alone. A fresh build has no history: seed it with the measured times in
# tests/ctest-cost/ (regenerate from a build's Testing/Temporary/CTestCostData.txt, keeping the
# lines of tests over a second). ctest rewrites the file with this run's times.
seed_costs() {
  local dir="build/$1/Testing/Temporary"
  if [ ! -s "$dir/CTestCostData.txt" ]; then
    mkdir -p "$dir" && cp "tests/ctest-cost/$1.txt" "$dir/CTestCostData.txt"
  fi
}

echo "== release build and tests"
cmake --preset ci >/dev/null
cmake --build --preset ci -j "$jobs"
seed_costs ci
ctest --preset ci -j "$jobs"

echo "== sanitizer build (address, undefined) and tests"
cmake --preset debug >/dev/null
cmake --build --preset debug -j "$jobs"
seed_costs debug
# The debug test preset leaves out the scenario suite, the accuracy cases and two cases that
# repeat whole trials (determinism, the deviation audit): the release run's job, under the
# sanitizers they take minutes and run no code the other cases do not. It runs each test
# executable in one process (the longest in two shards).
ctest --preset debug -j "$jobs"
