#!/usr/bin/env bash
# Screenshots of a view page (msr-harness view SCENARIO -o PAGE) in headless Chromium, one per
# configuration and camera:
#
#   scripts/screenshot_view.sh PAGE OUT_DIR [CONFIGURATION[/CAMERA] ...]
#
# CONFIGURATION is a slider step of the page (stage-2-end, stage-3-start, stage-1-closest, ...) and
# CAMERA one of oblique, top, side (reports/scene.py CAMERAS); default: every stage's end, oblique.
# Writes OUT_DIR/<configuration>-<camera>.png (1400 x 1000 px) and prints the browser's console
# messages (the software renderer's performance notes left out).  Exit code 1 if there are any.
# WebGL runs in software (SwiftShader); no network access is used (the page embeds plotly.js).
set -euo pipefail

page=${1:?usage: scripts/screenshot_view.sh PAGE OUT_DIR [CONFIGURATION[/CAMERA] ...]}
out=${2:?usage: scripts/screenshot_view.sh PAGE OUT_DIR [CONFIGURATION[/CAMERA] ...]}
shift 2
chromium=${CHROMIUM:-/usr/bin/chromium}
[ -f "$page" ] || { echo "error: $page: missing (run 'msr-harness view SCENARIO -o $page' first)" >&2; exit 2; }
[ -x "$chromium" ] || { echo "error: $chromium: not found (apt-get install -y chromium)" >&2; exit 2; }
views=("$@")
if [ ${#views[@]} -eq 0 ]; then
  views=($(grep -o '"stage-[0-9]*-end"' "$page" | tr -d '"' | sort -u))
fi
mkdir -p "$out"
url="file://$(cd "$(dirname "$page")" && pwd)/$(basename "$page")"
status=0
for view in "${views[@]}"; do
  name=${view%%/*}
  camera=oblique
  [ "$view" != "$name" ] && camera=${view#*/}
  profile=$(mktemp -d)
  log=$(mktemp)
  "$chromium" --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader \
    --disable-quic --no-first-run --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --enable-logging=stderr --v=0 --virtual-time-budget=20000 \
    --window-size=1400,1000 --screenshot="$out/$name-$camera.png" "$url#$name/$camera" > /dev/null 2> "$log"
  console=$(grep -E 'CONSOLE|Uncaught' "$log" | grep -v -E 'GL Driver Message|willReadFrequently' || true)
  echo "$out/$name-$camera.png"
  if [ -n "$console" ]; then echo "$console"; status=1; fi
  rm -rf "$profile" "$log"
done
exit $status
