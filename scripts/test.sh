#!/usr/bin/env bash
# Lint, type-check and run the whole test suite (after scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck disable=SC1091
source scripts/env.sh
echo "[test] ruff"
ruff check shimmy_ros tests benchmarks launch setup.py
echo "[test] mypy"
mypy shimmy_ros
echo "[test] pytest"
# numba compiles into its cache on first use; keep it inside the checkout
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$PWD/build/numba_cache}"
python -m pytest -q -p no:cacheprovider "$@"
