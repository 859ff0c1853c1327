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
if command -v arm-none-eabi-gcc >/dev/null && command -v qemu-system-arm >/dev/null; then
  petal build sarkar-kar-3x3 --target cortex-m4 -o out/firmware
  petal target-check sarkar-kar-3x3 --quiet --json out/target-check.json
  petal resources sarkar-kar-3x3 --quiet --json out/resources.json
else
  echo "(no ARM toolchain/QEMU: skipping the Cortex-M4F firmware; see README)"
fi
echo "done: see out/ (report.json, report.xml, plots/*.png, c/, build/)"
