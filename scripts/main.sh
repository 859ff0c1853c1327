#!/usr/bin/env bash
# The paper's case end to end: install, derive, generate C, build, simulate (C backend),
# verify the bounds, plots. Everything lands in out/.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q -e .
export MPLBACKEND=Agg
mkdir -p out
petal check sarkar-kar-3x3
petal derive sarkar-kar-3x3 --latex > out/sarkar-kar-3x3-P-R.tex
petal generate sarkar-kar-3x3 -o out/c/double
petal generate sarkar-kar-3x3 -o out/c/float --precision float
petal build sarkar-kar-3x3 -o out/build
petal simulate sarkar-kar-3x3 --backend c --quiet --json out/simulate.json > /dev/null
petal verify sarkar-kar-3x3 --json out/report.json --junit out/report.xml --plot out/plots
petal verify sarkar-kar-3x3-scaled --quiet --json out/report-scaled.json --plot out/plots \
  | head -12
echo "done: see out/ (report.json, report.xml, plots/*.png, c/, build/)"
