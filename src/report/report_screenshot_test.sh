#!/usr/bin/env bash
# ctest report_screenshot_test DGMAP CHECKER: `dgmap report` on a short simulated arena run, opened
# in headless Chromium; the screenshot must show the page with its map and trajectories
# (report_screenshot_check). Skipped (exit 77) when Chromium is not installed: scripts/install-deps
# installs it.
set -euo pipefail
dgmap=$1
check=$2
browser=$(command -v chromium || command -v chromium-browser || true)
if [[ -z "$browser" ]]; then
  echo "SKIP: no chromium (scripts/install-deps installs it)"
  exit 77
fi

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$dgmap" simulate --world arena --out "$work/sim" --seed 3 --duration 60 >/dev/null
"$dgmap" run "$work/sim/log.clf" --out "$work/sim/run" --relations "$work/sim/relations" --quiet
"$dgmap" report "$work/sim/run" --out "$work/report/report.html"
[[ -s "$work/report/report.html" ]] || { echo "FAIL: no report.html"; exit 1; }

# A fresh profile and no network or background services: the page is local and the profile must
# not outlive the test. The report is the only thing the browser loads.
timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$work/profile" --screenshot="$work/shot.png" --window-size=1200,1600 \
  "file://$work/report/report.html" >"$work/browser.log" 2>&1 || {
  echo "FAIL: chromium failed:"
  cat "$work/browser.log"
  exit 1
}
[[ -s "$work/shot.png" ]] || { echo "FAIL: no screenshot"; cat "$work/browser.log"; exit 1; }
# Keep the last screenshot for people to look at.
cp "$work/shot.png" "${REPORT_SCREENSHOT:-$(pwd)/report_screenshot.png}"
"$check" "$work/shot.png"
