#!/usr/bin/env bash
# Installs the dependencies, builds and runs every test on a fresh Debian 12 machine:
# the release build (all suites, through ctest), then the address and undefined-behaviour
# sanitizer build on the unit, failure and command-line suites.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh
jobs=$(nproc)

echo "== release build and tests"
cmake --preset ci >/dev/null
cmake --build --preset ci -j "$jobs"
ctest --preset ci -j "$jobs"

echo "== sanitizer build (address, undefined) and tests"
cmake --preset debug >/dev/null
cmake --build --preset debug -j "$jobs"
# The accuracy sweeps and the scenario suite (whole trials of the twin) are the release run's
# job: unoptimised they take many minutes and add no checks.
ctest --preset debug -j "$jobs" -E 'Accuracy|AgreesWithPaper|^scenario_'
