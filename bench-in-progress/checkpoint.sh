#!/bin/bash
# commit every finished cell of bench-in-progress (result.json present), their scores, and the bench log
set -e
cd "$(git rev-parse --show-toplevel)"
# the commit message says what code made these files: refuse if src/, baselines/ or tasks/ moved
if ! git diff --quiet ddb6f85 -- src baselines tasks; then
  echo "checkpoint.sh: src/, baselines/ or tasks/ differ from ddb6f85 (the bench's code); nothing committed" >&2
  exit 1
fi
for r in bench-in-progress/runs/*/*/seed*/result.json; do
  d=$(dirname "$r"); git add "$d"
done
git add bench-in-progress/bench.log
n=$(ls bench-in-progress/runs/*/*/seed*/result.json | wc -l)
s=$(ls bench-in-progress/runs/*/*/seed*/score.json 2>/dev/null | wc -l)
v=$(ls bench-in-progress/runs/*/*/seed*/validation.json 2>/dev/null | wc -l)
git commit -qm "bench-in-progress: $n of 46 cells run, $s pooled scores, $v validations (issue #25's bench with src/, baselines/, tasks/ as at ddb6f85, resumed by the next session with the same command; not a table)"
git log --oneline -1
