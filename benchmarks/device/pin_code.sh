#!/usr/bin/env bash
# Here, before a device call: put the code of COMMIT into .snap/COMMIT (git-ignored) so that a run started at that commit resumes with the same code
# after main has moved on (a checkpoint made by other amppi code is refused).
#   bash benchmarks/device/pin_code.sh COMMIT     then carry .snap/COMMIT and run with CODE=COMMIT
set -eu
commit=$(git rev-parse --short=12 "$1")
mkdir -p ".snap/$commit"
git archive "$commit" amppi experiments benchmarks pyproject.toml | tar -x -C ".snap/$commit"
echo ".snap/$commit"
