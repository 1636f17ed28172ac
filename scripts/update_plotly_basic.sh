#!/usr/bin/env bash
# Refresh reports/vendor/plotly-basic.min.js, the plotly.js partial bundle (trace types scatter, bar
# and pie; 1.2 MB instead of the full bundle's 4.8 MB) embedded in every run report (index.html),
# to the plotly.js version that the installed plotly.py ships, from the npm package
# plotly.js-basic-dist-min.  Needs npm.  tests/test_report.py checks that the two versions agree.
#
#   scripts/update_plotly_basic.sh [VERSION]
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
python=${PYTHON:-python3}
version=${1:-$("$python" -c "from plotly.offline import get_plotlyjs_version; print(get_plotlyjs_version())")}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && npm pack --silent "plotly.js-basic-dist-min@$version" > /dev/null && tar xzf ./*.tgz)
cp "$tmp/package/plotly-basic.min.js" "$root/reports/vendor/plotly-basic.min.js"
cp "$tmp/package/LICENSE" "$root/reports/vendor/plotly-basic.LICENSE"
head -n 2 "$root/reports/vendor/plotly-basic.min.js" | tail -n 1
