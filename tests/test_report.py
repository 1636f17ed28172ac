"""The HTML report (reports/html.py, reports/plots.py) and ``msr-harness report``.

Uses the run shared with tests/test_compare.py (paper mission with 2 s stages on reference,
pinocchio and dart) and its run with a failing engine; the browser test renders the page in
headless Chromium (skipped when /usr/bin/chromium is absent).
"""
from __future__ import annotations

import base64
import copy
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.cli import main as cli_main
from harness.results.run_result import read_result
from harness.testing import paper_claims
from reports.html import fmt_number, render_report
from reports.plotlyjs import BUNDLE_ID, PROMISE
from reports.plots import FIGURES
from test_compare import flaky_run, shared_run  # noqa: F401  (session fixtures shared with test_compare)

CHROMIUM = Path("/usr/bin/chromium")


class Tables(HTMLParser):
    """Cells of the tables with an id: {id: [[(text, class), ...] per row]}."""

    def __init__(self):
        super().__init__()
        self.tables, self._id, self._row, self._cell = {}, None, None, None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and a.get("id"):
            self._id = a["id"]
            self.tables[self._id] = []
        elif tag == "tr" and self._id:
            self._row = []
            self.tables[self._id].append(self._row)
        elif tag in ("td", "th") and self._row is not None:
            self._cell = ["", a.get("class", "")]
        elif tag == "br" and self._cell is not None:
            self._cell[0] += " "

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append((" ".join(self._cell[0].split()), self._cell[1]))
            self._cell = None
        elif tag == "table":
            self._id, self._row = None, None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell[0] += data


def assert_no_network_resources(page: str) -> None:
    """No http(s) URL anywhere in the page (the compressed bundle is base64, which has no ':'),
    no script or stylesheet loaded by reference."""
    assert "http://" not in page and "https://" not in page
    assert not re.search(r"<script[^>]+src=", page) and not re.search(r"<link[^>]+href=", page)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)


def tables(html: str) -> dict:
    p = Tables()
    p.feed(html)
    return p.tables


@pytest.fixture(scope="session")
def page(shared_run) -> str:
    return (shared_run.out_dir / "index.html").read_text()


def test_run_writes_self_contained_report(shared_run, page):
    assert (shared_run.out_dir / "index.html").is_file()
    # plotly.js embedded exactly once (compressed), nothing fetched from the network
    assert page.count(f'id="{BUNDLE_ID}"') == 1 and page.count(f"window.{PROMISE} =") == 1
    assert_no_network_resources(page)
    assert "report section failed" not in page
    # one plot div per figure, each drawn by its own Plotly.newPlot call, and the animation's scene
    for fid, _ in FIGURES:
        assert f'id="plot-{fid}"' in page
    assert 'id="anim-plot"' in page
    assert page.count("Plotly.newPlot(") == len(FIGURES) + 1


def test_figures_overlay_every_engine_and_mark_stages(shared_run):
    from reports import plots

    for fid, make in FIGURES:
        fig = make(shared_run)
        names = {t["name"] for t in fig["data"]}
        expected = {"pinocchio", "dart"} if fid == "differences" else {"reference", "pinocchio", "dart"}
        assert names == expected, fid
        starts = [s["x0"] for s in fig["layout"]["shapes"] if s["line"]["dash"] == "dash"]
        events = [s["x0"] for s in fig["layout"]["shapes"] if s["line"]["dash"] == "dot"]
        assert sorted(set(starts)) == [2.0, 4.0] and sorted(set(events)) == [2.0, 4.0], fid
        hover = [a.get("hovertext", "") for a in fig["layout"]["annotations"] if "docking" in a["text"]]
        assert any("dock m1.active.+x \u2194 m6.active.+x" in h for h in hover), fid
    torques = plots.fig_torques(shared_run)
    panels = {t["yaxis"] for t in torques["data"]}
    assert len(panels) == 10  # one panel per module m1..m10
    # the attitude curve is the time series itself (single precision in the page)
    fig = plots.fig_attitude(shared_run)
    tr = next(t for t in fig["data"] if t["name"] == "dart" and t["yaxis"] == "y")
    y = np.frombuffer(base64.b64decode(tr["y"]["bdata"]), dtype=tr["y"]["dtype"])
    ts = shared_run.timeseries
    np.testing.assert_allclose(y, ts[ts["engine"] == "dart"]["base_attitude_deg"].to_numpy(), rtol=1e-6, atol=1e-9)


def test_paper_claims_table_is_computed_from_the_run(shared_run, page):
    t = tables(page)["claims-table"]
    header = [c for c, _ in t[0]]
    assert header == ["claim", "bound", "reference", "pinocchio", "dart"]
    rows = {r[0][0]: r for r in t[1:]}
    claims = paper_claims(shared_run)
    assert len(rows) == len({c["claim"] for c in claims}) == 7  # attitude, 3 stage-end rates, momentum, motor power, rate
    for c in claims:
        cell = rows[c["claim"]][header.index(c["engine"])]
        assert cell[0] == f"{fmt_number(c['value'], 4)} {'pass' if c['passed'] else 'FAIL'}"
        assert cell[1] == ("pass" if c["passed"] else "fail")
    # with 1.5 kg modules the base turns ~3.5 deg: the paper's 0.32 deg claim fails on every engine
    assert all(not c["passed"] for c in claims if c["claim"].startswith("max base attitude"))
    # a run with lighter modules would pass: the table follows the numbers, nothing is typed in
    light = read_result(shared_run.out_dir)
    light.summary.loc[light.summary["engine"] == "reference", "max_base_attitude_deg"] = 0.3
    t2 = tables(render_report(light))["claims-table"]
    ref_cell = {r[0][0]: r[2] for r in t2[1:]}["max base attitude (deg)"]
    assert ref_cell == ("0.3 pass", "pass")
    # the assumptions the claim depends on are beside it
    assert "10 × 1.5 kg" in page and "800 kg" in page and "1.2 × 1.2 × 1.2 m" in page and "diag(192, 192, 192)" in page
    assert "ASSUMPTION 1.5 kg per module" in page


def test_agreement_tables(shared_run, page):
    t = tables(page)
    ref = {(r[0][0], r[1][0]): r for r in t["reference-table"][1:]}
    cell = ref[("pinocchio", "attitude_error_deg")]
    for k, s in enumerate("123", start=2):
        v = float(shared_run.stage_row("pinocchio", s)["attitude_error_deg"])
        assert cell[k] == (fmt_number(v), "pass")
    assert cell[5][0] == "1e-06"
    assert ("dart", "torque_error_rel") in ref and ("reference", "max_linear_momentum_drift_rel") in ref
    matrix = t["agreement-matrix"]
    assert [c for c, _ in matrix[0]][0] == "engines"
    pairs = [r[0][0] for r in matrix[1:]]
    assert pairs == ["reference – pinocchio", "reference – dart", "pinocchio – dart"]
    classes = {c for r in matrix[1:] for _, c in r[1:]}
    assert "pass" in classes and "none" in classes  # the rate column has no tolerance
    assert "fail" not in classes


def test_report_with_tightened_tolerances_shows_failures(shared_run, tmp_path):
    from harness.results.compare import DEFAULT_TOLERANCES

    p = tmp_path / "tight.toml"
    p.write_text(DEFAULT_TOLERANCES.read_text().replace("[engines.dart.attitude_error_deg]\ntol = 0.05",
                                                        "[engines.dart.attitude_error_deg]\ntol = 1e-9"))
    t = tables(render_report(shared_run, tolerances=p))
    ref = {(r[0][0], r[1][0]): r for r in t["reference-table"][1:]}
    assert [c for _, c in ref[("dart", "attitude_error_deg")][2:5]] == ["fail"] * 3
    row = next(r for r in t["agreement-matrix"][1:] if r[0][0] == "reference – dart")
    assert row[1][1] == "fail"  # max_base_attitude_deg against 0 + 1e-9


def test_failed_engine_shown_and_others_unaffected(flaky_run):
    html = (flaky_run.out_dir / "index.html").read_text()
    alert = html[html.index('id="failures"'):html.index("</section>", html.index('id="failures"'))]
    assert "2 engines did not complete" in alert
    assert "flaky" in alert and "simulated solver failure at t = 1.500 s" in alert and "completed stages: 1" in alert
    assert "broken" in alert and "broken: cannot build the model" in alert
    assert "report section failed" not in html
    # dart's figures are all there and the failed engine's completed stage is still plotted
    from reports.plots import fig_attitude

    fig = fig_attitude(flaky_run)
    assert {t["name"] for t in fig["data"]} == {"dart", "flaky"}
    ts = flaky_run.timeseries
    assert set(ts[ts["engine"] == "flaky"]["stage"]) == {1, 2}  # stage 1 complete, stage 2 up to the failure
    claims = tables(html)["claims-table"]
    assert [c for c, _ in claims[0]] == ["claim", "bound", "dart", "flaky", "broken"]
    rows = {r[0][0]: r for r in claims[1:]}
    assert rows["run completed"][3:] == [("failed FAIL", "fail"), ("failed FAIL", "fail")]
    assert rows["max base attitude (deg)"][2][1] == "fail" and rows["base rate at end of stage 3 (deg/s)"][2][1] == "pass"
    engines = {r[0][0]: r for r in tables(html)["engines-table"][1:]}
    assert engines["dart"][1] == ("ok", "pass") and engines["broken"][1] == ("failed", "fail")


def test_report_command_regenerates_atomically(shared_run, tmp_path, capsys):
    d = tmp_path / "run"
    shutil.copytree(shared_run.out_dir, d)
    (d / "index.html").unlink()
    data = {name: (d / name).read_bytes() for name in ("summary.csv", "timeseries.csv", "run.json", "poses.parquet")}
    assert cli_main(["report", str(d)]) == 0
    assert {name: (d / name).read_bytes() for name in data} == data  # the report never rewrites the data files
    out = capsys.readouterr().out
    assert out.startswith(f"wrote {d / 'index.html'}")
    html = (d / "index.html").read_text()
    # same tables as the page written by the run itself
    assert tables(html) == tables((shared_run.out_dir / "index.html").read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary directory left behind
    assert sorted(p.name for p in d.iterdir()) == ["index.html", "poses.parquet", "run.json", "summary.csv", "timeseries.csv"]


def test_a_report_section_that_fails_fails_the_report_command(shared_run, tmp_path, capsys):
    """The page is written with the broken figure shown in its place, and the command says which
    part failed and exits 1: a report the project's code could not build is never a success."""
    d = tmp_path / "run"
    shutil.copytree(shared_run.out_dir, d)
    info = json.loads((d / "run.json").read_text())
    info["scenario"]["joints"] = "m1"  # not a list: the torque figure cannot be drawn
    (d / "run.json").write_text(json.dumps(info))
    assert cli_main(["report", str(d)]) == 1
    cap = capsys.readouterr()
    assert cap.out.startswith(f"wrote {d / 'index.html'}")
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: report: figure torques: ValueError: run.json: scenario.joints")
    assert "figure torques: ValueError" in (d / "index.html").read_text()


def test_run_files_record_report_errors_for_the_commands(shared_run, tmp_path):
    from harness.ops.rundir import report_failure, run_files

    run = read_result(shared_run.out_dir)
    assert report_failure(run) == ""
    run.info = copy.deepcopy(run.info)
    run.info["scenario"]["joints"] = "m1"
    files = run_files(run)
    assert "index.html" in files and {"summary.csv", "timeseries.csv", "run.json"} <= set(files)
    recorded = json.loads(files["run.json"])["report_errors"]
    assert [r.split(":")[1] for r in recorded] == [" figure torques", " figure differences"]
    assert all("scenario.joints: expected a list of joint names" in r for r in recorded)
    assert report_failure(run) == f"report: {'; '.join(recorded)}"


def test_report_command_not_a_run_directory(tmp_path, capsys):
    assert cli_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {tmp_path / 'summary.csv'}: missing (not a run directory)"]
    assert list(tmp_path.iterdir()) == []
    for name in ("summary.csv", "timeseries.csv"):
        (tmp_path / name).write_text("engine,stage,status\n")
    (tmp_path / "run.json").write_text("{not json")
    assert cli_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {tmp_path / 'run.json'}: not valid JSON")
    assert not (tmp_path / "index.html").exists()


# ------------------------------------------------------------------------------------------- browser


def chromium(args: list[str], profile: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """Headless Chromium with no network side traffic; console messages are logged to stderr."""
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
           "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(not CHROMIUM.exists(), reason="headless Chromium (/usr/bin/chromium) not installed")
def test_report_renders_in_headless_chromium(shared_run, tmp_path):
    url = (shared_run.out_dir / "index.html").resolve().as_uri()
    png = tmp_path / "report.png"
    # one browser run: screenshot and the DOM after the page's scripts ran
    proc = chromium([f"--screenshot={png}", "--dump-dom", "--window-size=1400,3000", url], tmp_path / "profile")
    from test_view import console_errors

    console = console_errors(proc.stderr)
    assert not console, console  # any console message but the software renderer's notes (errors: "Uncaught ...")
    html = proc.stdout
    assert html.lstrip().startswith("<!DOCTYPE html>") or html.lstrip().startswith("<html"), html[:200]
    # every figure div holds Plotly's rendered SVG with its traces
    for fid, _ in FIGURES:
        start = html.index(f'id="plot-{fid}"')
        end = html.find('class="figure"', start)
        block = html[start:end if end > 0 else len(html)]
        assert 'class="main-svg"' in block and "scatterlayer" in block, fid
        assert block.count('class="trace scatter') >= 2, fid
    assert png.is_file() and png.stat().st_size > 50_000
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(png) as im:
        assert im.size == (1400, 3000)
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
    non_white = sum(n for n, c in colours if c != (255, 255, 255))
    assert len(colours) > 100 and non_white > 0.05 * 1400 * 3000


# ------------------------------------------------------------------------------ thinning, joints, size


def decoded(spec) -> np.ndarray:
    return np.frombuffer(base64.b64decode(spec["bdata"]), dtype=spec["dtype"])


def dense_run(base, engines: list[str], samples_per_stage: int, spike: float | None = None):
    """A synthetic run with many samples: each engine's time series is the reference's of ``base``
    resampled to ``samples_per_stage`` samples per stage (plus a small engine-specific ripple) and
    its summary rows are those of an engine of ``base``; ``spike`` sets one sample of the first
    engine's base attitude."""
    from harness.results.run_result import RunResult

    ts = base.timeseries
    ref = ts[ts["engine"] == "reference"]
    numeric = [c for c in ts.columns if c not in ("engine", "stage", "t", "side")]
    frames = []
    for k, engine in enumerate(engines):
        for stage, g in ref.groupby("stage", sort=True):
            g = g[g["side"] == ""]
            t = np.linspace(g["t"].iloc[0], g["t"].iloc[-1], samples_per_stage)
            cols = {c: np.interp(t, g["t"], g[c]) * (1.0 + 1e-4 * k * np.sin(300.0 * t)) for c in numeric}
            frames.append(pd.DataFrame(dict(engine=engine, stage=stage, t=t, side="", **cols)))
    dense = pd.concat(frames, ignore_index=True)[list(ts.columns)]
    if spike is not None:
        dense.loc[dense.index[len(dense) // (3 * len(engines))], "base_attitude_deg"] = spike
    rows = []
    known = list(base.engines)
    for k, engine in enumerate(engines):
        src = engine if engine in known else known[k % len(known)]
        rows.append(base.summary[base.summary["engine"] == src].assign(engine=engine))
    info = copy.deepcopy(base.info)
    info["engines"] = {e: info["engines"].get(e, info["engines"][known[k % len(known)]]) for k, e in enumerate(engines)}
    return RunResult(pd.concat(rows, ignore_index=True), dense, None, info)


def test_large_run_report_is_thinned_for_display_and_stays_small(shared_run):
    engines = ["reference", "rw", "pinocchio", "dart", "pybullet", "exudyn"]
    run = dense_run(shared_run, engines, 20_000, spike=123.456)
    before = run.timeseries.copy()
    html = render_report(run)
    assert "report section failed" not in html
    assert len(html.encode()) < 5_000_000  # without thinning: ~60 MB of plot data
    assert run.timeseries.equals(before)  # the data are never thinned
    note = re.search(r'id="thinning-note">([^<]*)<', html).group(1)
    assert "at most 1000 points per trace" in note and "hold every sample" in note
    assert f"of {6 * 28 * 60_000 + 5 * 2 * 60_000:,} samples drawn" in note  # 28 panels per engine, 2 differences
    for fid, make in FIGURES:
        fig = make(run)
        panels = len([k for k in fig["layout"] if k.startswith("yaxis")])
        assert len(fig["data"]) == (5 if fid == "differences" else 6) * panels, fid  # every engine in every panel
        assert all(len(decoded(tr["x"])) == len(decoded(tr["y"])) <= 1000 for tr in fig["data"]), fid
    # the attitude peak is drawn exactly and at its time
    att = next(tr for tr in FIGURES[0][1](run)["data"] if tr["name"] == "reference" and tr["yaxis"] == "y")
    y, x = decoded(att["y"]), decoded(att["x"])
    i = int(np.argmax(y))
    row = run.timeseries.loc[run.timeseries["base_attitude_deg"].idxmax()]
    assert y[i] == np.float32(123.456) and x[i] == np.float32(row["t"]) and row["engine"] == "reference"
    # first and last samples and the stage boundaries of every engine's trace
    ref = run.timeseries[run.timeseries["engine"] == "reference"]
    edges = ref["t"].to_numpy()[np.flatnonzero(np.diff(ref["stage"].to_numpy())) + [[0], [1]]].ravel()
    assert set(np.float32(edges)) | {np.float32(ref["t"].iloc[0]), np.float32(ref["t"].iloc[-1])} <= set(x)


def test_breakpoint_samples_are_kept_when_thinned(shared_run):
    from reports import plots

    run = dense_run(shared_run, ["reference", "dart"], 4000)
    ts = run.timeseries
    # both sides of a breakpoint (same time, a step in the torque) as written by the run
    i = ts.index[(ts["engine"] == "dart") & (ts["stage"] == 2)][1000]
    left, right = ts.loc[[i]].assign(side="left"), ts.loc[[i]].assign(side="right", tau_m3=ts.loc[i, "tau_m3"] + 0.25)
    ts = pd.concat([ts.loc[:i - 1], left, right, ts.loc[i + 1:]], ignore_index=True)
    run.timeseries = ts
    keep = plots.Series(run).keep("dart")
    rows = np.flatnonzero(ts[ts["engine"] == "dart"]["side"].to_numpy() != "")
    assert set(rows) <= set(keep)
    fig = plots.fig_torques(run)
    panel = fig["data"][2]["yaxis"]  # tau_m3 is the third joint
    tr = next(t for t in fig["data"] if t["name"] == "dart" and t["yaxis"] == panel)
    x, y = decoded(tr["x"]), decoded(tr["y"])
    at = np.flatnonzero(x == np.float32(ts.loc[i, "t"]))
    assert len(at) == 2 and y[at[1]] - y[at[0]] == pytest.approx(0.25, rel=1e-5)
    assert fig["thinning"]["thinned"] == fig["thinning"]["traces"] == 20


def synthetic_joint_run(joints: list[str], order=None, samples: int = 300):
    """Two engines whose time series has the torque (and angle) columns of ``joints``, in that column order."""
    from harness.results.run_result import RunResult

    t = np.linspace(0.0, 3.0, samples)
    frames = []
    for k, engine in enumerate(["reference", "other"]):
        cols = {}
        for j, name in enumerate(joints):
            cols[f"q_{name}_deg"] = np.sin(t + j)
            cols[f"tau_{name}"] = np.cos(t * (j + 1)) + 0.01 * k
        frames.append(pd.DataFrame(dict(engine=engine, stage=1 + (t >= 1.5), t=t, side="", **cols)))
    summary = pd.DataFrame(dict(engine=["reference", "other"], stage="all", status="ok", message=""))
    info = {"scenario": {"stage_starts_s": [0.0, 1.5]} | ({"joints": order} if order is not None else {})}
    return RunResult(summary, pd.concat(frames, ignore_index=True), None, info)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6, 7, 10])
def test_torque_panels_fit_the_joints_exactly(n):
    from reports import plots

    joints = [f"m{k}" for k in range(1, n + 1)]
    fig = plots.fig_torques(synthetic_joint_run(joints))
    layout = fig["layout"]
    yaxes = [k for k in layout if k.startswith("yaxis")]
    xaxes = [k for k in layout if k.startswith("xaxis")]
    titles = [a["text"] for a in layout["annotations"] if a.get("yref") == "paper"]
    assert len(yaxes) == len(xaxes) == n  # one panel per joint, no empty panel
    assert titles == [f"module {k} (joint m{k})" for k in range(1, n + 1)]
    assert len({tr["yaxis"] for tr in fig["data"]}) == n and len(fig["data"]) == 2 * n
    rows, cols, span_last = plots.torque_grid(n)
    assert rows * cols - (cols - 1) * span_last == n
    if span_last:  # the last panel spans the grid's width
        assert layout[f"xaxis{n}"]["domain"] == [0.0, 1.0]
    time_titles = [k for k in xaxes if layout[k].get("title", {}).get("text") == "t (s)"]
    assert len(time_titles) == cols


def test_report_with_non_module_joint_names(shared_run):
    """Joints named like a URDF robot's, in a column order that is not alphabetical."""
    from reports import plots

    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint", "finger_a", "finger_b", "base_joint", "arm_joint"]
    run = read_result(shared_run.out_dir)
    run.timeseries = run.timeseries.rename(columns={f"tau_m{k}": f"tau_{n}" for k, n in enumerate(names, 1)}
                                           | {f"q_m{k}_deg": f"q_{n}_deg" for k, n in enumerate(names, 1)})
    html = render_report(run)
    assert "report section failed" not in html
    assert plots.joint_names(run) == names
    fig = plots.fig_torques(run)
    titles = [a["text"] for a in fig["layout"]["annotations"] if a.get("yref") == "paper"]
    assert titles == [f"joint {n}" for n in names]
    diffs = plots.difference_frames(run)
    assert set(diffs) == {"pinocchio", "dart"} and diffs["dart"]["torque_diff_Nm"].notna().all()
    # run.json's joint order wins for the joints it lists; the others follow in column order
    run.info = copy.deepcopy(run.info)
    run.info["scenario"]["joints"] = ["wrist_3_joint", "elbow_joint", "no_such_joint"]
    assert plots.joint_names(run) == ["wrist_3_joint", "elbow_joint"] + [n for n in names if n not in ("wrist_3_joint", "elbow_joint")]
    run.info["scenario"]["joints"] = "elbow_joint"
    html = render_report(run)
    assert "figure torques: ValueError: run.json: scenario.joints: expected a list of joint names, got &#39;elbow_joint&#39;" in html
    assert 'id="plot-attitude"' in html  # the other figures are still drawn


def test_report_embeds_plotly_py_full_bundle_compressed(page):
    from plotly.offline import get_plotlyjs, get_plotlyjs_version

    from reports.plotlyjs import decompress_bundle, plotlyjs_version

    m = re.search(rf'<script type="application/octet-stream" id="{BUNDLE_ID}" data-plotlyjs-version="([0-9.]+)" '
                  r'data-encoding="gzip\+base64">([A-Za-z0-9+/=]+)</script>', page)
    assert m is not None
    js = decompress_bundle(m.group(2))
    assert js == get_plotlyjs()  # plotly.py's own full bundle, byte for byte
    assert m.group(1) == plotlyjs_version(js) == get_plotlyjs_version()
    assert len(m.group(2)) < 0.5 * len(js)  # compressed: ~2.0 MB of base64 for the 4.8 MB bundle
    # every figure waits for the decompressed bundle
    scripts = re.findall(r"<script type=\"text/javascript\">(.*?)</script>", page, flags=re.S)
    draws = [s for s in scripts if "Plotly.newPlot(" in s]
    assert draws and all(s.startswith(f"{PROMISE}.then(function (Plotly)") for s in draws)


def test_every_page_uses_the_one_plotly_helper():
    """bench, history and sweep pages embed plotly.js the same way as the report (no vendored copy)."""
    from reports import bench_html, history_html, sweep_html

    root = Path(__file__).resolve().parents[1]
    assert not (root / "reports" / "vendor").exists()
    for module in (bench_html, history_html, sweep_html):
        text = Path(module.__file__).read_text()
        assert "plotly_script()" in text and "get_plotlyjs" not in text and "include_plotlyjs" not in text, module


# ------------------------------------------------------------------------------------- body poses, animation


def test_poses_file_round_trips_the_engines_poses(shared_run):
    """poses.parquet holds every engine's recorded body poses, bit for bit, one row per (engine,
    stage, sample, body) with the documented columns."""
    import pyarrow.parquet as pq

    from harness.results.run_result import POSE_COLUMNS

    path = shared_run.out_dir / "poses.parquet"
    assert pq.read_schema(path).names == list(POSE_COLUMNS)
    back = read_result(shared_run.out_dir)
    assert list(back.poses().columns) == list(POSE_COLUMNS)
    n_rows = 0
    for run in shared_run.runs:
        for rec in run.poses:
            got = back.body_poses(run.engine, rec["stage"])
            assert got["bodies"] == list(rec["bodies"])
            assert np.array_equal(got["t"], rec["t"])
            assert np.array_equal(got["quat"], rec["quat"]) and np.array_equal(got["origin"], rec["origin"])
            n_rows += len(rec["t"]) * len(rec["bodies"])
    assert len(back.poses()) == n_rows and set(back.poses()["engine"]) == {"reference", "pinocchio", "dart"}
    # the same frame from the in-memory result (built from the engine runs) and from the file
    pd.testing.assert_frame_equal(back.poses().reset_index(drop=True), shared_run.poses().reset_index(drop=True))
    one = back.poses("dart", 2)
    assert set(one["stage"]) == {2} and set(one["engine"]) == {"dart"}
    # unit quaternions, and the platform's body frame at the recorded base pose
    q = back.poses()[["qw", "qx", "qy", "qz"]].to_numpy()
    assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-12
    with pytest.raises(KeyError, match="no body poses for engine 'nobody'"):
        back.body_poses("nobody", 1)


def test_run_directory_without_poses_still_reads(shared_run, tmp_path):
    d = tmp_path / "old"
    shutil.copytree(shared_run.out_dir, d)
    (d / "poses.parquet").unlink()
    old = read_result(d)
    assert old.poses().empty
    html = render_report(old)
    assert "report section failed" not in html and "no animation: the run has no body poses" in html


def anim_data(page: str) -> dict:
    import json

    m = re.search(r'<script type="application/json" id="anim-data">(.*?)</script>', page, flags=re.S)
    assert m is not None
    return json.loads(m.group(1))


def b64_array(text: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype=dtype)


def test_animation_data_are_the_recorded_poses_thinned(shared_run, page):
    from reports.animation import FRAME_RATE_HZ

    A = anim_data(page)
    assert A["engines"] == ["reference", "pinocchio", "dart"]
    t = b64_array(A["frames"]["t"], "<f8")
    stage_of = np.asarray(A["frames"]["stage"])
    offsets = np.asarray(A["frames"]["offset"])
    geometry = shared_run.info["geometry"]
    assert [s["stage"] for s in A["stages"]] == [1, 2, 3]
    for k, st in enumerate(geometry["stages"]):
        frames = np.flatnonzero(stage_of == k)
        ref = shared_run.body_poses("reference", st["stage"])
        # about FRAME_RATE_HZ frames per simulated second, first and last samples included
        assert t[frames[0]] == ref["t"][0] and t[frames[-1]] == ref["t"][-1]
        assert abs(len(frames) - (ref["t"][-1] - ref["t"][0]) * FRAME_RATE_HZ) <= 2
        assert len(frames) < len(ref["t"])  # thinned for display
        names = [b["name"] for b in st["bodies"]]
        for engine in A["engines"]:
            rec = shared_run.body_poses(engine, st["stage"])
            poses = b64_array(A["poses"][engine], "<f4").reshape(-1, 7)
            order = [rec["bodies"].index(b) for b in names]
            for f in frames[::7]:
                i = int(np.argmin(np.abs(rec["t"] - t[f])))
                want = np.concatenate([rec["origin"][i][order], rec["quat"][i][order]], axis=1)
                got = poses[offsets[f]:offsets[f] + len(names)]
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)  # single precision in the page
    # the part meshes in their own frames, as the geometry block describes them
    parts = A["parts"]
    assert parts[0] == "platform" and set(parts) == set(geometry["parts"])
    assert sum(len(g["parts"]) for g in A["groups"]) == len(parts)
    # a factor stated for every engine shown against the reference, a power of ten
    assert set(A["factors"]) == {"reference", "pinocchio", "dart"}
    for e, f in A["factors"].items():
        assert float(f) == 10.0 ** round(np.log10(float(f)))
    assert float(A["factors"]["dart"]) < float(A["factors"]["pinocchio"])  # dart differs more: less magnified


def test_animation_difference_factor():
    from reports.animation import default_factor

    assert default_factor(1e-5, 0.15) == 1000.0  # 1e-5 m x 1000 = 1 cm, about half of 0.075 m / 10 .. 0.075 m
    assert 0.0075 <= 1e-5 * default_factor(1e-5, 0.15) <= 0.075
    assert default_factor(0.2, 0.15) == 1.0 and default_factor(0.0, 0.15) == 1.0 and default_factor(1e-30, 0.15) == 1e12


def test_animation_part_positions_match_the_plan_at_t0(shared_run):
    """At t = 0 every engine's bodies sit where the plan's initial tree puts them: the parts placed
    from the recorded body poses with the geometry block's part poses are the lattice poses."""
    from reports.animation import _pose_rows, part_positions

    geometry = shared_run.info["geometry"]
    st = geometry["stages"][0]
    names = [b["name"] for b in st["bodies"]]
    parts = sorted(geometry["parts"], key=lambda p: (p != "platform", int(p.split(".")[0][1:]) if "." in p else 0, p))
    index = {p: k for k, p in enumerate(parts)}
    body_of = np.zeros(len(parts), dtype=int)
    pos = np.zeros((len(parts), 3))
    for b, body in enumerate(st["bodies"]):
        for part in body["parts"]:
            body_of[index[part["part"]]] = b
            pos[index[part["part"]]] = part["p"]
    edge = shared_run.info["scenario"]["module_edge_m"]
    for engine in ("reference", "dart"):
        rec = shared_run.body_poses(engine, 1)
        P = part_positions(_pose_rows(rec, names)[:1], body_of, pos)[0]
        np.testing.assert_allclose(P[index["platform"]], geometry["platform_centre_m"], atol=1e-12)
        np.testing.assert_allclose(P[index["m1.active"]], [0, 0, 0], atol=1e-12)  # module 1 on the arm port's cell
        np.testing.assert_allclose(P[index["m2.active"]], [0, -edge, 0], atol=1e-12)  # the chain runs along -y


@pytest.mark.skipif(not CHROMIUM.exists(), reason="headless Chromium (/usr/bin/chromium) not installed")
@pytest.mark.parametrize("fragment", ["", "#animation/frame=30/diff=dart"])
def test_report_animation_renders_in_headless_chromium(shared_run, page, tmp_path, fragment):
    pytest.importorskip("PIL")
    from test_view import RESOURCE_PROBE, assert_drawn_scene, chromium_shot, console_errors, loaded_resources

    path = tmp_path / "index.html"
    path.write_text(page.replace("</body>", RESOURCE_PROBE + "</body>"))
    png = tmp_path / "animation.png"
    proc = chromium_shot(path.resolve().as_uri() + fragment, png, tmp_path / "profile", size=(1400, 1800))
    assert not console_errors(proc.stderr), console_errors(proc.stderr)
    assert loaded_resources(proc.stdout) == []
    frame_time = re.search(r'<span id="anim-time">([^<]*)</span>', proc.stdout).group(1)
    A = anim_data(page)
    f = 0 if not fragment else 30
    t = b64_array(A["frames"]["t"], "<f8")[f]
    stage = A["stages"][A["frames"]["stage"][f]]["stage"]
    assert frame_time == f"t = {t:.2f} s, stage {stage}" and (stage == 2 or not fragment)
    assert_drawn_scene(png)
