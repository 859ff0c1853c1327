#!/usr/bin/env bash
# The paper's case end to end: install, derive, generate C, build, simulate (C backend),
# verify the bounds (the paper's case and its time-scaled variant), plots; with the ARM
# toolchain and QEMU, the Cortex-M4F library, the target check and the resource report.
# Everything lands in out/; the last line names every output written.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q -e .
export MPLBACKEND=Agg
mkdir -p out
wrote=()
petal check sarkar-kar-3x3
petal derive sarkar-kar-3x3 --latex > out/sarkar-kar-3x3-P-R.tex
wrote+=(out/sarkar-kar-3x3-P-R.tex)
petal generate sarkar-kar-3x3 -o out/c/double > /dev/null
petal generate sarkar-kar-3x3 -o out/c/float --precision float > /dev/null
wrote+=(out/c/double/ out/c/float/)
petal build sarkar-kar-3x3 -o out/build > /dev/null
wrote+=(out/build/)
petal simulate sarkar-kar-3x3 --backend c --quiet --json out/simulate.json > /dev/null
wrote+=(out/simulate.json)
petal verify sarkar-kar-3x3 --json out/report.json --junit out/report.xml --plot out/plots
# the time-scaled variant separates the decay rates, and fails `collision` (robots 2 and 4
# pass 3.4 mm apart): its exit code 1 is the finding, not an error of this script
petal verify sarkar-kar-3x3-scaled --quiet --json out/report-scaled.json --plot out/plots || [ $? -eq 1 ]
wrote+=(out/report.json out/report.xml out/report-scaled.json "out/plots/ (8 PNG)")
if command -v arm-none-eabi-gcc >/dev/null && command -v qemu-system-arm >/dev/null; then
  petal build sarkar-kar-3x3 --target cortex-m4 -o out/cortex-m4 > /dev/null
  petal target-check sarkar-kar-3x3 --quiet --json out/target-check.json
  petal resources sarkar-kar-3x3 --quiet --json out/resources.json
  wrote+=(out/cortex-m4/ out/target-check.json out/resources.json)
else
  echo "(no ARM toolchain/QEMU: skipping the Cortex-M4F library and checks; see README)"
fi
echo "done, wrote: ${wrote[*]}"
