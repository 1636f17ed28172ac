"""plotly.js in the project's HTML pages, and their figures: one helper for every page.

Every page (the run report, the view, bench, history and sweep pages) embeds plotly.py's own full
``plotly.min.js`` (:func:`plotly.offline.get_plotlyjs`, the version plotly.py ships) once,
gzip-compressed and base64-encoded in a non-executed ``<script type="application/octet-stream">``
(about 2.0 MB in the page where the bundle is 4.8 MB).  A small loader decompresses it in the browser
with ``DecompressionStream('gzip')`` and runs it; ``window.msrPlotly`` is a promise of the ``Plotly``
object, and every figure's script waits for it (:func:`figure_div`).  Nothing is fetched: the pages
open from disk without a network.

:func:`plotly_script` gives the two script tags for the page's ``<head>``; :func:`figure_div` a
figure (a ``plotly.graph_objects.Figure`` or a plain dict ``{data, layout, frames}``) as a ``<div>``
and the script that draws it.
"""
from __future__ import annotations

import base64
import gzip
import hashlib
import json
import os
import re
from functools import lru_cache
from pathlib import Path

from markupsafe import Markup

#: id of the script element that holds the compressed bundle
BUNDLE_ID = "msr-plotlyjs"
#: the global promise of the Plotly object that figure scripts wait for
PROMISE = "msrPlotly"
#: gzip level of the embedded bundle (level 6: 1.47 MB in 0.2 s; 9 saves 0.2 % for 25 % more time)
GZIP_LEVEL = 6
#: plotly config of the project's figures
PLOT_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "svg"}}

_LOADER = """
window.%(promise)s = (function () {
  var holder = document.getElementById("%(id)s");
  var text = atob(holder.textContent.trim());
  var bytes = new Uint8Array(text.length);
  for (var i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
  var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
  return new Response(stream).text().then(function (js) {
    var s = document.createElement("script");
    s.text = js;
    document.head.appendChild(s);
    holder.textContent = "";
    if (!window.Plotly) throw new Error("plotly.js did not load");
    return window.Plotly;
  });
})();
"""


def plotlyjs_version(js: str) -> str:
    """The version in a plotly.js bundle's header comment ('* plotly.js v3.1.1')."""
    m = re.search(r"\* plotly\.js[^\n]* v(\d+\.\d+\.\d+)", js[:500])
    if m is None:
        raise ValueError("no plotly.js version in the bundle's header")
    return m.group(1)


def cache_dir() -> Path:
    """Where the compressed bundle is kept between processes: ``$XDG_CACHE_HOME/msr-harness``
    (default ``~/.cache/msr-harness``)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "msr-harness"


@lru_cache(maxsize=1)
def compressed_bundle() -> tuple[str, str]:
    """(plotly.js version, the bundle gzip-compressed (mtime 0, so pages are reproducible) and
    base64-encoded).  Compressing takes 0.2 s: the result is kept in :func:`cache_dir` under the
    bundle's SHA-256 (an unwritable cache only costs the time)."""
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs().encode("utf-8")
    version = plotlyjs_version(js[:500].decode("utf-8", errors="replace"))
    cached = cache_dir() / f"plotly-{version}-{hashlib.sha256(js).hexdigest()[:16]}-gzip{GZIP_LEVEL}.b64"
    try:
        text = cached.read_text(encoding="ascii")
        if text and len(text) % 4 == 0:  # written whole (os.replace), named by the source's hash
            return version, text
    except (OSError, ValueError):
        pass
    text = base64.b64encode(gzip.compress(js, compresslevel=GZIP_LEVEL, mtime=0)).decode("ascii")
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_name(f".{cached.name}.{os.getpid()}")
        tmp.write_text(text, encoding="ascii")
        os.replace(tmp, cached)
    except OSError:
        pass
    return version, text


def decompress_bundle(text: str) -> str:
    """The plotly.js source from the base64 text of the bundle's script element (what the page's
    loader does, for tests)."""
    return gzip.decompress(base64.b64decode(text)).decode("utf-8")


@lru_cache(maxsize=1)
def plotly_script() -> Markup:
    """The page's plotly.js: the compressed bundle and its loader (put once in ``<head>``)."""
    version, data = compressed_bundle()
    return Markup(
        f'<script type="application/octet-stream" id="{BUNDLE_ID}" data-plotlyjs-version="{version}" '
        f'data-encoding="gzip+base64">{data}</script>\n'
        f'<script type="text/javascript">{_LOADER % dict(promise=PROMISE, id=BUNDLE_ID)}</script>')


def _json(obj) -> str:
    from plotly.io.json import to_json_plotly

    return to_json_plotly(obj)  # escapes <, > and / (no "</script>" can end the script early)


def figure_json(fig) -> tuple[str, str, str | None]:
    """(data, layout, frames or None) of a figure as JSON text."""
    if hasattr(fig, "to_plotly_json"):
        fig = fig.to_plotly_json()
    frames = fig.get("frames") or None
    return _json(fig.get("data", [])), _json(fig.get("layout", {})), (_json(frames) if frames else None)


def figure_div(fig, div_id: str, config: dict | None = None, height=None, width: str = "100%",
               after: str = "", before: str = "") -> Markup:
    """A figure as a ``<div>`` and the script that draws it once plotly.js is loaded.

    ``height``: CSS height (px if a number; default the layout's height, else 500 px).  ``before``:
    JavaScript run before the figure is drawn, with ``data`` and ``layout`` in scope (it may change
    them); ``after``: run once it is drawn, with ``Plotly`` and ``div`` (the element) in scope.
    """
    data, layout, frames = figure_json(fig)
    if height is None:
        layout_dict = fig.to_plotly_json().get("layout", {}) if hasattr(fig, "to_plotly_json") else fig.get("layout", {})
        height = layout_dict.get("height") or 500
    css_height = f"{height}px" if isinstance(height, (int, float)) else str(height)
    cfg = json.dumps(PLOT_CONFIG if config is None else config)
    add_frames = f".then(function () {{ return Plotly.addFrames(div, {frames}); }})" if frames else ""
    then = f".then(function () {{ {after} }})" if after else ""
    return Markup(
        f'<div id="{div_id}" class="plotly-graph-div" style="height:{css_height};width:{width};"></div>\n'
        f'<script type="text/javascript">{PROMISE}.then(function (Plotly) {{ var div = document.getElementById("{div_id}"); '
        f"var data = {data}, layout = {layout}; {before}"
        f"return Plotly.newPlot(div, data, layout, {cfg}){add_frames}{then}; }});</script>")
