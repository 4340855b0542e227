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
echo "[test] environment"
# the ROS tests skip only when ROS or the interface package is missing: make that loud here
python -c "import rclpy, shimmy_msgs.msg, shimmy_msgs.srv; print('rclpy and shimmy_msgs import')"
echo "[test] pytest"
# numba compiles into its cache on first use; keep it inside the checkout
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$PWD/build/numba_cache}"
python -m pytest -q -rs -p no:cacheprovider "$@"
