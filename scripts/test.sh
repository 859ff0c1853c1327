#!/usr/bin/env bash
# Install Petal with its test extras and run the linters and the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q -e ".[test]"
ruff check .
python3 -m pytest -q "$@"
