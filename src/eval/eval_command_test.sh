#!/usr/bin/env bash
# Smoke test of `dgmap eval` (ctest: eval_command_test DGMAP): a synthetic square drive whose
# trajectory is off by a known 0.1 m on one relation, in TUM and CARMEN form; then a broken file.
set -euo pipefail
dgmap=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"

cat >est.tum <<'TUM'
# stamp x y z qx qy qz qw
10.0 0 0 0 0 0 0 1
11.0 1 0 0 0 0 0 1
12.0 2 0 0 0 0 0 1
13.0 3.1 0 0 0 0 0 1
TUM
cat >est.clf <<'CLF'
FLASER 2 1.0 1.0 0 0 0 0 0 0 10.0 test 10.0
FLASER 2 1.0 1.0 1 0 0 0 0 0 11.0 test 11.0
FLASER 2 1.0 1.0 2 0 0 0 0 0 12.0 test 12.0
FLASER 2 1.0 1.0 3.1 0 0 0 0 0 13.0 test 13.0
CLF
cat >truth.relations <<'REL'
# t1 t2 x y z roll pitch yaw
10.0 11.0 1 0 0 0 0 0
11.0 12.0 1 0 0 0 0 0
12.0 13.0 1 0 0 0 0 0
12.0 30.0 1 0 0 0 0 0
REL

expect() {  # expect TEXT FILE
  grep -qF -- "$1" "$2" || { echo "missing '$1' in $2:"; cat "$2"; exit 1; }
}

for trajectory in est.tum est.clf; do
  "$dgmap" eval "$trajectory" truth.relations --json --per-relation per.txt --plot plot.svg \
    --overview overview.svg >out.json 2>warnings.txt
  expect '"relations": 4' out.json
  expect '"used": 3' out.json
  expect '"unmatched": 1' out.json
  expect '1 of 4 relations unmatched' warnings.txt
  python3 - out.json <<'PYTHON'
import json, math, sys
report = json.load(open(sys.argv[1]))
assert set(report) == {"relations", "used", "unmatched", "trans_abs", "trans_sq", "rot_abs_deg",
                       "rot_sq_deg2"}, report
assert math.isclose(report["trans_abs"]["mean"], 0.1 / 3, abs_tol=1e-9), report
assert math.isclose(report["trans_abs"]["max"], 0.1, abs_tol=1e-9), report
assert report["rot_abs_deg"]["max"] == 0.0, report
PYTHON
  expect '12.000000 30.000000 nan nan nan nan nan' per.txt
  [[ $(grep -c '<circle class="relation"' plot.svg) -eq 3 ]] || { echo "plot: not 3 marks"; exit 1; }
  expect 'class="worst-relation"' overview.svg
done

"$dgmap" eval est.tum truth.relations >table.txt 2>/dev/null
expect 'relations 4   used 3   unmatched 1' table.txt
expect 'trans abs [m]' table.txt

printf '10.0 11.0 1 0 0 0 0\n' >broken.relations
if "$dgmap" eval est.tum broken.relations >/dev/null 2>error.txt; then
  echo "a broken relations file must fail"; exit 1
fi
expect 'broken.relations:1: relation has 7 fields' error.txt
echo "eval_command_test: ok"
