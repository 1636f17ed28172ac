#!/usr/bin/env bash
# Render a run's report (DIR/index.html) in headless Chromium, the manual check behind
# tests/test_report.py::test_report_renders_in_headless_chromium.
#
#   scripts/screenshot_report.sh DIR [HEIGHT]
#
# Writes DIR/report.png (1400 x HEIGHT px, default 9000: the whole page of a run with a few
# engines), DIR/report.dom.html (the DOM after the page's scripts ran) and prints:
#   * the number of Plotly figures that rendered (each plot div holds an svg.main-svg),
#   * every browser console message (errors appear as INFO:CONSOLE ... "Uncaught ..."), except the
#     software renderer's performance notes ("GL Driver Message", "willReadFrequently").
# WebGL (the mission animation's 3D scene) runs in software: SwiftShader.
# Exit code 1 if a figure did not render or the console printed anything.
# Needs the Debian package `chromium` (apt-get install -y chromium); no network access is used:
# plotly.js is embedded in the page.  Look at the PNG with any image viewer.  For a view page
# (msr-harness view) use scripts/screenshot_view.sh.
set -euo pipefail

dir=${1:?usage: scripts/screenshot_report.sh DIR [HEIGHT]}
height=${2:-9000}
page="$dir/index.html"
chromium=${CHROMIUM:-/usr/bin/chromium}
[ -f "$page" ] || { echo "error: $page: missing (run 'msr-harness report $dir' first)" >&2; exit 2; }
[ -x "$chromium" ] || { echo "error: $chromium: not found (apt-get install -y chromium)" >&2; exit 2; }

profile=$(mktemp -d)
log=$(mktemp)
trap 'rm -rf "$profile" "$log"' EXIT
url="file://$(cd "$(dirname "$page")" && pwd)/$(basename "$page")"

"$chromium" --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader \
  --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --enable-logging=stderr --v=0 --virtual-time-budget=30000 \
  --window-size=1400,"$height" --screenshot="$dir/report.png" --dump-dom "$url" \
  > "$dir/report.dom.html" 2> "$log"

figures=$(grep -o 'class="plotly-graph-div' "$dir/report.dom.html" | wc -l)
rendered=$(python3 - "$dir/report.dom.html" <<'EOF'
import re, sys
html = open(sys.argv[1], encoding="utf-8").read()
starts = [m.start() for m in re.finditer(r'<div id="(?:plot-|anim-plot)', html)] + [len(html)]
print(sum('class="main-svg"' in html[a:b] for a, b in zip(starts, starts[1:])))
EOF
)
console=$(grep -E 'CONSOLE|Uncaught' "$log" | grep -v -E 'GL Driver Message|willReadFrequently' || true)

echo "screenshot: $dir/report.png (1400 x $height)"
echo "DOM:        $dir/report.dom.html"
echo "figures rendered: $rendered of $figures"
if [ -n "$console" ]; then
  echo "browser console:"
  echo "$console"
fi
[ "$rendered" -eq "$figures" ] && [ "$figures" -gt 0 ] && [ -z "$console" ]
