#!/usr/bin/env bash
# Installs missing dependencies, builds and runs the test suite.
#   scripts/run-tests.sh             Release build, all tests
#   scripts/run-tests.sh --sanitize  core libraries with AddressSanitizer + UBSan, their tests
set -euo pipefail
cd "$(dirname "$0")/.."
preset=release
[[ "${1:-}" == "--sanitize" ]] && preset=asan
scripts/install-deps.sh
cmake --preset "$preset"
cmake --build --preset "$preset"
ctest --preset "$preset"
